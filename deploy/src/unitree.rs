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
//! [`crate::unitree_robot::UnitreeRobot`] speaks this DDS itself (RustDDS
//! linked into the deploy binary; ARCHITECTURE.md says why not Zenoh's DDS
//! bridge). This module holds what does not need a network: the wire types
//! exactly as Unitree's IDL declares them, the CRC the robot checks, and the
//! conversions to and from the runtime's [`RobotReading`] and
//! [`JointCommand`].
//!
//! ```
//! use lpnav_deploy::unitree::{lowcmd_crc, LowCmd};
//! let mut cmd = LowCmd::default();
//! cmd.crc = lowcmd_crc(&cmd);
//! assert_eq!(lowcmd_crc(&cmd), cmd.crc); // the crc field itself is not covered
//! ```
//!
//! Joint order needs no remapping: the menagerie G1 model's actuator order
//! is Unitree's 29-DoF motor index order ([`UNITREE_G1_MOTORS`]; a test
//! checks it against the model). Motors 29..35 of the message are unused on
//! the 29-DoF G1 and are sent with `mode = 0` (disabled).
use crate::robot::{check_command, JointCommand, RobotError, RobotReading};
use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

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

/// One `motor_cmd` entry of `LowCmd_` (`unitree_hg::msg::dds_::MotorCmd_`).
/// Field order and types are the IDL's: serde writes them as plain CDR.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MotorCommand {
    /// 1 = enabled (servo), 0 = disabled.
    pub mode: u8,
    pub q: f32,
    pub dq: f32,
    pub tau: f32,
    pub kp: f32,
    pub kd: f32,
    pub reserve: u32,
}

/// DDS type name of [`LowCmd`] (Unitree SDK2, G1 and H1-2 "hg" messages).
pub const LOWCMD_TYPE: &str = "unitree_hg::msg::dds_::LowCmd_";
/// DDS type name of [`LowState`].
pub const LOWSTATE_TYPE: &str = "unitree_hg::msg::dds_::LowState_";
/// Topic the robot reads joint commands from.
pub const LOWCMD_TOPIC: &str = "rt/lowcmd";
/// Topic the robot publishes its state on, 500 Hz.
pub const LOWSTATE_TOPIC: &str = "rt/lowstate";

/// `unitree_hg::msg::dds_::LowCmd_`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LowCmd {
    /// 0 = ankle pitch/roll (PR) mode.
    pub mode_pr: u8,
    /// The robot variant, echoed from [`LowState::mode_machine`].
    pub mode_machine: u8,
    #[serde(with = "BigArray")]
    pub motor_cmd: [MotorCommand; LOWCMD_MOTORS],
    pub reserve: [u32; 4],
    /// [`lowcmd_crc`] of the message; the robot drops a command that fails it.
    pub crc: u32,
}

impl Default for LowCmd {
    fn default() -> Self {
        Self { mode_pr: 0, mode_machine: 0, motor_cmd: [MotorCommand::default(); LOWCMD_MOTORS], reserve: [0; 4], crc: 0 }
    }
}

/// `unitree_hg::msg::dds_::IMUState_`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ImuState {
    /// w, x, y, z.
    pub quaternion: [f32; 4],
    /// Body rates, rad/s.
    pub gyroscope: [f32; 3],
    pub accelerometer: [f32; 3],
    pub rpy: [f32; 3],
    pub temperature: i16,
}

/// `unitree_hg::msg::dds_::MotorState_`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MotorState {
    pub mode: u8,
    pub q: f32,
    pub dq: f32,
    pub ddq: f32,
    pub tau_est: f32,
    pub temperature: [i16; 2],
    pub vol: f32,
    pub sensor: [u32; 2],
    pub motorstate: u32,
    pub reserve: [u32; 4],
}

/// `unitree_hg::msg::dds_::LowState_`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LowState {
    pub version: [u32; 2],
    pub mode_pr: u8,
    /// The robot variant (unitree_ros `g1_description`: 11-16 are 29-DoF
    /// G1s, 4 and 10 are 23-DoF G1s).
    pub mode_machine: u8,
    /// Robot clock, ms.
    pub tick: u32,
    pub imu_state: ImuState,
    #[serde(with = "BigArray")]
    pub motor_state: [MotorState; LOWCMD_MOTORS],
    #[serde(with = "BigArray")]
    pub wireless_remote: [u8; 40],
    pub reserve: [u32; 4],
    /// [`lowstate_crc`] of the message.
    pub crc: u32,
}

impl Default for LowState {
    fn default() -> Self {
        Self {
            version: [0; 2],
            mode_pr: 0,
            mode_machine: 0,
            tick: 0,
            imu_state: ImuState::default(),
            motor_state: [MotorState::default(); LOWCMD_MOTORS],
            wireless_remote: [0; 40],
            reserve: [0; 4],
            crc: 0,
        }
    }
}

