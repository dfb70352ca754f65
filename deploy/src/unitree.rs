//! The seam to the real Unitree G1.
//!
//! The G1's low-level interface is DDS (CycloneDDS, `unitree_hg` IDL):
//!
//! | topic | type | direction | what the runtime uses |
//! |---|---|---|---|
//! | `rt/lowstate` | `unitree_hg::msg::dds_::LowState_` | robot -> us, 500 Hz | `motor_state[i].q`, `.dq` (i < 29), `imu_state.quaternion` (w, x, y, z), `imu_state.gyroscope` (body rad/s) |
//! | `rt/lowcmd` | `unitree_hg::msg::dds_::LowCmd_` | us -> robot | `motor_cmd[i].{mode = 1, q, dq = 0, tau = 0, kp, kd}`, `mode_pr = 0` (pitch/roll ankle mode), CRC32 over the struct |
//! | `rt/sportmodestate` or an external estimator | | robot -> us | planar odometry (position, body velocity) for [`Odometry`](crate::Odometry) |
//!
//! The intended path is Zenoh's DDS bridge (`zenoh-bridge-dds`, run on the
//! robot's computer): it maps each DDS topic to a Zenoh key of the same name
//! carrying the CDR-encoded sample, so the runtime joins the same Zenoh
//! network as the telemetry tools and needs no DDS stack of its own. A
//! `Robot` implementation for the hardware then (1) subscribes `rt/lowstate`
//! and decodes the CDR fields listed above into a
//! [`RobotReading`](crate::RobotReading), (2) receives the three ToF grids
//! from the sensor driver's key, (3) encodes [`motor_commands`]' output into
//! a `LowCmd_` with its CRC and puts it on `rt/lowcmd` every step, and (4)
//! returns from `advance` at once (the robot's own 500 Hz PD runs on).
//!
//! Joint order needs no remapping: the menagerie G1 model's actuator order
//! is Unitree's 29-DoF motor index order ([`UNITREE_G1_MOTORS`]; a test
//! checks it against the model). Motors 29..35 of the message are unused on
//! the 29-DoF G1 and are sent with `mode = 0` (disabled).
use crate::robot::{check_command, JointCommand, RobotError};

/// Unitree's G1 29-DoF motor index order (`G1JointIndex` in unitree_sdk2),
/// named as the menagerie model names the joints.
pub const UNITREE_G1_MOTORS: [&str; 29] = [
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "left_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
    "right_wrist_roll_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
];

/// Motor slots in a `LowCmd_` / `LowState_` message.
pub const LOWCMD_MOTORS: usize = 35;

/// One `motor_cmd` entry of `LowCmd_`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorCommand {
    /// 1 = enabled (servo), 0 = disabled.
    pub mode: u8,
    pub q: f32,
    pub dq: f32,
    pub tau: f32,
    pub kp: f32,
    pub kd: f32,
}

/// The 35 `motor_cmd` entries for a joint command in our actuator order.
pub fn motor_commands(command: &JointCommand) -> Result<[MotorCommand; LOWCMD_MOTORS], RobotError> {
    check_command("g1", UNITREE_G1_MOTORS.len(), command)?;
    let mut out = [MotorCommand::default(); LOWCMD_MOTORS];
    for (i, m) in out.iter_mut().take(UNITREE_G1_MOTORS.len()).enumerate() {
        *m = MotorCommand {
            mode: 1,
            q: command.q_target[i] as f32,
            dq: 0.0,
            tau: 0.0,
            kp: command.kp[i] as f32,
            kd: command.kd[i] as f32,
        };
    }
    Ok(out)
}

/// Checks that a model's actuated joints come in Unitree's motor order;
/// the error names the first joint out of place.
pub fn check_motor_order(joint_names: &[String]) -> Result<(), String> {
    if joint_names.len() != UNITREE_G1_MOTORS.len() {
        return Err(format!("{} actuated joints, the G1 has {}", joint_names.len(), UNITREE_G1_MOTORS.len()));
    }
    for (i, (ours, theirs)) in joint_names.iter().zip(UNITREE_G1_MOTORS).enumerate() {
        if ours != theirs {
            return Err(format!("actuator {i} is `{ours}`, Unitree motor {i} is `{theirs}`"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motor_commands_fill_29_servos_and_disable_the_rest() {
        let n = UNITREE_G1_MOTORS.len();
        let cmd = JointCommand { q_target: (0..n).map(|i| i as f64 * 0.01).collect(), kp: vec![40.0; n], kd: vec![2.0; n] };
        let m = motor_commands(&cmd).expect("valid command");
        assert!(m[..n].iter().all(|c| c.mode == 1 && c.kp == 40.0 && c.kd == 2.0));
        assert!((m[3].q - 0.03).abs() < 1e-6);
        assert!(m[n..].iter().all(|c| c.mode == 0 && c.kp == 0.0));
        let bad = JointCommand { kp: vec![f64::NAN; n], ..cmd };
        let e = motor_commands(&bad).unwrap_err().to_string();
        assert!(e.contains("joint 0") && e.contains("kp"), "{e}");
    }
}
