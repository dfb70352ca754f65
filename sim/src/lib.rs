//! The G1 world every actor, the evaluator and the deploy sim-robot step.
//!
//! This crate owns everything that needs MuJoCo: the training scene derived
//! from the menagerie G1 ([`scene`]: primitive colliders, no meshes, a pool
//! of obstacle boxes), the robot's PD actuation with mjlab's gains
//! ([`robot`]), seeded task layouts placed into the box pool without
//! recompiling ([`layouts`]), reading the physical state and classifying
//! contacts ([`state`]), casting the three ToF groups with MuJoCo rays
//! ([`tof`]), the observation layouts as named terms ([`obs`]) and the
//! per-episode domain randomisation of the physics ([`randomize`]).
//! Physics-free navigation logic (commands, safety filter, rewards,
//! metrics, proxy body) lives in `lpnav-nav`.
//!
//! ```no_run
//! use lpnav_sim::{layouts, robot, scene};
//! use lpnav_proto::layout::LayoutFamily;
//! let mut model = scene::load_training_model(16, &scene::default_cache_dir())?;
//! let g1 = robot::G1::configure(&mut model, &robot::RobotConfig::default())?;
//! let layout = layouts::generate(&Default::default(), LayoutFamily::OpenWall, 7);
//! let mut data = lpnav_mujoco::Data::new(&model);
//! g1.reset_pose(&model, &mut data, 0.0, 0.0, 0.0);
//! layouts::ObstaclePool::find(&model).apply(&mut model, &mut data, &layout)?;
//! data.forward(&model);
//! data.step(&model);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
pub mod env;
pub mod layouts;
pub mod obs;
pub mod randomize;
pub mod render;
pub mod robot;
pub mod scene;
pub mod state;
pub mod symmetry;
pub mod tof;
