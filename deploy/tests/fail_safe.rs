//! The deploy runtime fails safe, on the real MuJoCo G1 and real libtorch:
//! a state reading of the wrong shape is refused by name, invalid or stale
//! ray frames stop the robot, and every way out of the loop (an error,
//! Ctrl-C, the end of the run, a drop) commands the robot's damping.
//!
//! `Faults` wraps the real `SimRobot` and injects what a broken driver would
//! deliver; everything else is the sim robot's own behaviour.
use lpnav_deploy::weights::runtime_layout;
use lpnav_deploy::{
    DeployConfig, GoalSource, JointCommand, JointTable, Robot, RobotError, RobotReading, RunOptions, Runtime, RuntimeIo, SimRobot,
};
use lpnav_model::{BackboneActorCritic, BackboneConfig};
use lpnav_proto::layout::LayoutFamily;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// What to break in the robot's output.
#[derive(Default, Clone, Copy)]
struct Inject {
    /// From this step on, report `joint_slots` joint positions and velocities.
    slots_from_step: Option<u64>,
    joint_slots: usize,
    /// From this step on, one ray zone reads this value.
    bad_ray_from_step: Option<(u64, usize, f32)>,
    /// From this step on, no new ray frame arrives.
    frames_stop_at_step: Option<u64>,
}

struct Faults {
    inner: SimRobot,
    inject: Inject,
    reads: u64,
    safe_stops: Arc<AtomicU64>,
}

impl Robot for Faults {
    fn name(&self) -> &str {
        "sim+faults"
    }
    fn joint_names(&self) -> &[String] {
        self.inner.joint_names()
    }
    fn read_state(&mut self) -> Result<RobotReading, RobotError> {
        let mut r = self.inner.read_state()?;
        if self.inject.slots_from_step.is_some_and(|s| self.reads >= s) {
            // Unitree's LowState has 35 motor slots; unused ones read 0.
            r.joint_pos.resize(self.inject.joint_slots, 0.0);
            r.joint_vel.resize(self.inject.joint_slots, 0.0);
        }
        self.reads += 1;
        Ok(r)
    }
    fn read_rays(&mut self, out: &mut [f32]) -> Result<bool, RobotError> {
        let fresh = self.inner.read_rays(out)?;
        let step = self.reads.saturating_sub(1);
        if let Some((from, zone, value)) = self.inject.bad_ray_from_step {
            if step >= from {
                out[zone] = value;
            }
        }
        if self.inject.frames_stop_at_step.is_some_and(|s| step >= s) {
            return Ok(false);
        }
        Ok(fresh)
    }
    fn send(&mut self, command: &JointCommand) -> Result<(), RobotError> {
        self.inner.send(command)
    }
    fn advance(&mut self, dt: f64) -> Result<(), RobotError> {
        self.inner.advance(dt)
    }
    fn safe_stop(&mut self, damping_kd: f64) -> Result<(), RobotError> {
        self.safe_stops.fetch_add(1, Ordering::SeqCst);
        self.inner.safe_stop(damping_kd)
    }
    fn needs_stand_up(&self) -> bool {
        self.inner.needs_stand_up()
    }
}

fn runtime(inject: Inject) -> (Runtime<Faults>, Arc<AtomicU64>) {
    // Untrained weights fall over within seconds; the fall checks stay off
    // so that only the injected fault decides what happens.
    let cfg = DeployConfig {
        tilt_limit_deg: 180.0,
        min_base_height_m: -1.0,
        ..DeployConfig::default()
    };
    let model = lpnav_sim::scene::load_training_model(16, &lpnav_sim::scene::default_cache_dir()).expect("training model");
    let layout = lpnav_sim::layouts::generate(&Default::default(), LayoutFamily::Flat, 0);
    let robot = SimRobot::new(&model, &cfg.robot, &cfg.nav.sensors, &layout, cfg.sim.clone()).expect("sim robot");
    let joints = JointTable::from_g1(robot.g1());
    tch::manual_seed(1);
    let backbone = BackboneActorCritic::new(
        BackboneConfig {
            obs_layout: runtime_layout(),
            ..Default::default()
        },
        tch::Device::Cpu,
    )
    .expect("backbone");
    let stops = Arc::new(AtomicU64::new(0));
    let robot = Faults {
        inner: robot,
        inject,
        reads: 0,
        safe_stops: stops.clone(),
    };
    let goal = GoalSource::Fixed {
        goal_body: [30.0, 0.0],
        speed: 1.0,
    };
    (
        Runtime::new(cfg, robot, joints, backbone, 1, goal, RuntimeIo::default()).expect("runtime"),
        stops,
    )
}

fn damped(rt: &Runtime<Faults>) -> bool {
    let (kp, kd) = rt.robot().inner.gains();
    kp.iter().all(|&k| k == 0.0) && kd.iter().all(|&k| k == DeployConfig::default().damping_kd)
}

