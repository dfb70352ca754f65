//! The learner's intake against a real Zenoh peer on 127.0.0.1: chunks are
//! checked one by one on arrival, so a bad chunk costs only itself; chunks
//! of another learner epoch or from a version this learner has not reached
//! are dropped and counted; demo collectors are not waited for; bad
//! settings are refused by name instead of panicking.
use lpnav_bus::{free_loopback_endpoint, Bus, BusConfig, Publisher};
use lpnav_learner::{run_learner, LearnerConfig, LearnerError, LearnerSummary, RunDir};
use lpnav_model::{ActorCritic, BackboneActorCritic, BackboneConfig, PolicyDims};
use lpnav_ppo::PpoConfig;
use lpnav_proto::keys::AliveRole;
use lpnav_proto::messages::{TrajectoryChunk, WeightsUpdate};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

const STEPS: u32 = 4;
const ENVS: u32 = 2;

fn dims() -> PolicyDims {
    BackboneActorCritic::new(BackboneConfig::default(), tch::Device::Cpu)
        .expect("backbone")
        .dims()
}

/// A chunk of the backbone's widths with plain finite values.
fn chunk(actor: &str, epoch: u64, version: u64, d: PolicyDims) -> TrajectoryChunk {
    TrajectoryChunk::filled(actor, epoch, version, STEPS, ENVS, [d.obs as u32, d.critic_obs as u32, d.action as u32])
}

/// Decodes fine (consistent shapes) but has the wrong observation width.
fn misfit(actor: &str, epoch: u64, version: u64, d: PolicyDims) -> TrajectoryChunk {
    chunk(
        actor,
        epoch,
        version,
        PolicyDims {
            obs: 3,
            critic_obs: 5,
            ..d
        },
    )
}

struct Running {
    peer: Bus,
    handle: Option<JoinHandle<Result<LearnerSummary, LearnerError>>>,
    stop: Arc<AtomicBool>,
    _dir: tempfile::TempDir,
}

impl Running {
    fn start(run: &str, cfg: LearnerConfig, before_start: impl FnOnce(&Bus)) -> Self {
        let ep = free_loopback_endpoint().expect("port");
        let learner_bus =
            Bus::open(&BusConfig::loopback(run, &[ep.as_str()], &[]).with_sender("learner"))
                .expect("learner bus");
        let peer = Bus::open(&BusConfig::loopback(run, &[], &[ep.as_str()]).with_sender("peer"))
            .expect("peer bus");
        before_start(&peer);
        let dir = tempfile::tempdir().expect("tempdir");
        let run_dir = RunDir::create(dir.path()).expect("run dir");
        let stop = Arc::new(AtomicBool::new(false));
        let s = Arc::clone(&stop);
        let handle = std::thread::spawn(move || {
            let ppo = PpoConfig {
                steps_per_env: STEPS as usize,
                num_epochs: 1,
                num_mini_batches: 1,
                ..Default::default()
            };
            let r = run_learner(
                &learner_bus,
                &run_dir,
                &cfg,
                &ppo,
                &BackboneConfig::default(),
                &Default::default(),
                None,
                false,
                &s,
            );
            let _ = learner_bus.close();
            r
        });
        Self {
            peer,
            handle: Some(handle),
            stop,
            _dir: dir,
        }
    }

