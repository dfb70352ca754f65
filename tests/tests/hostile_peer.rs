//! A hostile peer on 127.0.0.1 against a running learner, a running actor
//! and a running deploy loop (real Zenoh sessions, the real MuJoCo envs and
//! libtorch): crafted
//! envelopes (garbage, a future schema version, shapes that overflow, a
//! huge sequence number, another run id, another learner epoch, a version
//! from the future, a bad checksum) are each dropped and counted under a
//! name, nothing panics, and the good messages between them still train.
//! Bad config files are refused by `lpnav learner` / `lpnav actor` as
//! processes, naming the field. The deploy loop takes crafted goals
//! (garbage, a future schema, NaN, another run, an hour-ahead stamp, a speed
//! of 30 m/s, sequence numbers at u64::MAX), counts each by name, and still
//! follows the good goal that comes after them.
use lpnav_actor::{run_actor, ActorConfig};
use lpnav_bus::{free_loopback_endpoint, Bus, BusConfig, RawPublisher, Subscriber};
use lpnav_learner::{run_learner, LearnerConfig, RunDir};
use lpnav_model::{ActorCritic, BackboneActorCritic, BackboneConfig, NamedState, PolicyDims};
use lpnav_ppo::PpoConfig;
use lpnav_proto::envelope::{self, Header, WireMessage};
use lpnav_proto::messages::{ChunkReceipt, TrajectoryChunk, WeightsUpdate};
use lpnav_proto::{F32Array, MAGIC, SCHEMA_VERSION};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const DRIVER: &str = env!("CARGO_BIN_EXE_lpnav-driver");

/// An envelope written field by field, without `encode`'s validation: what
/// a hostile or broken peer can put on the wire.
fn raw_envelope<M: WireMessage>(version: u16, header: &Header, body: &M) -> Vec<u8> {
    let mut out = MAGIC.to_vec();
    out.extend_from_slice(&version.to_le_bytes());
    out.push(M::KIND as u8);
    out.push(0);
    out.extend(bincode::serde::encode_to_vec(header, bincode::config::standard()).expect("header"));
    out.extend(bincode::serde::encode_to_vec(body, bincode::config::standard()).expect("body"));
    out
}

fn header(run: &str, sender: &str, seq: u64) -> Header {
    Header::new(run, sender, seq)
}

fn backbone_cfg() -> BackboneConfig {
    BackboneConfig {
        obs_layout: lpnav_model::backbone_layout_fingerprint(
            &lpnav_sim::obs::backbone_actor().fingerprint(),
            &lpnav_sim::obs::backbone_critic().fingerprint(),
        ),
        ..Default::default()
    }
}

fn chunk(epoch: u64, version: u64, d: PolicyDims) -> TrajectoryChunk {
    TrajectoryChunk::filled("evil", epoch, version, 4, 2, [d.obs as u32, d.critic_obs as u32, d.action as u32])
}

/// The next chunk `accept` takes (others are skipped), within 180 s, with
/// its envelope seq (what a learner's receipt names).
fn next_chunk(
    chunks: &Subscriber<TrajectoryChunk>,
    what: &str,
    accept: impl Fn(&TrajectoryChunk) -> bool,
) -> (u64, TrajectoryChunk) {
    let deadline = Instant::now() + Duration::from_secs(180);
    loop {
        assert!(
            Instant::now() < deadline,
            "{what}: no such chunk within 180 s"
        );
        if let Some(c) = chunks.recv_timeout(Duration::from_millis(200)).unwrap() {
            if accept(&c.message) {
                return (c.header.seq, c.message);
            }
        }
    }
}

fn wait_subscribed(p: &RawPublisher) {
    assert!(
        p.wait_for_subscribers(Duration::from_secs(60))
            .expect("matching"),
        "nobody subscribed to {}",
        p.key()
    );
}

