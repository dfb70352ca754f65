//! Actor process: steps N batched G1 envs, runs CPU inference with the
//! newest backbone weights it has, and publishes one
//! [`TrajectoryChunk`] per `steps_per_chunk` steps (tagged with the
//! behaviour-policy version), episode statistics and decimated telemetry
//! over Zenoh. It announces itself with a liveliness token and an
//! [`ActorHello`]; a late joiner fetches the current weights with a query.
//!
//! ```no_run
//! use lpnav_actor::{run_actor, ActorConfig};
//! use lpnav_bus::{Bus, BusConfig};
//! use std::sync::{atomic::AtomicBool, Arc};
//! let bus = Bus::open(&BusConfig::client_of("run-1", "tcp/127.0.0.1:7447"))?;
//! let stop = Arc::new(AtomicBool::new(false));
//! let summary = run_actor(&bus, "actor-0", &Default::default(), &ActorConfig::default(), &Default::default(), &stop)?;
//! println!("{summary:?}");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
use lpnav_bus::{Bus, BusError};
use lpnav_model::{to_f32_vec as to_vec, ActorCritic, BackboneActorCritic, BackboneConfig, NamedState, WeightsPart};
use lpnav_nav::command::VelocityCurriculumState;
use lpnav_ppo::{ChunkRecorder, StepOutcome};
use lpnav_proto::messages::{
    ActorHello, CurriculumUpdate, EpisodeStats, EpisodeSummary, Telemetry, TrajectoryChunk, WeightsUpdate,
};
use lpnav_sim::env::{EnvConfig, VecEnv};
use lpnav_sim::scene;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tch::{Device, Tensor};

/// Settings of one actor process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActorConfig {
    /// Envs this process steps, batched on one thread.
    pub num_envs: usize,
    /// libtorch threads for inference. 1: measured here, a 2-thread libtorch
    /// slowed 5x when another process held one of the two cores.
    pub torch_threads: usize,
    /// Steps per env in one trajectory chunk (the paper's 24).
    pub steps_per_chunk: usize,
    /// Publish env 0's telemetry every N policy steps (0 = off). 10 gives
    /// 5 Hz per actor: enough to watch, negligible on the wire.
    pub telemetry_every: u64,
    /// How long to wait for the learner's first weights, s.
    pub weights_timeout_s: f32,
    /// Name of the policy whose weights this actor follows.
    pub policy: String,
    /// After each chunk, wait for weights newer than the ones that produced
    /// it (on-policy PPO: zero policy lag). Off, the actor keeps stepping
    /// with the weights it has (more throughput, lag > 0, which the learner
    /// bounds and measures).
    pub wait_for_weights: bool,
    /// Longest wait for new weights in `wait_for_weights` mode, s; then the
    /// actor goes on with the weights it has (the learner may have dropped
    /// the chunk, or restarted).
    pub weights_wait_s: f32,
    /// While waiting for new weights, ask the learner's latest-value
    /// queryable this often, s. Weights broadcasts are droppable (a dead
    /// host's link must not hold the router), so one can be missed; 10 s is
    /// past a learner update on this kind of machine, so a healthy run
    /// rarely fetches what it is about to receive anyway.
    pub weights_refetch_s: f32,
    /// In `wait_for_weights` mode, how many chunks the actor may run ahead
    /// of the weights they produce. 0: after each chunk, wait for the
    /// weights trained on it (lag 0, actor and learner take turns). 1:
    /// collect the next chunk with the current weights while the learner
    /// trains on the last one (lag 1, corrected by PPO's ratio), so
    /// collection and learning overlap on two cores.
    pub policy_lag: u64,
}