    /// The learner's current (epoch, version), from its latest-value queryable.
    fn weights(&self) -> (u64, u64) {
        let key = self.peer.keys().weights("backbone");
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            if let Some(w) = self
                .peer
                .fetch_latest::<WeightsUpdate>(&key, Duration::from_millis(500))
                .expect("query")
            {
                return (w.message.learner_epoch, w.message.version);
            }
            assert!(
                Instant::now() < deadline,
                "the learner never broadcast weights"
            );
        }
    }

    fn wait_version(&self, version: u64, what: &str) {
        let deadline = Instant::now() + Duration::from_secs(120);
        while self.weights().1 < version {
            assert!(
                Instant::now() < deadline,
                "{what}: the learner did not reach v{version}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn publisher(&self, actor: &str) -> Publisher<TrajectoryChunk> {
        let p = self
            .peer
            .publisher_as::<TrajectoryChunk>(&self.peer.keys().traj(actor), actor)
            .expect("publisher");
        assert!(
            p.wait_for_subscribers(Duration::from_secs(30))
                .expect("matching"),
            "learner never subscribed"
        );
        p
    }

    /// Waits for the learner to finish on its own (iterations done).
    fn finish(mut self, what: &str) -> LearnerSummary {
        let handle = self.handle.take().expect("running");
        let deadline = Instant::now() + Duration::from_secs(180);
        while !handle.is_finished() {
            if Instant::now() > deadline {
                self.stop.store(true, Ordering::Relaxed);
                let _ = handle.join();
                panic!("{what}: the learner did not finish its iterations within 180 s");
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        handle.join().expect("learner thread").expect("learner run")
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn learner_cfg(chunks_per_update: usize, iterations: u64, batch_timeout_s: f32) -> LearnerConfig {
    LearnerConfig {
        chunks_per_update,
        iterations,
        batch_timeout_s,
        torch_threads: 1,
        checkpoint_every: 0,
        plot_every: 0,
        progress: false,
        ..Default::default()
    }
}

/// Batches of two: a misfit chunk used to fail the batch it joined (and so
/// strand the good chunk beside it); chunks of a predecessor learner's
/// epoch and from a version not yet reached were trained on as lag 0.
#[test]
fn bad_chunks_are_dropped_alone_on_arrival_and_counted_by_cause() {
    let d = dims();
    let l = Running::start("intake", learner_cfg(2, 3, 600.0), |_| {});
    let (epoch, v0) = l.weights();
    assert_eq!(v0, 0);
    let a = l.publisher("actor-a");
    a.send(&misfit("actor-a", epoch, 0, d)).unwrap();
    a.send(&chunk("actor-a", epoch, 0, d)).unwrap();
    a.send(&chunk("actor-a", epoch, 0, d)).unwrap();
    l.wait_version(1, "a misfit chunk beside two good ones");
    a.send(&chunk("actor-a", epoch, 99, d)).unwrap();
    a.send(&chunk("actor-a", epoch - 1, 1, d)).unwrap();
    a.send(&chunk("actor-a", epoch, 1, d)).unwrap();
    a.send(&chunk("actor-a", epoch, 1, d)).unwrap();
    l.wait_version(
        2,
        "a future version and a predecessor's epoch beside good chunks",
    );
    a.send(&chunk("actor-a", epoch, 2, d)).unwrap();
    a.send(&chunk("actor-a", epoch, 1, d)).unwrap();
    let s = l.finish("three batches of good chunks");
    assert_eq!(s.iterations, 3);
    assert_eq!(
        (
            s.refused.misfit,
            s.refused.future_version,
            s.refused.foreign_epoch
        ),
        (1, 1, 1),
        "{:?}",
        s.refused
    );
    assert_eq!(s.epoch, epoch);
    // The lag-1 chunk of the last batch is labelled as such.
    assert_eq!(
        s.lag.counts.get(&1).copied(),
        Some(u64::from(STEPS * ENVS)),
        "{:?}",
        s.lag.counts
    );
}

/// `chunks_per_update = 0` waits for one chunk from every live PPO actor:
/// a demo collector's token is not one of them, and an actor whose chunk
/// is refused is waited for only until the batch timeout, then the batch
/// trains on the rest instead of failing as a whole every time.
#[test]
fn one_chunk_per_live_actor_ignores_collectors_and_survives_a_bad_actor() {
    let d = dims();
    let tokens = std::sync::Mutex::new(Vec::new());
    let l = Running::start("per-actor", learner_cfg(0, 2, 10.0), |peer| {
        let mut t = tokens.lock().unwrap();
        t.push(
            peer.declare_alive(AliveRole::PpoActor, "actor-a")
                .unwrap(),
        );
        t.push(
            peer.declare_alive(AliveRole::DemoCollector, "collector-0")
                .unwrap(),
        );
    });
    let (epoch, _) = l.weights();
    let a = l.publisher("actor-a");
    // Iteration 1: the only PPO actor delivered, so the batch is full at
    // once: the collector (which never sends chunks) is not waited for.
    a.send(&chunk("actor-a", epoch, 0, d)).unwrap();
    l.wait_version(1, "one live PPO actor and a collector");
    // Iteration 2: a second actor joins and sends a misfit chunk.
    let b_token = l
        .peer
        .declare_alive(AliveRole::PpoActor, "actor-b")
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let b = l.publisher("actor-b");
    b.send(&misfit("actor-b", epoch, 1, d)).unwrap();
    a.send(&chunk("actor-a", epoch, 1, d)).unwrap();
    let s = l.finish("a live actor whose chunk is refused");
    assert_eq!(s.iterations, 2);
    assert_eq!(s.refused.misfit, 1);
    assert!(s.actors_seen.contains("actor-b"));
    drop(b_token);
    drop(tokens);
}

/// A NaN or negative timeout used to panic in `Duration::from_secs_f32`;
/// now the run is refused, naming the field.
#[test]
fn bad_learner_settings_are_refused_by_name() {
    for (cfg, field) in [
        (
            LearnerConfig {
                batch_timeout_s: f32::NAN,
                ..Default::default()
            },
            "batch_timeout_s",
        ),
        (
            LearnerConfig {
                batch_timeout_s: -1.0,
                ..Default::default()
            },
            "batch_timeout_s",
        ),
        (
            LearnerConfig {
                batch_timeout_s: f32::INFINITY,
                ..Default::default()
            },
            "batch_timeout_s",
        ),
        (
            LearnerConfig {
                min_chunks: 0,
                ..Default::default()
            },
            "min_chunks",
        ),
        (
            LearnerConfig {
                traj_queue_mib: 0,
                ..Default::default()
            },
            "traj_queue_mib",
        ),
        (
            LearnerConfig {
                policy: "a/b".into(),
                ..Default::default()
            },
            "policy",
        ),
        (
            LearnerConfig {
                device: "gpu".into(),
                ..Default::default()
            },
            "device",
        ),
    ] {
        let err = cfg.validate().expect_err(field).to_string();
        assert!(err.contains(&format!("[learner] {field}")), "{err}");
    }
    LearnerConfig::default()
        .validate()
        .expect("defaults are valid");
    // Through the process entry point: an error, no panic.
    let ep = free_loopback_endpoint().unwrap();
    let bus = Bus::open(&BusConfig::loopback("bad-cfg", &[ep.as_str()], &[])).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let run_dir = RunDir::create(dir.path()).unwrap();
    let cfg = LearnerConfig {
        batch_timeout_s: f32::NAN,
        progress: false,
        ..Default::default()
    };
    let stop = AtomicBool::new(false);
    let err = run_learner(
        &bus,
        &run_dir,
        &cfg,
        &Default::default(),
        &Default::default(),
        &Default::default(),
        None,
        false,
        &stop,
    )
    .expect_err("NaN timeout");
    assert!(
        matches!(
            err,
            LearnerError::Config {
                field: "batch_timeout_s",
                ..
            }
        ),
        "{err}"
    );
    bus.close().unwrap();
}
