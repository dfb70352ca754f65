//! `lpnav bench deploy`: the control loop's step time on one core (the full
//! stack: read, goal, filter, observation, backbone inference, command,
//! telemetry encode + publish; physics timed apart) and the
//! publish-to-subscriber latency of telemetry on loopback.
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
