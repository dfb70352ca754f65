//! Navigation logic that needs no physics engine.
//!
//! The MuJoCo env, the deploy runtime and the proxy body share one
//! implementation of everything around the locomotion backbone: angle and
//! frame conventions ([`angles`]), the ToF ray geometry, sample-and-hold and
//! box caster ([`raygrid`]), training commands and the velocity curriculum
//! ([`command`]), the command-side safety filter ([`safety`]), reward terms
//! ([`reward`]), terminations ([`termination`]), the paper's navigation
//! metrics ([`metrics`]) and a planar proxy of the G1 ([`proxy`]). All of it
//! is configured by one [`NavConfig`] (`configs/nav.toml`), and all
//! randomness flows through a caller-seeded [`NavRng`].
//!
//! A proxy body driven straight at a goal behind a wall: the safety filter
//! stops it short of the wall, and the episode metrics record the braking.
//!
//! ```
//! use lpnav_nav::angles::{body_bearing, distance};
//! use lpnav_nav::metrics::{EpisodeMetrics, EpisodeSpec, EpisodeStep};
//! use lpnav_nav::proxy::ProxyBody;
//! use lpnav_nav::NavConfig;
//! use lpnav_proto::layout::{BoxObstacle, LayoutFamily, LayoutSpec, Pose2};
//! use lpnav_proto::messages::Command;
//!
//! let cfg = NavConfig::default();
//! let layout = LayoutSpec {
//!     family: LayoutFamily::OpenWall,
//!     seed: 0,
//!     bounds: [-1.0, -4.0, 9.0, 4.0],
//!     obstacles: vec![BoxObstacle::aabb([3.0, 0.0], [0.1, 2.0], 1.5)],
//!     spawn: Pose2::default(),
//!     goal: [6.0, 0.0],
//! };
//! let mut body = ProxyBody::new(&cfg).unwrap();
//! body.reset(layout.spawn);
//! let spec = EpisodeSpec { start: [0.0, 0.0], goal: layout.goal, commanded_speed_mps: 1.0, route_length_m: None };
//! let mut metrics = EpisodeMetrics::new(&cfg.metrics, spec).unwrap();
//! for k in 1..=500 {
//!     let cmd = Command { dpsi: body_bearing(body.pose(), layout.goal), speed: 1.0 };
//!     let s = body.step(cmd, &layout, 0.02);
//!     let d = distance([s.pose.x, s.pose.y], layout.goal);
//!     metrics.step(&EpisodeStep {
//!         time_s: k as f32 * 0.02,
//!         pos: [s.pose.x, s.pose.y],
//!         goal_distance_m: d,
//!         braking: s.filter.braking,
//!         contact_brush: s.contact_brush,
//!         hard_collision: s.hard_collision,
//!         reached: d < 0.5,
//!     });
//! }
//! let result = metrics.finish();
//! assert!(!result.reached && !result.hard_collision);
//! assert!(result.sustained_braking && result.any_brush);
//! assert!(body.pose().x < 2.9 - 0.3, "stopped short of the wall face");
//! ```
pub mod angles;
pub mod command;
pub mod config;
pub mod error;
pub mod metrics;
pub mod planner_obs;
pub mod proxy;
pub mod raygrid;
pub mod reward;
pub mod safety;
pub mod termination;

pub use config::NavConfig;
pub use error::{ConfigError, InputError, MetricsError};

/// The one RNG type of the crate: ChaCha8, fast and reproducible across
/// platforms for a given seed.
pub type NavRng = rand_chacha::ChaCha8Rng;

/// A [`NavRng`] seeded from `seed`.
pub fn seeded_rng(seed: u64) -> NavRng {
    use rand::SeedableRng;
    NavRng::seed_from_u64(seed)
}
