//! Every setting of the deploy runtime, with the reason for each default.
//! `configs/deploy.toml` holds the same defaults as a file (a test keeps
//! them equal).
use crate::sim_robot::SimRobotConfig;
use lpnav_nav::NavConfig;
use lpnav_sim::robot::RobotConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The deploy runtime's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DeployConfig {
    /// Control rate, Hz. 50: the backbone's training policy rate (paper II-B).
    pub control_hz: f64,
    /// Gait clock period of the phase feature, s. Must equal the training
    /// env's `gait_period_s` (0.8 s) or the backbone sees a foreign clock.
    pub gait_period_s: f32,
    /// A goal from the bus older than this stops the robot, s. 0.5 s: an
    /// operator tool repeating at 5-10 Hz can drop a few messages, but a
    /// dead link halts the robot within half a metre at 1 m/s.
    pub command_timeout_s: f64,
    /// The goal counts as reached within this distance, m (the training
    /// termination's goal radius); the robot then stands.
    pub goal_radius_m: f32,
    /// Tilt of the base from upright beyond which the runtime switches to
    /// the damping mode, deg. 45: no recoverable walking pose leans that far.
    pub tilt_limit_deg: f64,
    /// Base height below which the runtime switches to the damping mode, m
    /// (used when the robot reports odometry). 0.35: the G1's pelvis stands
    /// at 0.78 m and is below 0.4 m only when it has fallen.
    pub min_base_height_m: f64,
    /// Joint damping of the damping mode (kp = 0), N m s/rad. 2.0: the
    /// joints go limp but a falling robot is slowed, as in Unitree's damping mode.
    pub damping_kd: f64,
    /// Publish telemetry every N control steps. 1 = 50 Hz: the recorder
    /// and the live view cope easily with 50 x ~2 kB/s.
    pub telemetry_every: u64,
    /// Torch threads for inference. 1: a 289-input MLP + CNN is faster on
    /// one thread than with thread hand-offs, and leaves cores to the robot.
    pub torch_threads: usize,
    /// Goal speeds above this are clamped to it (said once on stderr), m/s.
    /// 3.0: the top level of the training velocity curriculum
    /// (`levels_mps = [1, 2, 3]`); the safety filter's open-field cap is
    /// 3.6 m/s, faster than the backbone ever walked.
    pub max_goal_speed_mps: f32,
    /// A bus goal stamped more than this ahead of the robot's wall clock is
    /// refused and logged, s. 1.0: NTP-synchronised hosts differ by
    /// milliseconds; a larger lead is a wrong clock whose stamps would make
    /// every later goal look out of order.
    pub max_goal_clock_skew_s: f64,
    /// How a robot that does not stand at the backbone's nominal pose (a G1
    /// taken off its stand, straight-legged) is brought there first.
    pub stand_up: StandUpConfig,
    /// Sensors, safety filter and metric thresholds (shared with training).
    pub nav: NavConfig,
    /// The G1's PD gains and action scale (shared with training).
    pub robot: RobotConfig,
    /// The simulated robot.
    pub sim: SimRobotConfig,
    /// The real G1 over DDS (`lpnav deploy --robot unitree`).
    pub unitree: crate::unitree_robot::UnitreeConfig,
}

impl Default for DeployConfig {
    fn default() -> Self {
        Self {
            control_hz: 50.0,
            gait_period_s: 0.8,
            command_timeout_s: 0.5,
            goal_radius_m: 0.3,
            tilt_limit_deg: 45.0,
            min_base_height_m: 0.35,
            damping_kd: 2.0,
            telemetry_every: 1,
            torch_threads: 1,
            max_goal_speed_mps: 3.0,
            max_goal_clock_skew_s: 1.0,
            stand_up: StandUpConfig::default(),
            nav: NavConfig::default(),
            robot: RobotConfig::default(),
            sim: SimRobotConfig::default(),
            unitree: Default::default(),
        }
    }
}

