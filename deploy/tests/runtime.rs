//! The runtime around the real MuJoCo G1, real libtorch and real Zenoh
//! sessions on 127.0.0.1: layout refusal, the stale-command stop, the
//! damping mode, the R1 command.
use lpnav_bus::{Bus, BusConfig};
use lpnav_deploy::weights::{load_backbone, runtime_layout};
use lpnav_deploy::{DeployConfig, GoalSource, JointTable, Mode, RuntimeIo, Runtime, SimRobot};
use lpnav_model::{BackboneActorCritic, BackboneConfig, NamedState};
use lpnav_proto::layout::LayoutFamily;
use lpnav_proto::messages::NavGoal;
use std::time::{Duration, Instant};

fn backbone(layout: String) -> BackboneActorCritic {
    tch::manual_seed(1);
    BackboneActorCritic::new(BackboneConfig { obs_layout: layout, ..Default::default() }, tch::Device::Cpu).expect("backbone")
}

fn model() -> lpnav_mujoco::Model {
    lpnav_sim::scene::load_training_model(16, &lpnav_sim::scene::default_cache_dir()).expect("training model")
}

fn runtime(cfg: DeployConfig, goal: GoalSource, io: RuntimeIo) -> Runtime<SimRobot> {
    let layout = lpnav_sim::layouts::generate(&Default::default(), LayoutFamily::Flat, 0);
    let robot = SimRobot::new(&model(), &cfg.robot, &cfg.nav.sensors, &layout, cfg.sim.clone()).expect("sim robot");
    let joints = JointTable::from_g1(robot.g1());
    Runtime::new(cfg, robot, joints, backbone(runtime_layout()), 1, goal, io).expect("runtime")
}

/// The runtime's layout with one term renamed and resized, as weights from
/// a build with another observation would carry.
fn foreign_layout() -> String {
    runtime_layout().replacen("last_action=29", "last_action=12", 1)
}

#[test]
fn weights_with_another_observation_layout_are_refused_by_name() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("foreign.safetensors");
    backbone(foreign_layout()).save_safetensors(&path, "backbone", 9).expect("write");
    let err = load_backbone(&path).err().expect("refused").to_string();
    assert!(err.contains("observation layout mismatch"), "{err}");
    assert!(err.contains("last_action=12") && err.contains("last_action=29"), "names the term: {err}");
    assert!(err.contains("foreign.safetensors"), "names the file: {err}");

    // A matching file loads, with its version.
    let ok = dir.path().join("ok.safetensors");
    backbone(runtime_layout()).save_safetensors(&ok, "backbone", 4).expect("write");
    assert_eq!(load_backbone(&ok).expect("loads").1, 4);

    // A corrupt file is an error naming the file, not a panic.
    let bad = dir.path().join("corrupt.safetensors");
    std::fs::write(&bad, b"not a safetensors file").expect("write");
    let e = load_backbone(&bad).err().expect("corrupt").to_string();
    assert!(e.contains("corrupt.safetensors"), "{e}");

    // Live: a foreign update is refused and counted; the runtime keeps its weights.
    let mut rt = runtime(DeployConfig::default(), GoalSource::Fixed { goal_body: [3.0, 0.0], speed: 0.5 }, RuntimeIo::default());
    let update = backbone(foreign_layout()).to_weights_update("backbone", 10).expect("update");
    let refusal = rt.offer_weights(&update).expect_err("refused");
    assert!(refusal.contains("last_action"), "{refusal}");
    assert_eq!(rt.backbone_version(), 1);
    assert_eq!(rt.counters().weights_refused, 1);
    let good = backbone(runtime_layout()).to_weights_update("backbone", 11).expect("update");
    assert_eq!(rt.offer_weights(&good), Ok(11));
    assert!(rt.step().is_ok(), "still steps");
}

