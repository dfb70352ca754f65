//! The paper's evaluation (III-B, III-C): demo collection under the
//! teachers, planner-free (NoPP) rollouts of the distilled planner, the
//! conditions and ablations of Tables II and III, on the proxy body or the
//! G1.
//!
//! - [`episodes`]: seeded episode sets (same index = same layout and v_cmd
//!   for every condition; evaluation and demo streams disjoint);
//! - [`fleet`]: [`NavFleet`], a batch of bodies steered by `(dpsi, v*)`,
//!   and [`ProxyFleet`];
//! - [`rollout`]: the one rollout engine ([`evaluate_condition`],
//!   [`collect_demos`]);
//! - [`config`]: [`PipelineConfig`] (`configs/eval/*.toml`);
//! - [`pipeline`]: the one-command run: demos, distillation, every
//!   condition, records, report;
//! - [`cli`]: `lpnav eval`'s arguments.
pub mod episodes;
pub mod error;
pub mod fleet;
pub mod rollout;

pub use error::EvalError;
pub use fleet::{BodyStep, NavFleet, ProxyFleet};
pub use rollout::{collect_demos, evaluate_condition, DemoOptions, DemoStats, RolloutConfig, Student};