/// The stand-up before the backbone engages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StandUpConfig {
    /// Seconds from the robot's first reading to the backbone taking over;
    /// 0 engages it at once. 2.0: the first half moves the joints smoothly
    /// from where they are to the nominal pose, the second holds it while
    /// the robot settles on both feet: the settled start the campaign's
    /// backbone trains on (`settled_start_*` in `[env.randomization]`).
    /// A backbone handed a straight-legged G1 (a stand's pose) meets joint
    /// offsets it never saw.
    pub seconds: f64,
    /// Stiffness (N m/rad) and damping (N m s/rad) of every joint while
    /// standing up. [500, 10]: the training's settled-start hold; the
    /// backbone's own gains cannot hold the G1 up without it.
    pub kp_kd: [f64; 2],
}

impl Default for StandUpConfig {
    fn default() -> Self {
        Self { seconds: 2.0, kp_kd: [500.0, 10.0] }
    }
}

/// A setting that is out of range, named by its TOML path.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("deploy config: {field} = {value} is invalid: {why}")]
    Field { field: &'static str, value: String, why: &'static str },
    #[error("deploy config: {0}")]
    Nav(#[from] lpnav_nav::error::ConfigError),
    #[error("deploy config: {0}")]
    Unitree(String),
    #[error("deploy config {path}: {reason}")]
    File { path: String, reason: String },
}

impl DeployConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = |field: &'static str, v: f64| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(ConfigError::Field { field, value: v.to_string(), why: "must be a positive number" })
            }
        };
        positive("control_hz", self.control_hz)?;
        positive("gait_period_s", self.gait_period_s as f64)?;
        positive("command_timeout_s", self.command_timeout_s)?;
        positive("goal_radius_m", self.goal_radius_m as f64)?;
        positive("tilt_limit_deg", self.tilt_limit_deg)?;
        positive("sim.physics_dt", self.sim.physics_dt)?;
        positive("max_goal_speed_mps", self.max_goal_speed_mps as f64)?;
        if !(self.max_goal_clock_skew_s >= 0.0 && self.max_goal_clock_skew_s.is_finite()) {
            return Err(ConfigError::Field {
                field: "max_goal_clock_skew_s",
                value: self.max_goal_clock_skew_s.to_string(),
                why: "must be a number of seconds >= 0",
            });
        }
        if !(self.damping_kd >= 0.0 && self.damping_kd.is_finite()) {
            return Err(ConfigError::Field { field: "damping_kd", value: self.damping_kd.to_string(), why: "must be >= 0" });
        }
        if !(self.stand_up.seconds >= 0.0 && self.stand_up.seconds.is_finite()) {
            return Err(ConfigError::Field {
                field: "stand_up.seconds",
                value: self.stand_up.seconds.to_string(),
                why: "must be a number of seconds >= 0",
            });
        }
        let [kp, kd] = self.stand_up.kp_kd;
        if !(kp > 0.0 && kp.is_finite() && kd >= 0.0 && kd.is_finite()) {
            return Err(ConfigError::Field {
                field: "stand_up.kp_kd",
                value: format!("[{kp}, {kd}]"),
                why: "must be a stiffness > 0 and a damping >= 0",
            });
        }
        if self.telemetry_every == 0 {
            return Err(ConfigError::Field { field: "telemetry_every", value: "0".into(), why: "must be at least 1" });
        }
        if self.torch_threads == 0 {
            return Err(ConfigError::Field { field: "torch_threads", value: "0".into(), why: "must be at least 1" });
        }
        self.nav.validate()?;
        self.unitree.validate().map_err(ConfigError::Unitree)?;
        Ok(())
    }

    /// Reads and validates a TOML file; unknown keys are errors.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let file = |reason: String| ConfigError::File { path: path.display().to_string(), reason };
        let text = std::fs::read_to_string(path).map_err(|e| file(e.to_string()))?;
        let cfg: Self = toml::from_str(&text).map_err(|e| file(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The control period, s.
    pub fn control_dt(&self) -> f64 {
        1.0 / self.control_hz
    }
}
