//! The real G1 behind the [`Robot`] interface, over the robot's own DDS.
//!
//! Reads `rt/lowstate` (Unitree SDK2's `unitree_hg` `LowState_`, 500 Hz),
//! writes `rt/lowcmd` (`LowCmd_` with its CRC) once per control step, and
//! takes the two readings a stock G1 does not publish from lpnav's own
//! topics: the three ToF grids (`rt/lpnav/tof`, [`TofFrame`]) from the
//! sensor driver and planar odometry (`rt/lpnav/odom`, [`OdometryMsg`])
//! from a state estimator. Both are plain fixed-size IDL structs:
//!
//! ```text
//! module lpnav { module msg { module dds_ {
//!   @final struct TofFrame_ { uint32 sequence; float ranges_m[192]; };  // front, left, right; 8x8 each, row-major; +inf = no return
//!   @final struct Odometry_ { float position[3]; float lin_vel_body[3]; };
//! }; }; };
//! ```
//!
//! Fail-safe: a `LowState_` older than `state_timeout_s`, a bad CRC streak
//! or a robot variant whose motors are not the policy's is an error, and the
//! runtime answers every error with [`Robot::safe_stop`] (damping).
//!
//! ```no_run
//! use lpnav_deploy::unitree_robot::{UnitreeConfig, UnitreeRobot};
//! let cfg = UnitreeConfig { domain_id: 1, ..Default::default() };
//! let robot = UnitreeRobot::connect(&cfg, &Default::default())?;
//! println!("G1 mode_machine {}", robot.mode_machine());
//! # Ok::<(), lpnav_deploy::RobotError>(())
//! ```
use crate::robot::{damping_command, JointCommand, Odometry, Robot, RobotError, RobotReading};
use crate::unitree::{
    check_robot_variant, lowcmd, lowstate_crc, reading_from_lowstate, LowCmd, LowState, G1_29DOF_MODE_MACHINES,
    LOWCMD_TOPIC, LOWCMD_TYPE, LOWSTATE_TOPIC, LOWSTATE_TYPE, UNITREE_G1_MOTORS,
};
use lpnav_nav::raygrid::{RaycastGrid, SensorConfig};
use lpnav_proto::messages::{RAY_GROUPS, RAY_ZONES};
use rustdds::no_key::{DataReader, DataWriter};
use rustdds::{
    policy, CDRDeserializerAdapter, CDRSerializerAdapter, DomainParticipant, DomainParticipantBuilder, QosPolicyBuilder,
    TopicKind,
};
use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;
use std::net::IpAddr;
use std::time::{Duration, Instant};

/// Rays in one ToF frame.
pub const TOF_RAYS: usize = RAY_GROUPS * RAY_ZONES;
/// DDS type name of [`TofFrame`].
pub const TOF_TYPE: &str = "lpnav::msg::dds_::TofFrame_";
/// DDS type name of [`OdometryMsg`].
pub const ODOMETRY_TYPE: &str = "lpnav::msg::dds_::Odometry_";

/// `lpnav::msg::dds_::TofFrame_`: one reading of the three 8x8 grids.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TofFrame {
    /// Counts frames; a repeated sequence is not a new reading.
    pub sequence: u32,
    /// Distances, m, front/left/right x 64 zones; +inf = no return, NaN = a
    /// zone that failed (the safety filter then stops the robot).
    #[serde(with = "BigArray")]
    pub ranges_m: [f32; TOF_RAYS],
}

/// `lpnav::msg::dds_::Odometry_`: the estimator's planar pose and velocity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OdometryMsg {
    /// Base position in the odometry frame, m.
    pub position: [f32; 3],
    /// Base linear velocity, body frame, m/s.
    pub lin_vel_body: [f32; 3],
}

/// How to reach the G1 (`[unitree]` in the deploy config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UnitreeConfig {
    /// DDS domain. 0: the G1's own network (Unitree's unitree_mujoco uses 1).
    pub domain_id: u16,
    /// Local IP addresses DDS announces and joins multicast on (the
    /// interface facing the robot, e.g. 192.168.123.x); empty = every one.
    pub interface_addresses: Vec<String>,
    /// A `LowState_` older than this stops the loop with damping, s. 0.04:
    /// two control steps, 20 states at 500 Hz; damping then starts within
    /// one more step, well inside 100 ms.
    pub state_timeout_s: f64,
    /// How long `connect` waits for the first `LowState_`, s.
    pub connect_timeout_s: f64,
    /// `mode_machine` values accepted as a 29-DoF G1 in Unitree motor order.
    pub accepted_mode_machines: Vec<u8>,
    /// Topic of the ToF sensor driver's [`TofFrame`]s.
    pub tof_topic: String,
    /// Topic of the state estimator's [`OdometryMsg`]s.
    pub odometry_topic: String,
    /// An odometry message older than this is not used (the runtime then
    /// stops: the goal controllers need a pose), s.
    pub odometry_timeout_s: f64,
}