/// Unitree's `crc32_core` over 32-bit words. Its bit loop (shift, xor the
/// polynomial on a set top bit, xor it again on a set data bit) is
/// CRC-32/MPEG-2 (polynomial 0x04C11DB7, initial value all ones, no
/// reflection, no final xor) over each word's bits from the top: the `crc`
/// crate's table-driven CRC_32_MPEG_2 over the words' big-endian bytes.
pub fn crc32_core(words: impl IntoIterator<Item = u32>) -> u32 {
    const MPEG_2: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_MPEG_2);
    let mut digest = MPEG_2.digest();
    for word in words {
        digest.update(&word.to_be_bytes());
    }
    digest.finalize()
}

/// Bytes of a message in the SDK's C struct layout (natural alignment,
/// little-endian), which is what the CRC covers, not the CDR on the wire.
#[derive(Default)]
struct CLayout(Vec<u8>);

impl CLayout {
    fn align(&mut self, to: usize) {
        while self.0.len() % to != 0 {
            self.0.push(0);
        }
    }
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u16(&mut self, v: u16) {
        self.align(2);
        self.0.extend(v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.0.extend(v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }
    /// The words the CRC runs over: every whole word but the last (the crc field).
    fn crc(mut self) -> u32 {
        self.align(4);
        let words = self.0.len() / 4 - 1;
        crc32_core(self.0.chunks_exact(4).take(words).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])))
    }
}

/// The CRC a G1 checks on a `LowCmd_` (the `crc` field is not covered).
pub fn lowcmd_crc(cmd: &LowCmd) -> u32 {
    let mut b = CLayout::default();
    b.u8(cmd.mode_pr);
    b.u8(cmd.mode_machine);
    for m in &cmd.motor_cmd {
        b.align(4);
        b.u8(m.mode);
        for v in [m.q, m.dq, m.tau, m.kp, m.kd] {
            b.f32(v);
        }
        b.u32(m.reserve);
    }
    for r in cmd.reserve {
        b.u32(r);
    }
    b.u32(cmd.crc);
    b.crc()
}

/// The CRC of a `LowState_` as the robot computes it.
pub fn lowstate_crc(state: &LowState) -> u32 {
    let mut b = CLayout::default();
    for v in state.version {
        b.u32(v);
    }
    b.u8(state.mode_pr);
    b.u8(state.mode_machine);
    b.u32(state.tick);
    let imu = &state.imu_state;
    for v in imu.quaternion.iter().chain(&imu.gyroscope).chain(&imu.accelerometer).chain(&imu.rpy) {
        b.f32(*v);
    }
    b.u16(imu.temperature as u16);
    for m in &state.motor_state {
        b.align(4);
        b.u8(m.mode);
        for v in [m.q, m.dq, m.ddq, m.tau_est] {
            b.f32(v);
        }
        for t in m.temperature {
            b.u16(t as u16);
        }
        b.f32(m.vol);
        for v in m.sensor.iter().chain([&m.motorstate]).chain(&m.reserve) {
            b.u32(*v);
        }
    }
    for v in state.wireless_remote {
        b.u8(v);
    }
    for r in state.reserve {
        b.u32(r);
    }
    b.u32(state.crc);
    b.crc()
}

/// `mode_machine` values of 29-DoF G1s (unitree_ros `g1_description`:
/// `g1_29dof_mode_11` .. `_16`), whose motors 0..29 are [`UNITREE_G1_MOTORS`].
pub const G1_29DOF_MODE_MACHINES: [u8; 6] = [11, 12, 13, 14, 15, 16];
/// `mode_machine` values of 23-DoF G1s (no waist roll/pitch, no wrist pitch/yaw).
pub const G1_23DOF_MODE_MACHINES: [u8; 2] = [4, 10];

/// Why a `LowState_` cannot drive this policy.
pub fn check_robot_variant(mode_machine: u8, accepted: &[u8]) -> Result<(), String> {
    if accepted.contains(&mode_machine) {
        return Ok(());
    }
    if G1_23DOF_MODE_MACHINES.contains(&mode_machine) {
        return Err(format!(
            "rt/lowstate reports mode_machine {mode_machine}: a 23-DoF G1 (no waist roll/pitch, no wrist pitch/yaw), \
             whose 23 motors are not the 29 of this policy (motor 13 is `waist_roll_joint` here)"
        ));
    }
    Err(format!(
        "rt/lowstate reports mode_machine {mode_machine}, not a 29-DoF G1 variant this deploy accepts {accepted:?}: \
         its motor count and order are unknown (add it to [unitree].accepted_mode_machines only for a 29-DoF G1 \
         whose motors are ordered as lpnav_deploy::unitree::UNITREE_G1_MOTORS)"
    ))
}

/// The runtime's reading from a `LowState_`: the 29 motors of the G1 in
/// motor order, the IMU's attitude and rates. The LowState carries no
/// odometry; [`crate::unitree_robot`] adds it from its own topic.
pub fn reading_from_lowstate(state: &LowState, time_s: f64) -> RobotReading {
    let joints = UNITREE_G1_MOTORS.len();
    let q = state.imu_state.quaternion.map(|v| v as f64);
    let [w, x, y, z] = q;
    let rot = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    // Same conventions as the sim robot's reading (lpnav_sim::state).
    let projected_gravity = rot.inverse_transform_vector(&nalgebra::Vector3::new(0.0, 0.0, -1.0)).into();
    let yaw = lpnav_sim::state::yaw_of(q);
    RobotReading {
        time_s,
        joint_pos: state.motor_state[..joints].iter().map(|s| s.q as f64).collect(),
        joint_vel: state.motor_state[..joints].iter().map(|s| s.dq as f64).collect(),
        ang_vel_body: state.imu_state.gyroscope.map(|v| v as f64),
        base_quat: q,
        projected_gravity,
        yaw,
        odometry: None,
        foot_contacts: [false; 2],
        contact_brush: false,
        hard_collision: false,
    }
}