/// The seq of this actor's chunk that the weights must reflect before the
/// next chunk starts, in on-policy mode: the newest published chunk (seq
/// `next_seq - 1`) `lag` back, if it was published at or after
/// `first_counted` (the first chunk since the actor's first weights, a new
/// learner, or a wait that timed out). `None`: no wait.
///
/// The learner says which chunks it took in each weights broadcast
/// ([`WeightsUpdate::chunks_taken`]), so a chunk still queued at the
/// learner holds the actor back. (Counting weights versions instead let
/// one chunk stay queued for good after an iteration that closed without
/// it: versions kept coming one per chunk while each chunk of that actor
/// went in one iteration late, until the lag passed the learner's
/// `max_policy_lag` and chunks were dropped.)
pub fn chunk_to_wait_for(next_seq: u64, first_counted: u64, lag: u64) -> Option<u64> {
    next_seq.checked_sub(1)?.checked_sub(lag).filter(|&seq| seq >= first_counted)
}

/// Whether weights whose receipt for this actor is `taken` still miss the
/// chunk `required`.
fn misses(required: Option<u64>, taken: Option<u64>) -> bool {
    required.is_some_and(|r| taken.is_none_or(|t| t < r))
}

impl Default for ActorConfig {
    fn default() -> Self {
        Self {
            num_envs: 16,
            torch_threads: 1,
            steps_per_chunk: 24,
            telemetry_every: 10,
            weights_timeout_s: 60.0,
            policy: "backbone".into(),
            wait_for_weights: true,
            weights_wait_s: 30.0,
            weights_refetch_s: 10.0,
            policy_lag: 0,
        }
    }
}

/// Longest timeout the actor config accepts, s (a day): past it a typo
/// (1e30) would mean "never", and `Duration` arithmetic gains nothing.
pub const MAX_TIMEOUT_S: f32 = 86_400.0;