impl Default for UnitreeConfig {
    fn default() -> Self {
        Self {
            domain_id: 0,
            interface_addresses: Vec::new(),
            state_timeout_s: 0.04,
            connect_timeout_s: 5.0,
            accepted_mode_machines: G1_29DOF_MODE_MACHINES.to_vec(),
            tof_topic: "rt/lpnav/tof".into(),
            odometry_topic: "rt/lpnav/odom".into(),
            odometry_timeout_s: 0.1,
        }
    }
}

impl UnitreeConfig {
    /// Range-checks the settings; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        for (field, v) in [
            ("unitree.state_timeout_s", self.state_timeout_s),
            ("unitree.connect_timeout_s", self.connect_timeout_s),
            ("unitree.odometry_timeout_s", self.odometry_timeout_s),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!("{field} = {v}: must be a positive number of seconds"));
            }
        }
        if self.domain_id > 232 {
            return Err(format!("unitree.domain_id = {}: DDS domains are 0..=232", self.domain_id));
        }
        self.addresses()?;
        Ok(())
    }

    fn addresses(&self) -> Result<Vec<IpAddr>, String> {
        self.interface_addresses
            .iter()
            .map(|a| a.parse().map_err(|e| format!("unitree.interface_addresses: `{a}` is not an IP address ({e})")))
            .collect()
    }
}

/// What the link has seen, for the run summary.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UnitreeCounters {
    pub states: u64,
    /// `LowState_`s dropped for a wrong CRC.
    pub bad_crc_states: u64,
    /// Samples DDS could not decode.
    pub malformed: u64,
    pub commands: u64,
    pub damping_commands: u64,
    pub tof_frames: u64,
    pub odometry: u64,
}

type Reader<T> = DataReader<T, CDRDeserializerAdapter<T>>;
type Writer<T> = DataWriter<T, CDRSerializerAdapter<T>>;

/// The G1 over DDS.
pub struct UnitreeRobot {
    cfg: UnitreeConfig,
    grid: RaycastGrid,
    joint_names: Vec<String>,
    states: Reader<LowState>,
    tof: Reader<TofFrame>,
    odometry: Reader<OdometryMsg>,
    commands: Writer<LowCmd>,
    started: Instant,
    latest: Option<(LowState, Instant)>,
    latest_odometry: Option<(OdometryMsg, Instant)>,
    rays: [f32; TOF_RAYS],
    rays_fresh: bool,
    last_tof_sequence: Option<u32>,
    counters: UnitreeCounters,
    /// Receive of the state a command answers -> its write, us.
    latency_us: Vec<f32>,
    // Declared last: dropped after its readers and writers.
    _participant: DomainParticipant,
}

/// Every sample waiting on `reader`, oldest first, at most `limit` (a flood
/// cannot keep the loop here); samples DDS could not decode are counted.
fn take_waiting<T: 'static>(reader: &mut Reader<T>, limit: usize, malformed: &mut u64) -> Vec<T>
where
    T: serde::de::DeserializeOwned,
{
    let mut taken = Vec::new();
    for _ in 0..limit {
        match reader.take_next_sample() {
            Ok(Some(sample)) => taken.push(sample.into_value()),
            Ok(None) => break,
            Err(_) => *malformed += 1,
        }
    }
    taken
}

fn setup(reason: impl Into<String>) -> RobotError {
    RobotError::Setup { robot: "g1".into(), reason: reason.into() }
}

