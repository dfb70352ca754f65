//! `lpnav bench deploy`: the control loop's step time on one core (the full
//! stack: read, goal, filter, observation, backbone inference, command,
//! telemetry encode + publish; physics timed apart) and the
//! publish-to-subscriber latency of telemetry on loopback, and the DDS path
//! of a real G1 ([`run_dds_bench`]).
use crate::config::DeployConfig;
use crate::goal::GoalSource;
use crate::runtime::{JointTable, Runtime, RuntimeIo};
use crate::sim_robot::SimRobot;
use crate::timing::Quantiles;
use lpnav_bus::{free_loopback_endpoint, Bus, BusConfig};
use lpnav_model::{BackboneActorCritic, BackboneConfig};
use lpnav_proto::layout::LayoutFamily;
use lpnav_proto::messages::Telemetry;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// One benchmark table row.
#[derive(Debug, Clone)]
pub struct BenchRow {
    pub what: String,
    pub median_us: f64,
    pub p99_us: f64,
    pub worst_us: f64,
    pub note: String,
}

fn now_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// Runs both measurements; `steps` control steps and `messages` telemetry
/// messages at `rate_hz`.
pub fn run_bench(steps: usize, messages: usize, rate_hz: f64) -> anyhow::Result<Vec<BenchRow>> {
    // Untrained weights fall within seconds and the damping mode skips the
    // backbone: keep the fall checks out so every step runs the full stack.
    let cfg = DeployConfig { tilt_limit_deg: 180.0, min_base_height_m: -1.0, ..DeployConfig::default() };
    let model = lpnav_sim::scene::load_training_model(16, &lpnav_sim::scene::default_cache_dir())?;
    let layout = lpnav_sim::layouts::generate(&Default::default(), LayoutFamily::OpenWall, 1);
    let robot = SimRobot::new(&model, &cfg.robot, &cfg.nav.sensors, &layout, cfg.sim.clone())?;
    let joints = JointTable::from_g1(robot.g1());
    tch::manual_seed(0);
    let backbone = BackboneActorCritic::new(
        BackboneConfig { obs_layout: crate::weights::runtime_layout(), ..Default::default() },
        tch::Device::Cpu,
    )?;
    // Telemetry goes out through a real publisher with a subscriber attached,
    // so the step time includes encoding and the Zenoh put.
    let ep = free_loopback_endpoint()?;
    let robot_bus = Bus::open(&BusConfig::loopback("bench", &[&ep], &[]))?;
    let viewer = Bus::open(&BusConfig::loopback("bench", &[], &[&ep]))?;
    let key = robot_bus.keys().telemetry("state");
    let sub = viewer.subscribe::<Telemetry>(&key)?;
    let publisher = robot_bus.publisher::<Telemetry>(&key)?;
    publisher.wait_for_subscribers(Duration::from_secs(10))?;
    let io = RuntimeIo { telemetry: Some(publisher), ..Default::default() };
    let goal = GoalSource::Fixed { goal_body: [6.0, 0.5], speed: 0.8 };
    let mut rt = Runtime::new(cfg.clone(), robot, joints, backbone, 0, goal, io)?;
    let mut compute = Vec::with_capacity(steps);
    let mut physics = Vec::with_capacity(steps);
    for _ in 0..steps {
        let t = Instant::now();
        rt.step()?;
        compute.push(t.elapsed().as_secs_f32() * 1e6);
        let t = Instant::now();
        rt.advance(cfg.control_dt())?;
        physics.push(t.elapsed().as_secs_f32() * 1e6);
        while sub.try_recv()?.is_some() {}
    }
    drop(rt);

    // Latency: stamp at send, compare at receipt (same clock, two sessions).
    let publisher = robot_bus.publisher::<Telemetry>(&key)?;
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let sample = lpnav_telemetry::demo::demo_telemetry(0, 0, &lpnav_telemetry::RayTable::builtin());
    let mut latency = Vec::with_capacity(messages);
    let mut lost = 0usize;
    for i in 0..messages {
        let mut m = sample.clone();
        m.step = i as u64;
        m.time_s = now_ns() as f64 * 1e-9;
        let sent = Instant::now();
        publisher.send(&m)?;
        match sub.recv_timeout(Duration::from_secs(1))? {
            Some(_) => latency.push(sent.elapsed().as_secs_f32() * 1e6),
            None => lost += 1,
        }
        let spent = sent.elapsed();
        if spent < period {
            std::thread::sleep(period - spent);
        }
    }
    let _ = viewer.close();
    let _ = robot_bus.close();
    let row = |what: &str, v: &[f32], note: String| {
        let q = Quantiles::of(v);
        BenchRow { what: what.into(), median_us: q.median, p99_us: q.p99, worst_us: q.worst, note }
    };
    Ok(vec![
        row("control step (full stack)", &compute, format!("{steps} steps, 1 torch thread, budget 20000 us")),
        row("sim physics per step", &physics, "4 x mj_step at 200 Hz + ToF casting (sim robot only)".into()),
        row("telemetry publish->subscriber", &latency, format!("{messages} msgs at {rate_hz} Hz on loopback, {lost} lost")),
    ])
}

