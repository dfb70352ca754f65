//! The PPO learner process: subscribes to every actor's trajectory chunks,
//! assembles batches (K chunks, or one from every live actor), runs PPO
//! (`lpnav-ppo`) on CPU or CUDA, and broadcasts versioned weights, which a
//! late-joining actor can also fetch with a query. It measures policy lag
//! per sample (learner version minus behaviour version), drops chunks older
//! than a bound, and never waits on an actor that left. Checkpoints are
//! atomic and `resume` continues at the same iteration.
//!
//! ```no_run
//! use lpnav_learner::{run_learner, LearnerConfig, RunDir};
//! use lpnav_bus::{Bus, BusConfig};
//! use std::sync::atomic::AtomicBool;
//! let bus = Bus::open(&BusConfig::local_hub("run-1"))?;
//! let dir = RunDir::create("runs/run-1".as_ref())?;
//! let stop = AtomicBool::new(false);
//! run_learner(&bus, &dir, &LearnerConfig::default(), &Default::default(), &Default::default(), false, &stop)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
mod curves;
mod learner;
mod rundir;

pub use learner::{run_learner, LagHistogram, LearnerConfig, LearnerError, LearnerSummary};
pub use rundir::RunDir;