#[test]
fn a_stale_goal_stream_stops_the_robot() {
    let ep = lpnav_bus::free_loopback_endpoint().expect("port");
    let robot_bus = Bus::open(&BusConfig::loopback("stale", &[&ep], &[])).expect("robot bus");
    let operator = Bus::open(&BusConfig::loopback("stale", &[], &[&ep])).expect("operator bus");
    let goals = robot_bus.subscribe::<NavGoal>(&robot_bus.keys().goal()).expect("subscribe");
    let publisher = operator.publisher::<NavGoal>(&operator.keys().goal()).expect("publisher");
    assert!(publisher.wait_for_subscribers(Duration::from_secs(10)).expect("matching"), "operator sees the robot");
    // Untrained weights fall over within seconds; switch the fall checks
    // off so that the goal logic alone decides the mode.
    let cfg = DeployConfig { tilt_limit_deg: 180.0, min_base_height_m: -1.0, ..DeployConfig::default() };
    let timeout = cfg.command_timeout_s;
    let mut rt = runtime(cfg, GoalSource::Bus, RuntimeIo { goals: Some(goals), ..Default::default() });

    let t = rt.step().expect("step");
    assert_eq!(*rt.mode(), Mode::NoGoal, "no goal yet: standing");
    assert_eq!(t.cmd_filtered.speed, 0.0);
    // Standing, the gait clock runs as in training (which never stops it).
    let dt = DeployConfig::default().control_dt() as f32;
    assert!((rt.gait_clock_s() - dt).abs() < 1e-6, "one step standing: clock {} s", rt.gait_clock_s());

    // Stream a goal every third step of 50 (~17 Hz for ~1 s at 50 Hz):
    // counted in steps, not wall time, so that a loaded machine runs the
    // same exchange, only slower.
    let mut walked = 0;
    for k in 0..50u64 {
        if k % 3 == 0 {
            publisher.send(&NavGoal { goal_body: [5.0, 0.0], speed: 0.8, stamp_ns: k + 1 }).expect("send");
        }
        let t = rt.step().expect("step");
        rt_advance(&mut rt);
        if matches!(rt.mode(), Mode::Walk) {
            walked += 1;
            assert!((t.cmd_goal.speed - 0.8).abs() < 1e-6);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(walked > 20, "walked while the goal streamed ({walked} steps)");

    // The operator goes silent: within the timeout (+ one period) the robot stands.
    let silent = Instant::now();
    let stopped_after = loop {
        let t = rt.step().expect("step");
        rt_advance(&mut rt);
        if let Mode::Stale { .. } = rt.mode() {
            assert_eq!(t.cmd_filtered.speed, 0.0, "stale: zero speed sent to the backbone");
            assert!(t.mode.contains("stale"), "{}", t.mode);
            break silent.elapsed();
        }
        assert!(silent.elapsed() < Duration::from_secs(3), "never went stale");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(stopped_after.as_secs_f64() < timeout + 0.15, "stopped {stopped_after:?} after the last goal (timeout {timeout} s)");
    assert!(stopped_after.as_secs_f64() > timeout - 0.1, "not before the timeout: {stopped_after:?}");
    assert!(rt.counters().stale_steps >= 1 && rt.counters().goals_received >= 10);
    let steps = rt.counters().steps as f32;
    assert!((rt.gait_clock_s() - steps * dt).abs() < 1e-3, "the clock ran every step, walking or standing");
    drop(rt);
    let _ = operator.close();
    let _ = robot_bus.close();
}

fn rt_advance(rt: &mut Runtime<SimRobot>) {
    // The loop's advance: the sim robot steps its physics by one control period.
    rt.advance(0.02).expect("physics");
}

#[test]
fn a_fallen_robot_switches_to_latched_damping() {
    // A base below the fall height at start: the runtime must not walk it.
    let mut cfg = DeployConfig::default();
    cfg.robot.base_height = 0.30;
    let mut rt = runtime(cfg.clone(), GoalSource::Fixed { goal_body: [3.0, 0.0], speed: 0.8 }, RuntimeIo::default());
    let t = rt.step().expect("step");
    let Mode::Damping { reason } = rt.mode().clone() else { panic!("expected damping, got {:?}", rt.mode()) };
    assert!(reason.contains("base height"), "{reason}");
    assert!(t.mode.starts_with("damping"), "{}", t.mode);
    assert_eq!(t.cmd_filtered.speed, 0.0);
    // Latched: stays in damping whatever happens next.
    for _ in 0..10 {
        rt_advance(&mut rt);
        rt.step().expect("step");
        assert!(matches!(rt.mode(), Mode::Damping { .. }));
    }
}

#[test]
fn r1_heads_straight_at_the_fixed_goal() {
    let mut rt = runtime(DeployConfig::default(), GoalSource::Fixed { goal_body: [3.0, 3.0], speed: 0.6 }, RuntimeIo::default());
    let t = rt.step().expect("step");
    assert_eq!(*rt.mode(), Mode::Walk);
    assert!((t.cmd_goal.dpsi - std::f32::consts::FRAC_PI_4).abs() < 0.02, "{:?}", t.cmd_goal);
    assert_eq!(t.cmd_goal.speed, 0.6);
    assert_eq!(t.cmd_planner, t.cmd_goal, "no planner: the goal command passes through");
    assert!(t.filter.speed_cap >= 0.6, "flat ground: the filter leaves the speed: {:?}", t.filter);
    assert!((t.goal_world[0] - t.base_pos[0] - 3.0).abs() < 0.05);
}

#[test]
fn deploy_toml_matches_the_defaults() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/deploy.toml");
    let cfg = DeployConfig::load(&path).expect("configs/deploy.toml parses");
    assert_eq!(cfg, DeployConfig::default(), "configs/deploy.toml and the serde defaults differ");
    let bad = "control_hz = -5.0\n";
    let e = toml::from_str::<DeployConfig>(bad).expect("parses").validate().expect_err("invalid").to_string();
    assert!(e.contains("control_hz"), "{e}");
}

#[test]
fn followed_weights_are_swapped_live_and_foreign_ones_refused() {
    let ep = lpnav_bus::free_loopback_endpoint().expect("port");
    let robot_bus = Bus::open(&BusConfig::loopback("follow", &[&ep], &[])).expect("robot bus");
    let learner = Bus::open(&BusConfig::loopback("follow", &[], &[&ep])).expect("learner bus");
    let key = learner.keys().weights("backbone");
    let weights = robot_bus.subscribe::<lpnav_proto::messages::WeightsUpdate>(&key).expect("subscribe");
    let publisher = learner.publisher::<lpnav_proto::messages::WeightsUpdate>(&key).expect("publisher");
    assert!(publisher.wait_for_subscribers(Duration::from_secs(10)).expect("matching"));
    let cfg = DeployConfig { tilt_limit_deg: 180.0, min_base_height_m: -1.0, ..DeployConfig::default() };
    let goal = GoalSource::Fixed { goal_body: [3.0, 0.0], speed: 0.5 };
    let mut rt = runtime(cfg, goal, RuntimeIo { weights: Some(weights), ..Default::default() });
    let step_until = |rt: &mut Runtime<SimRobot>, what: &str, done: &dyn Fn(&Runtime<SimRobot>) -> bool| {
        let deadline = Instant::now() + Duration::from_secs(10);
        while !done(rt) {
            assert!(Instant::now() < deadline, "{what}");
            rt.step().expect("step");
            rt_advance(rt);
            std::thread::sleep(Duration::from_millis(10));
        }
    };
    publisher.send(&backbone(runtime_layout()).to_weights_update("backbone", 5).expect("update")).expect("send");
    step_until(&mut rt, "version 5 applied", &|rt| rt.backbone_version() == 5);
    publisher.send(&backbone(foreign_layout()).to_weights_update("backbone", 6).expect("update")).expect("send");
    step_until(&mut rt, "foreign update refused", &|rt| rt.counters().weights_refused == 1);
    assert_eq!(rt.backbone_version(), 5, "kept the weights it had");
    let reason = rt.counters().last_refusal.clone().unwrap_or_default();
    assert!(reason.contains("observation layout mismatch"), "{reason}");
    let t = rt.step().expect("still running");
    assert_eq!(t.backbone_version, 5);
    drop(rt);
    let _ = learner.close();
    let _ = robot_bus.close();
}

#[test]
fn the_planner_overwrites_the_heading_only_and_a_foreign_planner_is_refused() {
    use lpnav_deploy::planner::{obs_variant, PlannerDriver};
    use lpnav_model::{PlannerConfig, PlannerGru, PlannerVariant};
    let joint_names = {
        let rt = runtime(DeployConfig::default(), GoalSource::Fixed { goal_body: [3.0, 0.0], speed: 0.5 }, RuntimeIo::default());
        rt.robot().joint_names_owned()
    };
    for variant in [PlannerVariant::DeadReckoning, PlannerVariant::Odometry] {
        tch::manual_seed(3);
        let cfg = PlannerConfig { obs_layout: obs_variant(variant).fingerprint(), ..PlannerConfig::new(variant) };
        let dpsi_max = cfg.dpsi_max as f32;
        let planner = PlannerGru::new(cfg.clone(), tch::Device::Cpu).expect("planner");
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("planner.safetensors");
        planner.save_safetensors(&path, "planner", 2).expect("write");
        let driver = PlannerDriver::load(&path, &joint_names).expect("loads");
        assert_eq!(driver.version(), 2);
        let deploy = DeployConfig { tilt_limit_deg: 180.0, min_base_height_m: -1.0, ..DeployConfig::default() };
        let mut rt = runtime(deploy, GoalSource::Fixed { goal_body: [4.0, 2.0], speed: 0.7 }, RuntimeIo::default()).with_planner(driver);
        for _ in 0..25 {
            let t = rt.step().expect("step");
            rt_advance(&mut rt);
            assert_eq!(t.cmd_planner.speed, t.cmd_goal.speed, "the planner leaves the speed alone");
            assert!(t.cmd_planner.dpsi.abs() <= dpsi_max + 1e-4, "{:?}", t.cmd_planner);
            assert_eq!(t.planner_version, 2);
            assert!(t.cmd_filtered.speed <= t.cmd_planner.speed + 1e-6, "the filter runs after the planner");
        }

        // Trained on another observation: refused by name.
        let foreign = PlannerConfig { obs_layout: cfg.obs_layout.replace("rays_left=64", "rays_left=32"), ..cfg };
        let p = PlannerGru::new(foreign, tch::Device::Cpu).expect("planner");
        let bad = dir.path().join("foreign.safetensors");
        p.save_safetensors(&bad, "planner", 1).expect("write");
        let e = PlannerDriver::load(&bad, &joint_names).err().expect("refused").to_string();
        assert!(e.contains("observation layout mismatch") && e.contains("rays_left=32"), "{e}");
    }
}

/// A robot that needs standing up (a G1 off its stand; here the sim robot
/// with `[sim] stand_up`, started well off the nominal pose) is moved to
/// the nominal pose on the stiff stand-up servos, upright on both feet, and
/// only then meets the backbone, whose gait clock starts there; the default
/// sim robot engages the backbone at its first step.
#[test]
fn a_robot_off_its_stand_stands_up_before_the_backbone_engages() {
    let mut cfg = DeployConfig::default();
    cfg.sim.stand_up = true;
    cfg.sim.start_joint_noise_rad = 0.08;
    let (seconds, [kp, kd]) = (cfg.stand_up.seconds, cfg.stand_up.kp_kd);
    let steps = (seconds / cfg.control_dt()).round() as usize;
    let goal = GoalSource::Fixed { goal_body: [3.0, 0.0], speed: 0.5 };
    let mut rt = runtime(cfg.clone(), goal.clone(), RuntimeIo::default());
    let q0 = rt.robot().g1().q0.clone();
    let off_pose = rt.robot().truth().joint_pos.iter().zip(&q0).map(|(q, q0)| (q - q0).abs()).fold(0.0, f64::max);
    assert!(off_pose > 0.05, "the robot starts off the nominal pose ({off_pose:.3} rad)");
    for k in 0..steps {
        let t = rt.step().expect("step");
        assert!(matches!(rt.mode(), Mode::StandingUp { .. }), "step {k}: {:?}", rt.mode());
        assert!(t.mode.starts_with("standing up"), "{}", t.mode);
        assert_eq!(t.cmd_filtered.speed, 0.0, "no walking while standing up");
        let (gains_kp, gains_kd) = rt.robot().gains();
        assert!(gains_kp.iter().all(|&g| g == kp) && gains_kd.iter().all(|&g| g == kd), "stand-up servos");
        assert_eq!(rt.gait_clock_s(), 0.0, "the backbone's clock waits for it to engage");
        rt_advance(&mut rt);
        assert!(rt.robot().truth().base_pos[2] > 0.7, "step {k}: upright while standing up");
    }
    let truth = rt.robot().truth();
    let off_pose = truth.joint_pos.iter().zip(&q0).map(|(q, q0)| (q - q0).abs()).fold(0.0, f64::max);
    assert!(off_pose < 0.03, "at the nominal pose when the backbone engages ({off_pose:.3} rad off)");
    // Stiff servos leave the whole body rocking a little on its ankles
    // (~3 deg, a ~1 s period): well inside the pushes the backbone trains on.
    let speed = truth.lin_vel_body.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(speed < 0.2, "near rest when the backbone engages: {speed:.3} m/s");
    let g = truth.projected_gravity;
    assert!(g[2] < -(5f64.to_radians().cos()), "upright within 5 deg when the backbone engages: {g:?}");
    let t = rt.step().expect("step");
    assert_eq!(*rt.mode(), Mode::Walk, "the backbone follows the goal after the stand-up");
    assert!((t.cmd_goal.speed - 0.5).abs() < 1e-6);
    let table = JointTable::from_g1(rt.robot().g1());
    assert_eq!(rt.robot().gains().0, table.kp.as_slice(), "the backbone's own gains");
    assert!((rt.gait_clock_s() - cfg.control_dt() as f32).abs() < 1e-6);

    // The default sim robot starts at the training start pose: no stand-up.
    let mut rt = runtime(DeployConfig::default(), goal, RuntimeIo::default());
    rt.step().expect("step");
    assert_eq!(*rt.mode(), Mode::Walk);
}