/// The table as printed by `lpnav bench deploy`.
pub fn format_table(rows: &[BenchRow]) -> String {
    let mut s = format!("{:<32} {:>10} {:>10} {:>10}  {}\n", "what (us)", "median", "p99", "worst", "note");
    for r in rows {
        s.push_str(&format!("{:<32} {:>10.1} {:>10.1} {:>10.1}  {}\n", r.what, r.median_us, r.p99_us, r.worst_us, r.note));
    }
    s
}

/// `lpnav bench deploy`'s DDS rows: the path a real G1's state and command
/// take through [`UnitreeRobot`](crate::UnitreeRobot), in one process on
/// loopback. A robot-side participant writes a `LowState_` (tick = i) and
/// waits for the `LowCmd_` answering it (`reserve[0]` = i); the deploy side
/// reads the state and sends a fixed command, as the loop does minus the
/// policy. Both sides poll every 20 us, which bounds the added error.
pub fn run_dds_bench(rounds: usize, domain_id: u16) -> anyhow::Result<Vec<BenchRow>> {
    use crate::robot::{JointCommand, Robot};
    use crate::unitree::{lowcmd, lowstate_crc, LowCmd, LowState, LOWCMD_TOPIC, LOWCMD_TYPE, LOWSTATE_TOPIC, LOWSTATE_TYPE};
    use crate::unitree_robot::{OdometryMsg, TofFrame, UnitreeConfig, UnitreeRobot, ODOMETRY_TYPE, TOF_TYPE};
    use rustdds::{policy, DomainParticipant, QosPolicyBuilder, TopicKind};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;

    let cfg = UnitreeConfig { domain_id, state_timeout_s: 10.0, connect_timeout_s: 20.0, ..Default::default() };
    let robot_side = DomainParticipant::new(domain_id).map_err(|e| anyhow::anyhow!("DDS domain {domain_id}: {e:?}"))?;
    let reliable = QosPolicyBuilder::new()
        .reliability(policy::Reliability::Reliable { max_blocking_time: Duration::from_millis(5).into() })
        .history(policy::History::KeepLast { depth: 1 })
        .build();
    let topic = |name: &str, ty: &str| {
        robot_side.create_topic(name.into(), ty.into(), &reliable, TopicKind::NoKey).map_err(|e| anyhow::anyhow!("{name}: {e:?}"))
    };
    let publisher = robot_side.create_publisher(&reliable).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let subscriber = robot_side.create_subscriber(&reliable).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let states = publisher.create_datawriter_no_key_cdr::<LowState>(&topic(LOWSTATE_TOPIC, LOWSTATE_TYPE)?, None)?;
    let tof = publisher.create_datawriter_no_key_cdr::<TofFrame>(&topic(&cfg.tof_topic, TOF_TYPE)?, None)?;
    let odom = publisher.create_datawriter_no_key_cdr::<OdometryMsg>(&topic(&cfg.odometry_topic, ODOMETRY_TYPE)?, None)?;
    let mut commands = subscriber.create_datareader_no_key_cdr::<LowCmd>(&topic(LOWCMD_TOPIC, LOWCMD_TYPE)?, None)?;
    let mut state = LowState { mode_machine: 15, ..Default::default() };
    let write_state = |state: &mut LowState, tick: u32| {
        state.tick = tick;
        state.imu_state.quaternion = [1.0, 0.0, 0.0, 0.0];
        state.crc = lowstate_crc(state);
        states.write(state.clone(), None).map_err(|e| anyhow::anyhow!("writing {LOWSTATE_TOPIC}: {e:?}"))
    };

    // Until the deploy side has connected, keep its three topics fed.
    let connected = Arc::new(AtomicBool::new(false));
    let deploy = {
        let (cfg, connected) = (cfg.clone(), connected.clone());
        std::thread::spawn(move || -> anyhow::Result<UnitreeRobot> {
            let robot = UnitreeRobot::connect(&cfg, &Default::default())?;
            connected.store(true, Ordering::SeqCst);
            Ok(robot)
        })
    };
    let mut tick = 0;
    while !connected.load(Ordering::SeqCst) && !deploy.is_finished() {
        tick += 1;
        write_state(&mut state, tick)?;
        let _ = tof.write(TofFrame { sequence: tick, ranges_m: [f32::INFINITY; 192] }, None);
        let _ = odom.write(OdometryMsg { position: [0.0, 0.0, 0.78], lin_vel_body: [0.0; 3] }, None);
        std::thread::sleep(Duration::from_millis(2));
    }
    let mut robot = deploy.join().map_err(|_| anyhow::anyhow!("the deploy side panicked"))??;

    let n = crate::unitree::UNITREE_G1_MOTORS.len();
    let command = JointCommand { q_target: vec![0.1; n], kp: vec![40.0; n], kd: vec![1.0; n] };
    let poll = Duration::from_micros(20);
    let mut round_trip = Vec::with_capacity(rounds);
    let mut lost = 0;
    for i in 0..rounds {
        let tick = 1_000_000 + i as u32;
        let sent = Instant::now();
        write_state(&mut state, tick)?;
        let deadline = sent + Duration::from_millis(200);
        // The deploy side: the newest state, then the command answering it.
        let mut answered = false;
        while Instant::now() < deadline {
            let _ = robot.read_state()?;
            if robot.mode_machine() == 15 && robot.last_tick() == Some(tick) {
                robot.send(&command)?;
                answered = true;
                break;
            }
            std::thread::sleep(poll);
        }
        // The robot side: the LowCmd carrying this tick.
        let mut received = false;
        while answered && Instant::now() < deadline {
            if let Ok(Some(s)) = commands.take_next_sample() {
                if s.value().reserve[0] == tick {
                    round_trip.push(sent.elapsed().as_secs_f32() * 1e6);
                    received = true;
                    break;
                }
                continue;
            }
            std::thread::sleep(poll);
        }
        if !received {
            lost += 1;
        }
    }
    // The CPU parts of the path alone.
    let mut crc = Vec::with_capacity(rounds);
    let mut encode = Vec::with_capacity(rounds);
    for i in 0..rounds {
        let t = Instant::now();
        std::hint::black_box(lowstate_crc(std::hint::black_box(&state)));
        crc.push(t.elapsed().as_secs_f32() * 1e6);
        let t = Instant::now();
        std::hint::black_box(lowcmd(&command, 15, i as u32)?);
        encode.push(t.elapsed().as_secs_f32() * 1e6);
    }
    let row = |what: &str, v: &[f32], note: String| {
        let q = Quantiles::of(v);
        BenchRow { what: what.into(), median_us: q.median, p99_us: q.p99, worst_us: q.worst, note }
    };
    Ok(vec![
        row(
            "DDS LowState -> LowCmd trip",
            &round_trip,
            format!("{} rounds on loopback, {lost} lost, RustDDS both ends, 20 us polling", round_trip.len()),
        ),
        row("LowState CRC check", &crc, "unitree_hg LowState_, 2092 bytes".into()),
        row("LowCmd build + CRC", &encode, "29 motors, 1004 bytes".into()),
    ])
}

