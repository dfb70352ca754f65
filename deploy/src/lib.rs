//! The deploy runtime (paper Fig. 1, planner-free inference): a 50 Hz
//! control loop behind a [`Robot`] interface that turns proprioception,
//! the three ToF grids and a staged body-frame goal into joint targets —
//! goal controller (R1) or local planner for the heading, the safety filter
//! always after it, the frozen backbone last — with a damping mode on a
//! fall, a stop on stale commands, live weight following, and telemetry on
//! `lpnav/<source>/telemetry/<stream>` for `lpnav telemetry` / `lpnav record`.
//! Implementations of [`Robot`]: [`SimRobot`] (MuJoCo G1, sim2sim) and
//! [`UnitreeRobot`] (the real G1 over Unitree SDK2's DDS, [`unitree`]).
//!
//! ```no_run
//! use lpnav_deploy::{DeployConfig, GoalSource, JointTable, Runtime, RuntimeIo, SimRobot, RunOptions};
//! use lpnav_proto::layout::LayoutFamily;
//! use std::sync::atomic::AtomicBool;
//!
//! let cfg = DeployConfig::default();
//! let model = lpnav_sim::scene::load_training_model(16, &lpnav_sim::scene::default_cache_dir())?;
//! let layout = lpnav_sim::layouts::generate(&Default::default(), LayoutFamily::OpenWall, 3);
//! let robot = SimRobot::new(&model, &cfg.robot, &cfg.nav.sensors, &layout, cfg.sim.clone())?;
//! let joints = JointTable::from_g1(robot.g1());
//! let (backbone, version) = lpnav_deploy::weights::load_backbone("runs/smoke/weights.safetensors".as_ref())?;
//! let goal = GoalSource::Fixed { goal_body: [6.0, 0.0], speed: 0.8 };
//! let mut rt = Runtime::new(cfg, robot, joints, backbone, version, goal, RuntimeIo::default())?;
//! let summary = rt.run(&RunOptions { duration_s: Some(5.0), realtime: false }, &AtomicBool::new(false), None)?;
//! println!("{summary}");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
pub mod config;
pub mod goal;
pub mod planner;
pub mod robot;
pub mod runtime;
pub mod sim_robot;
pub mod timing;
pub mod unitree;
pub mod unitree_robot;
pub mod weights;

pub use config::DeployConfig;
pub use goal::{GoalSource, GoalState, GoalTracker};
pub use planner::PlannerDriver;
pub use robot::{JointCommand, Odometry, Robot, RobotError, RobotReading};
pub use runtime::{DeployError, JointTable, Mode, RunOptions, RunSummary, Runtime, RuntimeCounters, RuntimeIo};
pub use sim_robot::{SimRobot, SimRobotConfig};
pub use unitree_robot::{UnitreeConfig, UnitreeRobot};
pub use timing::{LoopStats, Quantiles, TimingSummary};
pub mod cli;
pub mod bench;
