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
//! run_learner(&bus, &dir, &LearnerConfig::default(), &Default::default(), &Default::default(), &Default::default(), None, false, &stop)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
pub mod curves;
mod learner;
mod live;
mod rundir;

pub use learner::{auto_learner_threads, machine_cores, run_learner, ActorIntake, LagHistogram, LearnerConfig, LearnerError, LearnerSummary};
pub use learner::{check_arrival, new_learner_epoch, ChunkRefusal, RefusedChunks, MAX_TIMEOUT_S, META_CURRICULUM};
pub use rundir::{RunDir, RunDirError};

/// Redraws `curves.png` of a run from its `scalars.csv`.
pub fn redraw_curves(dir: &RunDir) -> Result<std::path::PathBuf, LearnerError> {
    let io = |source| LearnerError::Io { path: dir.scalars().display().to_string(), source };
    let log = curves::ScalarLog::open(&dir.scalars(), true).map_err(io)?;
    log.save_png(&dir.curves()).map_err(|e| LearnerError::Io { path: dir.curves().display().to_string(), source: std::io::Error::other(e.to_string()) })?;
    Ok(dir.curves())
}