/// The `LowCmd_` for a joint command, with its CRC; `mode_machine` is the
/// robot's own (Unitree's examples echo it), `answers_tick` the `tick` of the
/// state it was computed from, carried in `reserve[0]` (the robot ignores
/// the reserve words; a stand-in measures the loop's latency with it).
pub fn lowcmd(command: &JointCommand, mode_machine: u8, answers_tick: u32) -> Result<LowCmd, RobotError> {
    let mut cmd = LowCmd { mode_machine, motor_cmd: motor_commands(command)?, reserve: [answers_tick, 0, 0, 0], ..Default::default() };
    cmd.crc = lowcmd_crc(&cmd);
    Ok(cmd)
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
            reserve: 0,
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

    /// Messages whose CRC Unitree's Python SDK (`unitree_sdk2py.utils.crc.CRC().Crc`, 1.0.3) gives as below.
    #[test]
    fn crcs_agree_with_unitrees_sdk() {
        let mut cmd = LowCmd { mode_machine: 15, ..Default::default() };
        for (i, m) in cmd.motor_cmd.iter_mut().take(29).enumerate() {
            // As Python computes it: in f64, then rounded to the float32 field.
            *m = MotorCommand { mode: 1, q: (0.01 * i as f64) as f32, kp: 40.0, kd: 1.0, ..Default::default() };
        }
        cmd.reserve[0] = 7;
        assert_eq!(lowcmd_crc(&cmd), 0x0cf9_371c);
        cmd.crc = 0xdead_beef;
        assert_eq!(lowcmd_crc(&cmd), 0x0cf9_371c, "the crc field is not covered");
        cmd.motor_cmd[3].kp = 41.0;
        assert_ne!(lowcmd_crc(&cmd), 0x0cf9_371c);

        let mut state = LowState { mode_machine: 15, tick: 1234, ..Default::default() };
        state.imu_state.quaternion = [1.0, 0.0, 0.0, 0.0];
        state.imu_state.temperature = -3;
        for (i, m) in state.motor_state.iter_mut().take(29).enumerate() {
            m.q = (-0.02 * i as f64) as f32;
            m.dq = 0.5;
            m.temperature = [30, -1];
        }
        state.wireless_remote[3] = 9;
        assert_eq!(lowstate_crc(&state), 0x0af9_ed9f);
    }

    #[test]
    fn a_lowcmd_carries_its_crc_the_robots_variant_and_the_answered_tick() {
        let n = UNITREE_G1_MOTORS.len();
        let cmd = JointCommand { q_target: vec![0.1; n], kp: vec![40.0; n], kd: vec![2.0; n] };
        let msg = lowcmd(&cmd, 15, 4242).expect("valid command");
        assert_eq!((msg.mode_machine, msg.reserve[0]), (15, 4242));
        assert_eq!(msg.crc, lowcmd_crc(&msg));
    }

    #[test]
    fn only_29_dof_variants_pass_and_a_refusal_names_the_variant() {
        for m in G1_29DOF_MODE_MACHINES {
            check_robot_variant(m, &G1_29DOF_MODE_MACHINES).expect("29-DoF");
        }
        let e = check_robot_variant(10, &G1_29DOF_MODE_MACHINES).unwrap_err();
        assert!(e.contains("mode_machine 10") && e.contains("23-DoF"), "{e}");
        let e = check_robot_variant(99, &G1_29DOF_MODE_MACHINES).unwrap_err();
        assert!(e.contains("mode_machine 99") && e.contains("accepted_mode_machines"), "{e}");
    }

    #[test]
    fn a_lowstate_reads_as_the_sim_robot_reads_its_state() {
        let mut state = LowState::default();
        // 90 degrees of yaw, then upright: gravity straight down the body z.
        let h = std::f32::consts::FRAC_PI_4;
        state.imu_state.quaternion = [h.cos(), 0.0, 0.0, h.sin()];
        state.imu_state.gyroscope = [0.1, 0.2, 0.3];
        for (i, m) in state.motor_state.iter_mut().enumerate() {
            m.q = i as f32;
        }
        let r = reading_from_lowstate(&state, 1.5);
        assert_eq!(r.joint_pos.len(), 29, "motors 29..35 are not joints of the G1");
        assert_eq!(r.joint_pos[28], 28.0);
        assert!((r.yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-6);
        assert!((r.projected_gravity[2] + 1.0).abs() < 1e-6 && r.projected_gravity[0].abs() < 1e-6);
        assert!((r.ang_vel_body[2] - 0.3).abs() < 1e-6);
        r.check("g1", 29).expect("a valid reading");
    }
}
