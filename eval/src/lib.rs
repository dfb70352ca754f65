//! The paper's evaluation (III-B, III-C): demo collection under the
//! teachers, planner-free (NoPP) rollouts of the distilled planner, the
//! conditions and ablations of Tables II and III, on the proxy body (the
//! G1 plugs in behind the same [`NavFleet`] trait).
//!
//! - [`episodes`]: seeded episode sets (same index = same layout and v_cmd
//!   for every condition; evaluation and demo streams disjoint);
//! - [`fleet`]: [`NavFleet`], a batch of bodies steered by `(dpsi, v*)`
//!   with a switchable safety filter, and [`ProxyFleet`];
//! - [`rollout`]: the one rollout engine: [`evaluate_condition`] (R1, the
//!   teachers, the planner) and [`collect_demos`] (DemoChunks for both
//!   planner variants from one rollout; also what an actor process calls);
//! - [`config`]: [`PipelineConfig`] (`configs/eval/proxy.toml`, `smoke.toml`);
//! - [`pipeline`]: the one-command run: demos, distillation, every
//!   condition, `episodes.jsonl`, planners, the report crate's tables;
//! - [`cli`]: `lpnav eval`'s arguments ([`cli::EvalArgs`], [`cli::run`]).
//!
//! R1 and T1 on two open-wall episodes of the evaluation stream:
//!
//! ```
//! use lpnav_eval::episodes::{episode_set, ScenarioSpec, Stream};
//! use lpnav_eval::pipeline::rollout_config;
//! use lpnav_eval::{evaluate_condition, PipelineConfig, ProxyFleet};
//! use lpnav_report::{Condition, Task};
//!
//! let cfg = PipelineConfig::default();
//! let spec = ScenarioSpec { layouts: &cfg.layouts, teacher: &cfg.teacher, speed_range_mps: cfg.speed_range_mps };
//! let episodes = episode_set(&spec, Task::OpenWall, 0, Stream::Eval, 0, 2).unwrap();
//! let mut fleet = ProxyFleet::new(2, &cfg.nav, &cfg.gait, cfg.policy_dt_s).unwrap();
//! let rollout = rollout_config(&cfg);
//! let r1 = evaluate_condition(&mut fleet, Condition::R1, &episodes, None, &rollout, None).unwrap();
//! let t1 = evaluate_condition(&mut fleet, Condition::T1, &episodes, None, &rollout, None).unwrap();
//! // The wall blocks the direct line: R1 presses against the safety envelope.
//! assert!(r1.iter().all(|r| !r.result.success() && r.result.sustained_braking));
//! assert_eq!(t1[0].layout, r1[0].layout, "same index, same scene");
//! ```
// EvalError carries its sources (teacher, distiller) unboxed: errors are
// the cold path of a run, and 136 bytes per Result is not worth the boxes.
#![allow(clippy::result_large_err)]

pub mod cli;
pub mod collector;
pub mod config;
pub mod episodes;
pub mod error;
pub mod fleet;
pub mod g1_fleet;
pub mod pipeline;
pub mod rollout;

pub use config::{BodyKind, DemoConfig, PipelineConfig};
pub use error::EvalError;
pub use fleet::{BodyStep, NavFleet, ProxyFleet};
pub use pipeline::PipelineOutcome;
pub use rollout::{collect_demos, evaluate_condition, DemoOptions, DemoStats, RolloutConfig, Student};