#[test]
fn a_running_learner_counts_and_survives_crafted_trajectory_envelopes() {
    let run = "hostile-l";
    let ep = free_loopback_endpoint().unwrap();
    let learner_bus =
        Bus::open(&BusConfig::loopback(run, &[ep.as_str()], &[]).with_sender("learner")).unwrap();
    let peer =
        Bus::open(&BusConfig::loopback(run, &[], &[ep.as_str()]).with_sender("evil")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let run_dir = RunDir::create(dir.path()).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let s = Arc::clone(&stop);
    let learner = std::thread::spawn(move || {
        let cfg = LearnerConfig {
            chunks_per_update: 2,
            iterations: 2,
            batch_timeout_s: 600.0,
            torch_threads: 1,
            checkpoint_every: 0,
            plot_every: 0,
            progress: false,
            ..Default::default()
        };
        let ppo = PpoConfig {
            steps_per_env: 4,
            num_epochs: 1,
            num_mini_batches: 1,
            ..Default::default()
        };
        run_learner(
            &learner_bus,
            &run_dir,
            &cfg,
            &ppo,
            &BackboneConfig::default(),
            &Default::default(),
            None,
            false,
            &s,
        )
    });
    let key = peer.keys().weights("backbone");
    let deadline = Instant::now() + Duration::from_secs(60);
    let epoch = loop {
        if let Some(w) = peer
            .fetch_latest::<WeightsUpdate>(&key, Duration::from_millis(500))
            .unwrap()
        {
            break w.message.learner_epoch;
        }
        assert!(
            Instant::now() < deadline,
            "the learner never broadcast weights"
        );
    };
    let d = BackboneActorCritic::new(BackboneConfig::default(), tch::Device::Cpu)
        .unwrap()
        .dims();
    let raw = peer.raw_publisher(&peer.keys().traj("evil")).unwrap();
    wait_subscribed(&raw);
    let good = |seq: u64| envelope::encode(&header(run, "evil", seq), &chunk(epoch, 0, d)).unwrap();
    // Garbage, then a future schema version of a good chunk.
    raw.send(b"not an lpnav envelope at all".to_vec()).unwrap();
    let mut future_schema = good(0);
    future_schema[4..6].copy_from_slice(&(SCHEMA_VERSION + 1).to_le_bytes());
    raw.send(future_schema).unwrap();
    // Shapes whose critic width wraps a u32 (zero steps: every array matches
    // its shape): the validation bug that panicked the subscriber.
    let mut wrap = chunk(
        epoch,
        0,
        PolicyDims {
            obs: 5,
            critic_obs: 5,
            action: 1,
        },
    );
    wrap.num_steps = 0;
    for a in [&mut wrap.obs, &mut wrap.actions, &mut wrap.action_mean] {
        a.shape[0] = 0;
        a.data.clear();
    }
    for a in [
        &mut wrap.log_probs,
        &mut wrap.rewards,
        &mut wrap.dones,
        &mut wrap.timeouts,
    ] {
        *a = F32Array::zeros(&[0, 2]);
    }
    wrap.critic_shared_prefix = 5;
    wrap.critic_obs = F32Array::new(vec![0, 2, u32::MAX], vec![]);
    raw.send(raw_envelope(SCHEMA_VERSION, &header(run, "evil", 0), &wrap))
        .unwrap();
    // Another run's chunk on this run's key.
    raw.send(envelope::encode(&header("smoke", "evil", 0), &chunk(epoch, 0, d)).unwrap())
        .unwrap();
    // Decodable but refused on arrival: a future version, a predecessor's
    // epoch, the wrong widths.
    raw.send(envelope::encode(&header(run, "evil", 1), &chunk(epoch, 7, d)).unwrap())
        .unwrap();
    raw.send(envelope::encode(&header(run, "evil", 2), &chunk(epoch - 1, 0, d)).unwrap())
        .unwrap();
    let small = PolicyDims {
        obs: 3,
        critic_obs: 4,
        action: 1,
    };
    raw.send(envelope::encode(&header(run, "evil", 3), &chunk(epoch, 0, small)).unwrap())
        .unwrap();
    // Four good chunks whose sequence numbers jump to u64::MAX - 1, go
    // back, then jump again: trained on, the gaps saturate.
    for seq in [4, u64::MAX - 1, 5, u64::MAX] {
        raw.send(good(seq)).unwrap();
    }
    let deadline = Instant::now() + Duration::from_secs(180);
    while !learner.is_finished() {
        if Instant::now() > deadline {
            stop.store(true, Ordering::Relaxed);
            let _ = learner.join();
            panic!("the learner did not train on the good chunks within 180 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let s = learner
        .join()
        .expect("the learner thread did not panic")
        .expect("learner run");
    assert_eq!(s.iterations, 2, "four good chunks, two per batch");
    let errors = &s.traj_stream.decode_errors;
    assert_eq!(errors.get("bad_magic"), Some(&1), "{errors:?}");
    assert_eq!(errors.get("version_mismatch"), Some(&1), "{errors:?}");
    assert_eq!(errors.get("invalid"), Some(&1), "{errors:?}");
    assert_eq!(s.traj_stream.foreign_run, 1);
    assert_eq!(s.traj_stream.missing, u64::MAX, "saturated, not overflowed");
    assert_eq!(s.traj_stream.restarts, 1);
    assert_eq!(
        (
            s.refused.future_version,
            s.refused.foreign_epoch,
            s.refused.misfit
        ),
        (1, 1, 1),
        "{:?}",
        s.refused
    );
    peer.close().unwrap();
}

#[test]
fn a_running_actor_follows_a_new_learner_and_counts_hostile_weights() {
    let run = "hostile-a";
    let ep = free_loopback_endpoint().unwrap();
    let fake =
        Bus::open(&BusConfig::loopback(run, &[ep.as_str()], &[]).with_sender("learner")).unwrap();
    let actor_bus =
        Bus::open(&BusConfig::loopback(run, &[], &[ep.as_str()]).with_sender("actor-h")).unwrap();
    let model_cfg = backbone_cfg();
    let net = BackboneActorCritic::new(model_cfg.clone(), tch::Device::Cpu).unwrap();
    let weights = |epoch: u64, version: u64| {
        net.to_policy_update("backbone", version)
            .unwrap()
            .with_epoch(epoch)
    };
    // What the learner sends once it took the actor's chunk `seq`: an
    // on-policy actor waits for that receipt.
    let taking = |epoch: u64, version: u64, seq: u64| {
        weights(epoch, version).with_chunks_taken(vec![ChunkReceipt { actor_id: "actor-h".into(), seq }])
    };
    let key = fake.keys().weights("backbone");
    let (epoch_a, epoch_b) = (1_000, 2_000);
    let old_learner = fake.latest_publisher::<WeightsUpdate>(&key).unwrap();
    old_learner.send(&weights(epoch_a, 3)).unwrap();
    let chunks = fake
        .subscribe::<TrajectoryChunk>(&fake.keys().traj_all())
        .unwrap();

    let stop = Arc::new(AtomicBool::new(false));
    let s = Arc::clone(&stop);
    let cfg = ActorConfig {
        num_envs: 2,
        steps_per_chunk: 4,
        telemetry_every: 0,
        weights_timeout_s: 120.0,
        // A stall would outlast the test: any wait here is a failure.
        weights_wait_s: 3_600.0,
        wait_for_weights: true,
        ..Default::default()
    };
    let actor = std::thread::spawn(move || {
        let r = run_actor(
            &actor_bus,
            "actor-h",
            &Default::default(),
            &cfg,
            &model_cfg,
            &s,
        );
        let _ = actor_bus.close();
        r
    });
    let (first_seq, _) = next_chunk(
        &chunks,
        "first chunk with the old learner's v3",
        |c: &TrajectoryChunk| (c.learner_epoch, c.policy_version) == (epoch_a, 3),
    );

    let raw = fake.raw_publisher(&key).unwrap();
    wait_subscribed(&raw);
    raw.send(b"garbage".to_vec()).unwrap();
    let mut future_schema =
        envelope::encode(&header(run, "evil", 0), &weights(epoch_a, 4)).unwrap();
    future_schema[4..6].copy_from_slice(&(SCHEMA_VERSION + 1).to_le_bytes());
    raw.send(future_schema).unwrap();
    let mut bad_sum = weights(epoch_a, 4);
    bad_sum.checksum ^= 1;
    raw.send(raw_envelope(
        SCHEMA_VERSION,
        &header(run, "evil", 1),
        &bad_sum,
    ))
    .unwrap();
    // Another run's weights, newer by version: must not be adopted.
    raw.send(envelope::encode(&header("smoke", "evil", 2), &weights(epoch_a, 50)).unwrap())
        .unwrap();
    // Valid weights of an older epoch (a replaced learner) with sequence
    // numbers jumping to u64::MAX and back.
    for seq in [3, u64::MAX - 1, 4, u64::MAX] {
        raw.send(envelope::encode(&header(run, "evil", seq), &weights(epoch_a - 1, 60)).unwrap())
            .unwrap();
    }
    old_learner.send(&taking(epoch_a, 4, first_seq)).unwrap();
    next_chunk(
        &chunks,
        "a chunk with v4 after the hostile weights",
        |c: &TrajectoryChunk| (c.learner_epoch, c.policy_version) == (epoch_a, 4),
    );

    // The learner restarts from an older checkpoint: a new epoch at v0.
    drop(old_learner);
    let new_learner = fake.latest_publisher::<WeightsUpdate>(&key).unwrap();
    new_learner.send(&weights(epoch_b, 0)).unwrap();
    let (seq_v0, _) = next_chunk(
        &chunks,
        "a chunk with the new learner's v0",
        |c: &TrajectoryChunk| (c.learner_epoch, c.policy_version) == (epoch_b, 0),
    );
    // The old learner, still broadcasting: refused.
    raw.send(envelope::encode(&header(run, "learner-old", 0), &weights(epoch_a, 9)).unwrap())
        .unwrap();
    new_learner.send(&taking(epoch_b, 1, seq_v0)).unwrap();
    next_chunk(
        &chunks,
        "a chunk with the new learner's v1",
        |c: &TrajectoryChunk| (c.learner_epoch, c.policy_version) == (epoch_b, 1),
    );

    stop.store(true, Ordering::Relaxed);
    let s = actor
        .join()
        .expect("the actor thread did not panic")
        .expect("actor run");
    assert_eq!((s.learner_epoch, s.weights_version), (epoch_b, 1));
    assert_eq!(s.learner_restarts, 1);
    assert!(
        s.stale_weights >= 5,
        "4 of an older epoch + the old learner's v9: {}",
        s.stale_weights
    );
    let w = &s.weights_stream;
    assert_eq!(w.decode_errors.get("bad_magic"), Some(&1), "{w:?}");
    assert_eq!(w.decode_errors.get("version_mismatch"), Some(&1), "{w:?}");
    assert_eq!(
        w.decode_errors.get("invalid"),
        Some(&1),
        "bad checksum: {w:?}"
    );
    assert_eq!(w.foreign_run, 1);
    assert_eq!(w.missing, u64::MAX);
    assert!(w.restarts >= 1);
    fake.close().unwrap();
}

/// Bad settings in a config file: the processes exit with an error naming
/// the section and field (a NaN timeout used to panic in `Duration`).
#[test]
fn train_learner_and_actor_processes_refuse_bad_config_fields_by_name() {
    let dir = tempfile::tempdir().unwrap();
    for (command, body, field) in [
        (
            "learner",
            "[learner]\nbatch_timeout_s = nan\n",
            "[learner] batch_timeout_s",
        ),
        (
            "learner",
            "[learner]\nbatch_timeout_s = -1.0\n",
            "[learner] batch_timeout_s",
        ),
        ("actor", "[actor]\nnum_envs = 0\n", "[actor] num_envs"),
        (
            "actor",
            "[actor]\nsteps_per_chunk = 0\n",
            "[actor] steps_per_chunk",
        ),
        (
            "actor",
            "[actor]\nweights_wait_s = inf\n",
            "[actor] weights_wait_s",
        ),
        // Still in `[run]`: the supervisor's waits.
        ("train", "restart_backoff_s = nan\n", "[run] restart_backoff_s"),
        ("train", "learner_stop_timeout_s = -5.0\n", "[run] learner_stop_timeout_s"),
        ("train", "actor_healthy_after_s = inf\n", "[run] actor_healthy_after_s"),
        ("train", "restart_backoff_max_s = 0.5\n", "[run] restart_backoff_max_s"),
        // Domain randomisation ranges.
        (
            "train",
            "[env.randomization]\nfriction_scale = [1.2, 0.4]\n",
            "env.randomization.friction_scale",
        ),
        (
            "train",
            "[env.randomization]\npush_speed_mps = 0.5\npush_interval_s = [0.0, 2.0]\n",
            "env.randomization.push_interval_s",
        ),
    ] {
        let path = dir.path().join("bad.toml");
        std::fs::write(
            &path,
            format!(
                "[run]\nname = \"bad-cfg\"\nruns_dir = \"{}\"\n\n{body}",
                dir.path().display()
            ),
        )
        .unwrap();
        let ep = free_loopback_endpoint().unwrap();
        let flag = if command == "learner" {
            "--listen"
        } else {
            "--connect"
        };
        let mut cmd = Command::new(DRIVER);
        cmd.args([command, "--config"]).arg(&path);
        if command != "train" {
            cmd.args([flag, ep.as_str()]);
        }
        let out = cmd.output().expect("run driver");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{command} with {body:?} ran");
        assert!(stderr.contains(field), "{command} with {body:?}: {stderr}");
        assert!(
            !stderr.contains("panicked"),
            "{command} with {body:?} panicked: {stderr}"
        );
    }
}

/// Steps the runtime at ~50 Hz for `seconds` (the sim robot advancing one
/// control period per step), so that bus goals are taken in.
fn step_for(rt: &mut lpnav_deploy::Runtime<lpnav_deploy::SimRobot>, seconds: f64) {
    let started = Instant::now();
    while started.elapsed().as_secs_f64() < seconds {
        rt.step().expect("the runtime keeps stepping");
        rt.advance(0.02).expect("physics");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_running_deploy_counts_crafted_goals_and_still_follows_a_good_one() {
    use lpnav_deploy::{DeployConfig, GoalSource, JointTable, Mode, Runtime, RuntimeIo, SimRobot};
    use lpnav_proto::messages::NavGoal;
    let run = "hostile-d";
    let ep = free_loopback_endpoint().unwrap();
    let robot_bus = Bus::open(&BusConfig::loopback(run, &[ep.as_str()], &[]).with_sender("robot")).unwrap();
    let peer = Bus::open(&BusConfig::loopback(run, &[], &[ep.as_str()]).with_sender("evil")).unwrap();
    let goals = robot_bus.subscribe::<NavGoal>(&robot_bus.keys().goal()).unwrap();
    // Untrained weights fall within seconds: the fall checks are off so
    // that the goal logic alone decides the mode.
    let cfg = DeployConfig { tilt_limit_deg: 180.0, min_base_height_m: -1.0, ..DeployConfig::default() };
    let model = lpnav_sim::scene::load_training_model(16, &lpnav_sim::scene::default_cache_dir()).unwrap();
    let layout = lpnav_sim::layouts::generate(&Default::default(), lpnav_proto::layout::LayoutFamily::Flat, 0);
    let robot = SimRobot::new(&model, &cfg.robot, &cfg.nav.sensors, &layout, cfg.sim.clone()).unwrap();
    let joints = JointTable::from_g1(robot.g1());
    tch::manual_seed(1);
    let net = BackboneActorCritic::new(
        BackboneConfig { obs_layout: lpnav_deploy::weights::runtime_layout(), ..Default::default() },
        tch::Device::Cpu,
    )
    .unwrap();
    let max_speed = cfg.max_goal_speed_mps;
    let mut rt = Runtime::new(cfg, robot, joints, net, 1, GoalSource::Bus, RuntimeIo { goals: Some(goals), ..Default::default() })
        .unwrap();

    let raw = peer.raw_publisher(&peer.keys().goal()).unwrap();
    wait_subscribed(&raw);
    let now_ns = || std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as u64;
    let goal = |body: [f32; 2], speed: f32, stamp_ns: u64| NavGoal { goal_body: body, speed, stamp_ns };
    let good = |seq: u64, g: &NavGoal| envelope::encode(&header(run, "evil", seq), g).unwrap();
    // Undecodable: garbage, a future schema, a NaN goal written past
    // `encode`'s validation; another run's goal on this run's key.
    raw.send(b"\x00\x01 not a goal".to_vec()).unwrap();
    let mut future_schema = good(0, &goal([1.0, 0.0], 0.5, now_ns()));
    future_schema[4..6].copy_from_slice(&(SCHEMA_VERSION + 1).to_le_bytes());
    raw.send(future_schema).unwrap();
    raw.send(raw_envelope(SCHEMA_VERSION, &header(run, "evil", 1), &goal([f32::NAN, 0.0], 0.5, now_ns()))).unwrap();
    raw.send(envelope::encode(&header("smoke", "evil", 2), &goal([9.0, 9.0], 0.5, now_ns())).unwrap()).unwrap();
    // Decodable but refused by the goal logic: stamped an hour ahead (would
    // lock out every later goal), then sequence numbers at u64::MAX.
    raw.send(good(3, &goal([9.0, -9.0], 0.5, now_ns() + 3_600_000_000_000))).unwrap();
    step_for(&mut rt, 0.5);
    assert_eq!(*rt.mode(), Mode::NoGoal, "nothing crafted was taken as a goal: {:?}", rt.mode());

    // A speed far above the trained maximum is clamped; the sequence number
    // jumps to u64::MAX and back (the counters saturate, nothing panics).
    raw.send(good(u64::MAX, &goal([5.0, 0.0], 30.0, now_ns()))).unwrap();
    raw.send(good(4, &goal([5.0, 0.0], 30.0, now_ns()))).unwrap();
    let mut walked = None;
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(3) {
        raw.send(good(5 + started.elapsed().as_millis() as u64, &goal([5.0, 0.0], 30.0, now_ns()))).unwrap();
        let t = rt.step().expect("step");
        rt.advance(0.02).expect("physics");
        if *rt.mode() == Mode::Walk {
            walked = Some(t.cmd_goal.speed);
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(walked, Some(max_speed), "the good goal is followed, at the clamped speed");
    // The u64::MAX goal alone may have started the walk before the jump
    // back arrived: keep the good stream going until the subscriber has
    // seen it (a race in the test, seen once in CI).
    let started = Instant::now();
    while rt.goal_stream().map_or(0, |s| s.restarts) == 0 && started.elapsed() < Duration::from_secs(3) {
        raw.send(good(100 + started.elapsed().as_millis() as u64, &goal([5.0, 0.0], 30.0, now_ns()))).unwrap();
        rt.step().expect("step");
        rt.advance(0.02).expect("physics");
        std::thread::sleep(Duration::from_millis(20));
    }

    let stream = rt.goal_stream().expect("bus goals");
    let errors = &stream.decode_errors;
    assert_eq!(errors.get("bad_magic"), Some(&1), "{errors:?}");
    assert_eq!(errors.get("version_mismatch"), Some(&1), "{errors:?}");
    assert_eq!(errors.get("invalid"), Some(&1), "{errors:?}");
    assert_eq!(stream.foreign_run, 1, "{stream:?}");
    assert!(stream.restarts >= 1, "the jump back from u64::MAX is a restart: {stream:?}");
    let (_, from_the_future, _, clamped) = rt.goal_refusals();
    assert_eq!(from_the_future, 1);
    assert!(clamped >= 1);
    assert_eq!(rt.counters().goals_refused, 1, "only the future-stamped goal reached the tracker and was refused");
    let summary = rt.run(&lpnav_deploy::RunOptions { duration_s: Some(0.1), realtime: false }, &AtomicBool::new(false), None).unwrap();
    let text = summary.to_string();
    assert!(text.contains("goal stream") && text.contains("bad_magic") && text.contains("of another run"), "{text}");
    drop(rt);
    let _ = peer.close();
    let _ = robot_bus.close();
}