impl UnitreeRobot {
    /// Joins the DDS domain, waits for the first valid `LowState_` and checks
    /// that the robot is a 29-DoF G1 in the policy's motor order.
    pub fn connect(cfg: &UnitreeConfig, sensors: &SensorConfig) -> Result<Self, RobotError> {
        cfg.validate().map_err(setup)?;
        let mut builder = DomainParticipantBuilder::new(cfg.domain_id);
        let addresses = cfg.addresses().map_err(setup)?;
        if !addresses.is_empty() {
            builder = builder.with_only_networks(addresses);
        }
        let participant =
            builder.build().map_err(|e| setup(format!("joining DDS domain {}: {e:?}", cfg.domain_id)))?;
        // Readers best effort, the writer reliable: each matches a peer of
        // either kind (Cyclone's defaults, which Unitree's SDK keeps).
        let best_effort_keeping =
            |depth| QosPolicyBuilder::new().reliability(policy::Reliability::BestEffort).history(policy::History::KeepLast { depth }).build();
        let best_effort = best_effort_keeping(8);
        // Every LowState is CRC-checked, so none may be overwritten between
        // two loop steps: 64 deep is 128 ms at 500 Hz, past the silence
        // limit. (8 deep lost the oldest 2 of the 10 a 50 Hz step drains,
        // always at the same phase, and with them every corrupted state.)
        let every_state = best_effort_keeping(64);
        let reliable = QosPolicyBuilder::new()
            .reliability(policy::Reliability::Reliable { max_blocking_time: Duration::from_millis(5).into() })
            .history(policy::History::KeepLast { depth: 1 })
            .build();
        let topic = |name: &str, type_name: &str, qos| {
            participant
                .create_topic(name.into(), type_name.into(), qos, TopicKind::NoKey)
                .map_err(|e| setup(format!("DDS topic {name}: {e:?}")))
        };
        let subscriber = participant.create_subscriber(&best_effort).map_err(|e| setup(format!("DDS subscriber: {e:?}")))?;
        let publisher = participant.create_publisher(&reliable).map_err(|e| setup(format!("DDS publisher: {e:?}")))?;
        let states = subscriber
            .create_datareader_no_key_cdr(&topic(LOWSTATE_TOPIC, LOWSTATE_TYPE, &best_effort)?, Some(every_state))
            .map_err(|e| setup(format!("{LOWSTATE_TOPIC} reader: {e:?}")))?;
        let tof = subscriber
            .create_datareader_no_key_cdr(&topic(&cfg.tof_topic, TOF_TYPE, &best_effort)?, Some(best_effort.clone()))
            .map_err(|e| setup(format!("{} reader: {e:?}", cfg.tof_topic)))?;
        let odometry = subscriber
            .create_datareader_no_key_cdr(&topic(&cfg.odometry_topic, ODOMETRY_TYPE, &best_effort)?, Some(best_effort.clone()))
            .map_err(|e| setup(format!("{} reader: {e:?}", cfg.odometry_topic)))?;
        let commands = publisher
            .create_datawriter_no_key_cdr(&topic(LOWCMD_TOPIC, LOWCMD_TYPE, &reliable)?, Some(reliable.clone()))
            .map_err(|e| setup(format!("{LOWCMD_TOPIC} writer: {e:?}")))?;
        let mut robot = Self {
            cfg: cfg.clone(),
            grid: sensors.grid.clone(),
            joint_names: UNITREE_G1_MOTORS.iter().map(|s| s.to_string()).collect(),
            states,
            tof,
            odometry,
            commands,
            started: Instant::now(),
            latest: None,
            latest_odometry: None,
            rays: [1.0; TOF_RAYS],
            rays_fresh: false,
            last_tof_sequence: None,
            counters: UnitreeCounters::default(),
            latency_us: Vec::new(),
            _participant: participant,
        };
        // The loop needs all three before its first step: a state, a pose
        // and a ToF frame (the safety filter stops on a missing frame).
        let deadline = Instant::now() + Duration::from_secs_f64(cfg.connect_timeout_s);
        loop {
            robot.drain_states()?;
            robot.drain_sensors();
            let missing: Vec<String> = [
                (robot.latest.is_none(), format!("{LOWSTATE_TOPIC} ({LOWSTATE_TYPE})")),
                (robot.latest_odometry.is_none(), format!("{} ({ODOMETRY_TYPE})", cfg.odometry_topic)),
                (robot.last_tof_sequence.is_none(), format!("{} ({TOF_TYPE})", cfg.tof_topic)),
            ]
            .into_iter()
            .filter_map(|(absent, what)| absent.then_some(what))
            .collect();
            if missing.is_empty() {
                break;
            }
            if Instant::now() > deadline {
                return Err(setup(format!(
                    "nothing valid on {} in DDS domain {} within {} s ({} LowStates with a bad CRC, {} undecodable samples): \
                     is the G1 on and in debug mode, its ToF driver and state estimator running, and are \
                     [unitree].domain_id / interface_addresses right?",
                    missing.join(", "),
                    cfg.domain_id,
                    cfg.connect_timeout_s,
                    robot.counters.bad_crc_states,
                    robot.counters.malformed
                )));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok(robot)
    }

    /// The robot variant its `LowState_` reports.
    pub fn mode_machine(&self) -> u8 {
        self.latest.as_ref().map_or(0, |(s, _)| s.mode_machine)
    }

    /// The `tick` of the newest valid `LowState_`.
    pub fn last_tick(&self) -> Option<u32> {
        self.latest.as_ref().map(|(s, _)| s.tick)
    }

    pub fn counters(&self) -> UnitreeCounters {
        self.counters
    }

    /// State receive -> command write, us, one per command.
    pub fn latencies_us(&self) -> &[f32] {
        &self.latency_us
    }

    /// Takes every waiting `LowState_`; keeps the newest whose CRC holds.
    /// Every one is checked, so each corrupted state is counted.
    fn drain_states(&mut self) -> Result<(), RobotError> {
        for state in take_waiting(&mut self.states, 1024, &mut self.counters.malformed) {
            if lowstate_crc(&state) != state.crc {
                self.counters.bad_crc_states += 1;
                continue;
            }
            check_robot_variant(state.mode_machine, &self.cfg.accepted_mode_machines).map_err(setup)?;
            self.counters.states += 1;
            self.latest = Some((state, Instant::now()));
        }
        Ok(())
    }

    fn drain_sensors(&mut self) {
        let frames = take_waiting(&mut self.tof, 256, &mut self.counters.malformed);
        for frame in &frames {
            if self.last_tof_sequence != Some(frame.sequence) {
                self.last_tof_sequence = Some(frame.sequence);
                self.counters.tof_frames += 1;
                self.rays_fresh = true;
            }
        }
        // Only the newest frame is read by the loop: normalise that one.
        if let (true, Some(frame)) = (self.rays_fresh, frames.last()) {
            for (out, d) in self.rays.iter_mut().zip(frame.ranges_m) {
                // NaN stays NaN: a failed zone must reach the safety
                // filter's frame check, not read as "no return".
                *out = if d.is_nan() { f32::NAN } else { self.grid.normalise(d) };
            }
        }
        let poses = take_waiting(&mut self.odometry, 256, &mut self.counters.malformed);
        self.counters.odometry += poses.len() as u64;
        if let Some(pose) = poses.last() {
            self.latest_odometry = Some((*pose, Instant::now()));
        }
    }

    fn write(&mut self, command: &JointCommand) -> Result<(), RobotError> {
        let (mode_machine, tick, received) = match &self.latest {
            Some((s, at)) => (s.mode_machine, s.tick, Some(*at)),
            None => (0, 0, None),
        };
        let msg = lowcmd(command, mode_machine, tick)?;
        self.commands
            .write(msg, None)
            .map_err(|e| RobotError::Setup { robot: "g1".into(), reason: format!("writing {LOWCMD_TOPIC}: {e:?}") })?;
        self.counters.commands += 1;
        if let Some(at) = received {
            self.latency_us.push(at.elapsed().as_secs_f32() * 1e6);
        }
        Ok(())
    }
}

impl Robot for UnitreeRobot {
    fn name(&self) -> &str {
        "g1"
    }

    fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    fn read_state(&mut self) -> Result<RobotReading, RobotError> {
        self.drain_states()?;
        self.drain_sensors();
        let (state, at) = self.latest.as_ref().ok_or_else(|| setup(format!("no {LOWSTATE_TOPIC} yet")))?;
        let age = at.elapsed().as_secs_f64();
        if age > self.cfg.state_timeout_s {
            return Err(RobotError::Silent {
                robot: "g1".into(),
                topic: LOWSTATE_TOPIC,
                age_ms: age * 1e3,
                limit_ms: self.cfg.state_timeout_s * 1e3,
            });
        }
        let mut reading = reading_from_lowstate(state, self.started.elapsed().as_secs_f64());
        reading.odometry = self
            .latest_odometry
            .filter(|(_, at)| at.elapsed().as_secs_f64() <= self.cfg.odometry_timeout_s)
            .map(|(o, _)| Odometry { base_pos: o.position.map(f64::from), lin_vel_body: o.lin_vel_body.map(f64::from) });
        Ok(reading)
    }

    fn read_rays(&mut self, out: &mut [f32]) -> Result<bool, RobotError> {
        let n = out.len().min(self.rays.len());
        out[..n].copy_from_slice(&self.rays[..n]);
        Ok(std::mem::take(&mut self.rays_fresh))
    }

    fn send(&mut self, command: &JointCommand) -> Result<(), RobotError> {
        self.write(command)
    }

    fn advance(&mut self, _dt: f64) -> Result<(), RobotError> {
        // The robot's own 500 Hz PD runs on; the runtime paces the loop.
        Ok(())
    }

    fn safe_stop(&mut self, damping_kd: f64) -> Result<(), RobotError> {
        let joints = UNITREE_G1_MOTORS.len();
        let q: Vec<f64> = match &self.latest {
            Some((s, _)) => s.motor_state[..joints].iter().map(|m| m.q as f64).collect(),
            None => vec![0.0; joints],
        };
        // Best effort gives no delivery guarantee: three copies, 2 ms apart.
        let damping = damping_command(&q, joints, damping_kd);
        let mut result = Ok(());
        for i in 0..3 {
            if i > 0 {
                std::thread::sleep(Duration::from_millis(2));
            }
            result = self.write(&damping);
        }
        self.counters.damping_commands += 1;
        result
    }
}