#[test]
fn a_reading_with_35_motor_slots_or_too_few_is_refused_by_name_and_the_robot_damped() {
    for slots in [35, 12] {
        let (mut rt, stops) = runtime(Inject {
            slots_from_step: Some(5),
            joint_slots: slots,
            ..Default::default()
        });
        let opts = RunOptions {
            duration_s: Some(1.0),
            realtime: false,
        };
        let e = rt.run(&opts, &AtomicBool::new(false), None).expect_err("refused").to_string();
        assert!(
            e.contains("`joint_pos`") && e.contains(&format!("has {slots} values")) && e.contains("29 joints"),
            "{e}"
        );
        assert_eq!(rt.counters().steps, 5, "the five good steps ran, the bad one did not");
        assert_eq!(stops.load(Ordering::SeqCst), 1, "safe-stopped on the error path");
        assert!(damped(&rt), "kp 0, damping kd");
        let why = rt.counters().safe_stop.clone().expect("recorded");
        assert!(why.contains("error") && why.contains("joint_pos"), "{why}");
    }
}

#[test]
fn ctrl_c_the_end_of_a_run_and_a_drop_each_command_damping() {
    // Ctrl-C: the flag is set while the loop runs.
    let (mut rt, stops) = runtime(Inject::default());
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let t = std::thread::spawn(move || {
        std::thread::sleep(std::time::Duration::from_millis(300));
        s.store(true, Ordering::SeqCst);
    });
    let summary = rt
        .run(
            &RunOptions {
                duration_s: None,
                realtime: true,
            },
            &stop,
            None,
        )
        .expect("runs");
    t.join().expect("thread");
    assert_eq!(stops.load(Ordering::SeqCst), 1);
    assert!(damped(&rt));
    assert!(
        summary
            .counters
            .safe_stop
            .as_deref()
            .is_some_and(|w| w.contains("signal or Ctrl-C")),
        "{:?}",
        summary.counters.safe_stop
    );
    assert!(summary.to_string().contains("safe stop: damping commanded"), "{summary}");
    // Dropping it after a stop does not stop twice.
    drop(rt);
    assert_eq!(stops.load(Ordering::SeqCst), 1);

    // The end of a run.
    let (mut rt, stops) = runtime(Inject::default());
    let summary = rt
        .run(
            &RunOptions {
                duration_s: Some(0.2),
                realtime: false,
            },
            &AtomicBool::new(false),
            None,
        )
        .expect("runs");
    assert_eq!(summary.counters.steps, 10);
    assert_eq!(stops.load(Ordering::SeqCst), 1);
    assert!(damped(&rt));
    assert_eq!(summary.counters.safe_stop.as_deref(), Some("end of the run"));

    // A runtime stepped by hand and dropped (a caller's early return).
    let (mut rt, stops) = runtime(Inject::default());
    for _ in 0..3 {
        rt.step().expect("step");
        rt.advance(0.02).expect("advance");
    }
    assert!(!damped(&rt), "walking gains while it runs");
    assert_eq!(stops.load(Ordering::SeqCst), 0);
    drop(rt);
    assert_eq!(stops.load(Ordering::SeqCst), 1, "drop commands damping");
}

#[test]
fn invalid_or_stale_ray_frames_stop_the_robot() {
    for (what, inject) in [
        (
            "NaN zone",
            Inject {
                bad_ray_from_step: Some((10, 27, f32::NAN)),
                ..Default::default()
            },
        ),
        (
            "negative zone",
            Inject {
                bad_ray_from_step: Some((10, 90, -0.5)),
                ..Default::default()
            },
        ),
        (
            "infinite zone",
            Inject {
                bad_ray_from_step: Some((10, 150, f32::INFINITY)),
                ..Default::default()
            },
        ),
        (
            "stale frames",
            Inject {
                frames_stop_at_step: Some(10),
                ..Default::default()
            },
        ),
    ] {
        let (mut rt, _) = runtime(inject);
        let mut speeds = vec![];
        for _ in 0..40 {
            let t = rt.step().expect("step");
            speeds.push(t.cmd_filtered.speed);
            rt.advance(0.02).expect("advance");
        }
        assert!(
            speeds[..10].iter().all(|&v| v > 0.5),
            "{what}: walks while the frames are good: {speeds:?}"
        );
        // Bad values stop at once; a stale frame once it is older than 0.25 s
        // (12 Hz frames: the last fresh one is at most 83 ms old at step 10).
        let from = if what == "stale frames" { 10 + 13 + 5 } else { 10 };
        assert!(speeds[from..].iter().all(|&v| v == 0.0), "{what}: stops: {speeds:?}");
        let c = rt.counters();
        assert!(c.ray_fault_steps >= (40 - from) as u64, "{what}: {c:?}");
        let fault = c.last_ray_fault.clone().expect("named");
        let expect = if what == "stale frames" { "max_frame_age_s" } else { "ray zone" };
        assert!(fault.contains(expect), "{what}: {fault}");
    }
}
