//! The robot interface the control loop runs behind: read the state, read
//! the ToF frame, send joint targets with PD gains, advance one tick.
//!
//! Two implementations: [`SimRobot`](crate::SimRobot) (MuJoCo G1, the
//! training world's code, physics at its own rate: sim2sim) and the real G1
//! over its DDS, [`UnitreeRobot`](crate::unitree_robot::UnitreeRobot)
//! (`rt/lowstate` in, `rt/lowcmd` out).

/// The robot's own estimate of its planar pose and velocity (odometry). The
/// sim robot reports the physics truth; a real robot its state estimator.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Odometry {
    /// Base position, odometry frame, m.
    pub base_pos: [f64; 3],
    /// Base linear velocity, body frame, m/s.
    pub lin_vel_body: [f64; 3],
}

/// One reading of the proprioceptive state (what `rt/lowstate` carries,
/// plus odometry when the robot has it).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RobotReading {
    /// Robot clock, s.
    pub time_s: f64,
    /// Joint positions, actuator order (the G1's 29 motors), rad.
    pub joint_pos: Vec<f64>,
    /// Joint velocities, rad/s.
    pub joint_vel: Vec<f64>,
    /// IMU angular velocity, body frame, rad/s.
    pub ang_vel_body: [f64; 3],
    /// IMU orientation (w, x, y, z).
    pub base_quat: [f64; 4],
    /// Gravity direction in the body frame (0, 0, -1 upright).
    pub projected_gravity: [f64; 3],
    /// Yaw of `base_quat`, rad.
    pub yaw: f64,
    pub odometry: Option<Odometry>,
    /// Left/right foot contact (force sensors or the sim's contacts).
    pub foot_contacts: [bool; 2],
    /// Body or foot touches an obstacle (the sim knows; a real robot reports false).
    pub contact_brush: bool,
    /// A termination-level collision (sim only).
    pub hard_collision: bool,
}

/// Joint-space command: PD targets with their gains, actuator order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointCommand {
    pub q_target: Vec<f64>,
    pub kp: Vec<f64>,
    pub kd: Vec<f64>,
}