impl ActorConfig {
    /// Refuses settings the actor cannot run with, naming the field.
    pub fn validate(&self) -> Result<(), ActorError> {
        let bad = |field: &'static str, reason: String| Err(ActorError::Config { field, reason });
        for (field, n) in [
            ("num_envs", self.num_envs),
            ("torch_threads", self.torch_threads),
            ("steps_per_chunk", self.steps_per_chunk),
        ] {
            if n == 0 {
                return bad(field, "0: must be at least 1".into());
            }
        }
        if self.num_envs > 1 << 16 || self.steps_per_chunk > 1 << 16 {
            return bad(
                if self.num_envs > 1 << 16 { "num_envs" } else { "steps_per_chunk" },
                format!("{} x {}: at most 65536 each", self.num_envs, self.steps_per_chunk),
            );
        }
        for (field, s) in [
            ("weights_timeout_s", self.weights_timeout_s),
            ("weights_wait_s", self.weights_wait_s),
            ("weights_refetch_s", self.weights_refetch_s),
        ] {
            if !(s.is_finite() && s > 0.0 && s <= MAX_TIMEOUT_S) {
                return bad(
                    field,
                    format!("{s} s: must be a positive, finite number of seconds, at most {MAX_TIMEOUT_S}"),
                );
            }
        }
        if let Err(e) = lpnav_proto::keys::segment("policy", &self.policy) {
            return bad("policy", e.to_string());
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    #[error("actor config `[actor] {field}` = {reason}")]
    Config { field: &'static str, reason: String },
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    #[error("env: {0}")]
    Env(#[from] lpnav_sim::env::EnvError),
    #[error("scene: {0}")]
    Scene(#[from] lpnav_sim::scene::SceneError),
    #[error("model: {0}")]
    Model(#[from] lpnav_model::ModelError),
    #[error("no weights for `{policy}` arrived within {seconds} s: is the learner running and reachable?")]
    NoWeights { policy: String, seconds: f32 },
    #[error("recording a chunk: {0}")]
    Chunk(#[from] lpnav_ppo::PpoError),
    #[error("actor id: {0}")]
    Key(#[from] lpnav_proto::KeyError),
}

/// What an actor did before it stopped.
#[derive(Debug, Clone, Default)]
pub struct ActorSummary {
    pub chunks: u64,
    pub env_steps: u64,
    pub episodes: u64,
    pub weights_version: u64,
    pub weights_updates: u64,
    pub rejected_weights: u64,
    /// Epoch of the learner whose weights the actor held at the end.
    pub learner_epoch: u64,
    /// Weights of a new learner epoch adopted although their version was
    /// not above the one held (a learner restarted or resumed from an
    /// older checkpoint): the actor's version count started over.
    pub learner_restarts: u64,
    /// Weights skipped as not newer than those held: a version not above
    /// it within the epoch (duplicates included), or an older epoch (a
    /// replaced learner still broadcasting).
    pub stale_weights: u64,
    /// Weights taken by query while waiting: their broadcast never came
    /// (dropped on a congested or dead link, or lost in a reconnect).
    pub weights_refetched: u64,
    /// The weights subscriber's counters: undecodable messages by class,
    /// envelopes of another run, sequence gaps and restarts.
    pub weights_stream: lpnav_bus::SubscriberStats,
    /// The commanded-speed cap the envs sampled under at the end, m/s.
    pub curriculum_v_max: f32,
    /// Curriculum states adopted from the learner.
    pub curriculum_updates: u64,
    /// Curriculum states refused (a level this actor's config lacks).
    pub rejected_curriculum: u64,
}

/// Adopts the learner's curriculum state, or counts and reports a refusal
/// (the actor keeps sampling under its current speed cap).
fn adopt_curriculum(envs: &mut VecEnv, update: &CurriculumUpdate, summary: &mut ActorSummary, actor_id: &str) {
    let state = VelocityCurriculumState {
        level: update.level as usize,
        episodes_at_level: update.episodes_at_level,
        score_average: update.score_average,
    };
    match envs.adopt_curriculum(state) {
        Ok(()) => summary.curriculum_updates += 1,
        Err(e) => {
            summary.rejected_curriculum += 1;
            eprintln!("actor {actor_id}: refusing curriculum level {} from the learner: {e}", update.level);
        }
    }
}

fn tensor(data: &[f32], rows: usize, cols: usize) -> Tensor {
    Tensor::from_slice(data).reshape([rows as i64, cols as i64])
}

/// Runs the actor loop until `stop` is set. Returns what it did.
pub fn run_actor(
    bus: &Bus,
    actor_id: &str,
    env_cfg: &EnvConfig,
    cfg: &ActorConfig,
    model_cfg: &BackboneConfig,
    stop: &AtomicBool,
) -> Result<ActorSummary, ActorError> {
    cfg.validate()?;
    lpnav_proto::keys::segment("actor id", actor_id)?;
    lpnav_model::runtime::set_threads(cfg.torch_threads)?;
    let keys = bus.keys().clone();
    let base = scene::load_training_model(env_cfg.obstacle_pool, &scene::default_cache_dir())?;
    let mut envs = VecEnv::new(&base, env_cfg, cfg.num_envs)?;
    let (n, od, cd) = (envs.len(), envs.obs_dim, envs.critic_dim);
    let _alive = bus.declare_alive(lpnav_proto::keys::AliveRole::PpoActor, actor_id)?;
    let hello = bus.publisher::<ActorHello>(&keys.hello(actor_id))?;
    hello.send(&ActorHello {
        actor_id: actor_id.into(),
        host: std::env::var("HOSTNAME").unwrap_or_else(|_| "localhost".into()),
        pid: std::process::id(),
        num_envs: n as u32,
        obs_layout: model_cfg.obs_layout.clone(),
        config_toml: toml_of(env_cfg, cfg),
    })?;
    let weights_sub = bus.subscribe::<WeightsUpdate>(&keys.weights(&cfg.policy))?;
    let curriculum_sub = bus.subscribe::<CurriculumUpdate>(&keys.curriculum(&cfg.policy))?;
    let traj = bus.publisher::<TrajectoryChunk>(&keys.traj(actor_id))?;
    let stats = bus.publisher::<EpisodeStats>(&keys.stats(actor_id))?;
    let telemetry = bus.publisher::<Telemetry>(&keys.telemetry(actor_id))?;

    let mut policy = BackboneActorCritic::new(model_cfg.clone(), Device::Cpu)?;
    let mut summary = ActorSummary::default();
    // Late joiner: ask for the current weights, then follow the broadcast.
    let deadline = Instant::now() + Duration::from_secs_f32(cfg.weights_timeout_s);
    let first = loop {
        if let Some(w) = bus.fetch_latest::<WeightsUpdate>(&keys.weights(&cfg.policy), Duration::from_millis(500))? {
            break w.message;
        }
        if let Some(w) = weights_sub.try_recv()? {
            break w.message;
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(summary);
        }
        if Instant::now() > deadline {
            return Err(ActorError::NoWeights { policy: cfg.policy.clone(), seconds: cfg.weights_timeout_s });
        }
    };
    // Which part the newest weights carried: with the policy only, this
    // actor's critic is its initialisation, so it does not run it.
    let (version, mut weights_part) = policy.load_weights_update_part(&first)?;
    summary.weights_version = version;
    summary.learner_epoch = first.learner_epoch;
    // The learner owns the curriculum (one level for every env of the run):
    // take its current state now, then follow its broadcasts.
    if let Some(c) = bus.fetch_latest::<CurriculumUpdate>(&keys.curriculum(&cfg.policy), Duration::from_millis(500))? {
        adopt_curriculum(&mut envs, &c.message, &mut summary, actor_id);
    }

    let dims = lpnav_model::PolicyDims { obs: od, critic_obs: cd, action: 29 };
    let (mut rewards, mut dones, mut timeouts, mut timeout_critic) =
        (vec![0f32; n], vec![0f32; n], vec![0f32; n], vec![]);
    let mut finished: Vec<EpisodeSummary> = vec![];
    let mut step: u64 = 0;
    // Which of this actor's chunks the adopted weights reflect, and the
    // first chunk the on-policy wait counts (see `chunk_to_wait_for`).
    let mut taken = first.chunk_taken(actor_id);
    let mut first_counted = traj.next_seq();
    while !stop.load(Ordering::Relaxed) {
        // Newest weights first: drain the queue, keep the last valid one.
        // In on-policy mode, block until the learner has taken the chunk
        // `policy_lag` back.
        let required = chunk_to_wait_for(traj.next_seq(), first_counted, cfg.policy_lag).filter(|_| cfg.wait_for_weights);
        let wait_until = required.map(|_| Instant::now() + Duration::from_secs_f32(cfg.weights_wait_s));
        let behind = |taken: Option<u64>| misses(required, taken);
        let mut followed_new_learner = false;
        let refetch_every = Duration::from_secs_f32(cfg.weights_refetch_s);
        let mut next_fetch = Instant::now() + refetch_every;
        let mut fetched_on_timeout = false;
        loop {
            let next = match wait_until {
                Some(deadline) if behind(taken) => {
                    let left = deadline.saturating_duration_since(Instant::now());
                    if stop.load(Ordering::Relaxed) || (left.is_zero() && fetched_on_timeout) {
                        break;
                    }
                    // Ask the learner when the wait is long, and once more
                    // when it times out: the broadcast may have been dropped,
                    // or a resumed learner's first one missed while its
                    // routes were forming (the actor would then go on with
                    // the old learner's weights, whose chunks it refuses).
                    if Instant::now() >= next_fetch || left.is_zero() {
                        fetched_on_timeout |= left.is_zero();
                        next_fetch = Instant::now() + refetch_every;
                        let fetched = bus.fetch_latest::<WeightsUpdate>(&keys.weights(&cfg.policy), Duration::from_millis(500))?;
                        let newer = |w: &&lpnav_proto::envelope::Envelope<WeightsUpdate>| {
                            w.message.learner_epoch > summary.learner_epoch
                                || (w.message.learner_epoch == summary.learner_epoch
                                    && w.message.version > summary.weights_version)
                        };
                        match fetched.as_ref().filter(newer) {
                            Some(_) => {
                                summary.weights_refetched += 1;
                                // Whatever dropped the weights may have dropped a curriculum step too.
                                if let Some(c) = bus
                                    .fetch_latest::<CurriculumUpdate>(&keys.curriculum(&cfg.policy), Duration::from_millis(500))?
                                {
                                    adopt_curriculum(&mut envs, &c.message, &mut summary, actor_id);
                                }
                                fetched
                            }
                            None => None,
                        }
                    } else {
                        let until_fetch = next_fetch.saturating_duration_since(Instant::now());
                        weights_sub.recv_timeout(left.min(until_fetch).min(Duration::from_millis(100)))?
                    }
                }
                _ => weights_sub.try_recv()?,
            };
            let Some(w) = next else {
                if wait_until.is_some() && behind(taken) {
                    continue;
                }
                break;
            };
            // Versions count within one learner epoch: a newer epoch is a
            // new learner (its versions may be lower), an older one a
            // replaced learner still broadcasting.
            let new_learner = w.message.learner_epoch > summary.learner_epoch;
            if w.message.learner_epoch < summary.learner_epoch
                || (!new_learner && w.message.version <= summary.weights_version)
            {
                summary.stale_weights += 1;
                continue;
            }
            match policy.load_weights_update_part(&w.message) {
                Ok((v, part)) => {
                    summary.weights_version = v;
                    taken = w.message.chunk_taken(actor_id);
                    weights_part = part;
                    summary.weights_updates += 1;
                    if new_learner {
                        summary.learner_epoch = w.message.learner_epoch;
                        summary.learner_restarts += 1;
                        eprintln!(
                            "actor {actor_id}: a new learner (epoch {}) at v{v}: following it",
                            summary.learner_epoch
                        );
                        // It took none of the chunks sent so far: waiting
                        // for one would wait out the timeout.
                        first_counted = traj.next_seq();
                        followed_new_learner = true;
                        break;
                    }
                }
                Err(e) => {
                    summary.rejected_weights += 1;
                    eprintln!("actor {actor_id}: refusing weights v{}: {e}", w.message.version);
                }
            }
        }
        if stop.load(Ordering::Relaxed) {
            break;
        }
        while let Some(c) = curriculum_sub.try_recv()? {
            adopt_curriculum(&mut envs, &c.message, &mut summary, actor_id);
        }
        if !followed_new_learner && behind(taken) {
            // The wait timed out (the chunk was lost, or the learner is
            // slow): count afresh from the next chunk.
            first_counted = traj.next_seq();
        }
        let version = summary.weights_version;
        // The critic row starts with the actor observation: send it once.
        let mut recorder = ChunkRecorder::new(actor_id, version, n, cfg.steps_per_chunk, dims)
            .with_critic_shared_prefix(od.min(cd))?
            .with_learner_epoch(summary.learner_epoch);
        for _ in 0..cfg.steps_per_chunk {
            let t0 = Instant::now();
            let obs = envs.obs.clone();
            let critic = envs.critic_obs.clone();
            let act = match weights_part {
                WeightsPart::Full => policy.act(&tensor(&obs, n, od), &tensor(&critic, n, cd)),
                WeightsPart::Policy => policy.act_policy(&tensor(&obs, n, od)),
            };
            envs.step(&to_vec(&act.action)?)?;
            timeout_critic.clear();
            for i in 0..n {
                rewards[i] = envs.rewards[i];
                dones[i] = envs.dones[i] as u8 as f32;
                timeouts[i] = envs.timeouts[i] as u8 as f32;
                if envs.timeouts[i] {
                    timeout_critic.extend_from_slice(&envs.envs[i].terminal_critic_obs);
                }
            }
            let outcome = StepOutcome {
                rewards: &rewards,
                dones: &dones,
                timeouts: &timeouts,
                timeout_critic_obs: &timeout_critic,
            };
            recorder.record(&obs, &critic, &act, &outcome)?;
            for (_, f) in envs.finished.drain(..) {
                finished.push(f.summary);
            }
            step += 1;
            if cfg.telemetry_every > 0 && step % cfg.telemetry_every == 0 {
                let us = t0.elapsed().as_secs_f32() * 1e6;
                telemetry.send(&envs.envs[0].telemetry(step, version, 0, us))?;
            }
        }
        let chunk = recorder.finish(&to_vec(&policy.action_std())?, &envs.critic_obs)?;
        traj.send(&chunk)?;
        summary.chunks += 1;
        summary.env_steps += (n * cfg.steps_per_chunk) as u64;
        summary.episodes += finished.len() as u64;
        stats.send(&EpisodeStats {
            actor_id: actor_id.into(),
            policy_version: version,
            env_steps: summary.env_steps,
            episodes: std::mem::take(&mut finished),
            curriculum: vec![
                ("v_max".into(), envs.curriculum.v_max()),
                ("level".into(), envs.curriculum.level() as f32),
            ],
        })?;
    }
    summary.curriculum_v_max = envs.curriculum.v_max();
    summary.weights_stream = weights_sub.stats();
    Ok(summary)
}

fn toml_of(env: &EnvConfig, actor: &ActorConfig) -> String {
    #[derive(Serialize)]
    struct Resolved<'a> {
        env: &'a EnvConfig,
        actor: &'a ActorConfig,
    }
    toml::to_string(&Resolved { env, actor }).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::{chunk_to_wait_for, misses, ActorConfig, ActorError};

    #[test]
    fn bad_actor_settings_are_refused_by_name() {
        let cases: [(&str, fn(&mut ActorConfig)); 8] = [
            ("weights_timeout_s", |c| c.weights_timeout_s = f32::NAN),
            ("weights_wait_s", |c| c.weights_wait_s = -1.0),
            ("weights_refetch_s", |c| c.weights_refetch_s = 0.0),
            ("weights_wait_s", |c| c.weights_wait_s = 1e30),
            ("torch_threads", |c| c.torch_threads = 0),
            ("num_envs", |c| c.num_envs = 70_000),
            ("steps_per_chunk", |c| c.steps_per_chunk = 0),
            ("policy", |c| c.policy = "a/b".into()),
        ];
        for (field, spoil) in cases {
            let mut cfg = ActorConfig::default();
            spoil(&mut cfg);
            match cfg.validate() {
                Err(ActorError::Config { field: named, reason }) => assert_eq!(named, field, "{reason}"),
                other => panic!("{field}: expected a refusal naming it, got {other:?}"),
            }
        }
        assert!(ActorConfig::default().validate().is_ok());
    }

    #[test]
    fn on_policy_waits_for_the_last_chunk_and_lag_one_for_the_one_before() {
        // Lag 0: nothing to wait for before the first chunk, then the chunk just sent.
        assert_eq!(chunk_to_wait_for(0, 0, 0), None);
        assert_eq!(chunk_to_wait_for(1, 0, 0), Some(0));
        assert_eq!(chunk_to_wait_for(2, 0, 0), Some(1));
        // Lag 1: the second chunk starts at once (overlap); the third waits
        // for the first to be taken, the fourth for the second.
        assert_eq!(chunk_to_wait_for(1, 0, 1), None);
        assert_eq!(chunk_to_wait_for(2, 0, 1), Some(0));
        assert_eq!(chunk_to_wait_for(3, 0, 1), Some(1));
        assert_eq!(chunk_to_wait_for(2, 0, u64::MAX), None);
        assert_eq!(chunk_to_wait_for(u64::MAX, 0, 0), Some(u64::MAX - 1));
    }

    #[test]
    fn chunks_sent_before_a_new_learner_or_a_timed_out_wait_are_not_waited_for() {
        // Counting restarted at seq 7: chunks 0..7 went to a learner that is gone.
        assert_eq!(chunk_to_wait_for(7, 7, 0), None);
        assert_eq!(chunk_to_wait_for(8, 7, 0), Some(7));
        assert_eq!(chunk_to_wait_for(8, 7, 1), None);
        assert_eq!(chunk_to_wait_for(9, 7, 1), Some(7));
    }

    #[test]
    fn weights_miss_a_chunk_until_their_receipt_reaches_it() {
        assert!(!misses(None, None));
        assert!(misses(Some(3), None));
        assert!(misses(Some(3), Some(2)));
        assert!(!misses(Some(3), Some(3)));
        // A later chunk taken means this one was lost or dropped: no wait.
        assert!(!misses(Some(3), Some(9)));
    }
}