/// What went wrong talking to a robot.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("robot `{robot}`: the joint command has {found} targets/gains, the robot has {expected} joints")]
    CommandSize { robot: String, expected: usize, found: usize },
    #[error("robot `{robot}`: non-finite joint command at joint {joint} ({what})")]
    NonFiniteCommand { robot: String, joint: usize, what: &'static str },
    #[error("robot `{robot}`: the simulation diverged at t = {time_s:.3} s")]
    Diverged { robot: String, time_s: f64 },
    #[error("robot `{robot}`: nothing on {topic} for {age_ms:.0} ms (limit {limit_ms:.0} ms): the robot or its link went silent")]
    Silent { robot: String, topic: &'static str, age_ms: f64, limit_ms: f64 },
    #[error("robot `{robot}`: {reason}")]
    Setup { robot: String, reason: String },
    #[error("robot `{robot}`: the state reading's `{field}` has {found} values, the robot has {expected} joints (refused: it would shift or overrun the observation)")]
    ReadingSize { robot: String, field: &'static str, expected: usize, found: usize },
    #[error("robot `{robot}`: the state reading's `{field}` is not finite at index {index}")]
    NonFiniteReading { robot: String, field: &'static str, index: usize },
}

impl RobotReading {
    /// Checks the reading against a robot of `joints` joints: per-joint
    /// vectors of exactly that length (a driver passing all 35 motor slots of
    /// Unitree's LowState, or fewer than the joints, is refused) and finite
    /// values everywhere the loop reads.
    pub fn check(&self, robot: &str, joints: usize) -> Result<(), RobotError> {
        for (field, values) in [("joint_pos", &self.joint_pos), ("joint_vel", &self.joint_vel)] {
            if values.len() != joints {
                return Err(RobotError::ReadingSize { robot: robot.into(), field, expected: joints, found: values.len() });
            }
        }
        let fixed: [(&'static str, &[f64]); 5] = [
            ("joint_pos", &self.joint_pos),
            ("joint_vel", &self.joint_vel),
            ("ang_vel_body", &self.ang_vel_body),
            ("projected_gravity", &self.projected_gravity),
            ("base_quat", &self.base_quat),
        ];
        for (field, values) in fixed {
            if let Some(index) = values.iter().position(|v| !v.is_finite()) {
                return Err(RobotError::NonFiniteReading { robot: robot.into(), field, index });
            }
        }
        if !self.yaw.is_finite() {
            return Err(RobotError::NonFiniteReading { robot: robot.into(), field: "yaw", index: 0 });
        }
        if let Some(o) = &self.odometry {
            for (field, values) in [("odometry.base_pos", &o.base_pos), ("odometry.lin_vel_body", &o.lin_vel_body)] {
                if let Some(index) = values.iter().position(|v| !v.is_finite()) {
                    return Err(RobotError::NonFiniteReading { robot: robot.into(), field, index });
                }
            }
        }
        Ok(())
    }
}

/// The damping command of `joints` joints: kp = 0, kd = `damping_kd`, the
/// targets at `q` (ignored with kp = 0, but finite for the robot's checks).
pub fn damping_command(q: &[f64], joints: usize, damping_kd: f64) -> JointCommand {
    let q_target = if q.len() == joints && q.iter().all(|v| v.is_finite()) { q.to_vec() } else { vec![0.0; joints] };
    JointCommand { q_target, kp: vec![0.0; joints], kd: vec![damping_kd; joints] }
}

/// A robot the 50 Hz loop can drive.
pub trait Robot {
    /// A short name for messages and telemetry.
    fn name(&self) -> &str;
    /// Joint names, actuator order.
    fn joint_names(&self) -> &[String];
    /// The latest proprioceptive state.
    fn read_state(&mut self) -> Result<RobotReading, RobotError>;
    /// Writes the latest normalised ToF frame (front, left, right; 1 = no
    /// return) into `out`; true when it is a new 12 Hz reading.
    fn read_rays(&mut self, out: &mut [f32]) -> Result<bool, RobotError>;
    /// Sends joint targets and PD gains (applied until the next command).
    fn send(&mut self, command: &JointCommand) -> Result<(), RobotError>;
    /// Lets `dt` seconds of robot time pass. The sim robot steps its physics;
    /// a real robot's own control runs on, so its `advance` returns at once.
    fn advance(&mut self, dt: f64) -> Result<(), RobotError>;
    /// Brings the robot to a safe stop: every joint limp with damping only
    /// (kp = 0, kd = `damping_kd`), as Unitree's damping mode, held until a
    /// new command. The runtime calls it on every way out of its loop (an
    /// error, Ctrl-C or a signal, the end of a run, being dropped), so a robot
    /// never keeps the last PD targets of a stride it is no longer taking.
    /// It must work from any state, also after an error of the robot itself.
    fn safe_stop(&mut self, damping_kd: f64) -> Result<(), RobotError>;
    /// Whether the runtime must stand the robot up (`[stand_up]`) before
    /// the backbone engages: true for a real robot, which starts wherever
    /// its stand left it; the sim robot starts at the training start pose.
    fn needs_stand_up(&self) -> bool {
        true
    }
}

/// Checks a command's sizes and values against `joints` (shared by every
/// implementation so that a bad command is refused the same way).
pub fn check_command(robot: &str, joints: usize, command: &JointCommand) -> Result<(), RobotError> {
    for len in [command.q_target.len(), command.kp.len(), command.kd.len()] {
        if len != joints {
            return Err(RobotError::CommandSize { robot: robot.into(), expected: joints, found: len });
        }
    }
    for (what, values) in [("q_target", &command.q_target), ("kp", &command.kp), ("kd", &command.kd)] {
        if let Some(joint) = values.iter().position(|v| !v.is_finite()) {
            return Err(RobotError::NonFiniteCommand { robot: robot.into(), joint, what });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{Odometry, RobotReading};

    fn upright(joints: usize) -> RobotReading {
        RobotReading {
            time_s: 0.0,
            joint_pos: vec![0.0; joints],
            joint_vel: vec![0.0; joints],
            ang_vel_body: [0.0; 3],
            base_quat: [1.0, 0.0, 0.0, 0.0],
            projected_gravity: [0.0, 0.0, -1.0],
            yaw: 0.0,
            odometry: Some(Odometry { base_pos: [0.0; 3], lin_vel_body: [0.0; 3] }),
            foot_contacts: [true; 2],
            contact_brush: false,
            hard_collision: false,
        }
    }

    #[test]
    fn a_non_finite_state_value_is_refused_naming_field_and_index() {
        assert!(upright(29).check("sim", 29).is_ok());
        let spoilt: [(fn(&mut RobotReading), &str); 4] = [
            (|r| r.joint_vel[3] = f64::NAN, "the state reading's `joint_vel` is not finite at index 3"),
            (|r| r.base_quat[2] = f64::INFINITY, "`base_quat` is not finite at index 2"),
            (|r| r.yaw = f64::NAN, "`yaw` is not finite at index 0"),
            (
                |r| r.odometry.as_mut().into_iter().for_each(|o| o.lin_vel_body[1] = f64::NEG_INFINITY),
                "`odometry.lin_vel_body` is not finite at index 1",
            ),
        ];
        for (spoil, says) in spoilt {
            let mut reading = upright(29);
            spoil(&mut reading);
            let err = reading.check("sim", 29).expect_err(says).to_string();
            assert!(err.starts_with("robot `sim`: ") && err.contains(says), "{err}");
        }
    }
}
