use crate::curves::{ScalarLog, ScalarRow};
use crate::rundir::RunDir;
use crate::live::LiveActors;
use indicatif::{ProgressBar, ProgressStyle};
use lpnav_bus::{AliveEvent, Bus, BusError};
use lpnav_proto::keys::AliveRole;
use lpnav_model::{BackboneActorCritic, BackboneConfig, NamedState};
use lpnav_ppo::{Ppo, PpoConfig, UpdateStats};
use lpnav_nav::command::{VelocityCurriculum, VelocityCurriculumConfig, VelocityCurriculumState};
use lpnav_proto::messages::{ChunkReceipt, CurriculumUpdate, EpisodeStats, TrajectoryChunk, WeightsUpdate};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tch::Device;

/// Settings of the learner process (PPO's own are in [`PpoConfig`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LearnerConfig {
    /// Chunks per update; 0 = one chunk from every live actor.
    pub chunks_per_update: usize,
    /// Longest wait for a full batch, s; then train on what arrived (at
    /// least `min_chunks`). Keeps the learner going when an actor leaves.
    pub batch_timeout_s: f32,
    /// Fewest chunks an update runs on.
    pub min_chunks: usize,
    /// Drop chunks whose behaviour policy is more than this many versions
    /// old (PPO's ratio corrects small lags; large ones only add noise).
    pub max_policy_lag: u64,
    /// Stop after this many iterations (0 = until stopped).
    pub iterations: u64,
    /// Write a checkpoint every N iterations (and always at the end).
    pub checkpoint_every: u64,
    /// libtorch threads; 0 = automatic ([`auto_learner_threads`]). A 2-thread
    /// update slowed 5x here when another process held one of the two
    /// cores, so free-running actors on the learner's machine get theirs.
    pub torch_threads: usize,
    /// `cpu` or `cuda` (`cuda:N`).
    pub device: String,
    /// Seed of the network initialisation.
    pub seed: u64,
    /// Name of the policy the weights are broadcast as.
    pub policy: String,
    /// Broadcast the critic too. Off: actors get the policy only (half the
    /// bytes; the learner recomputes every value with its own critic, so
    /// the actors' values would only be diagnostics) and skip the critic's
    /// forward pass. On: chunks carry the actors' behaviour values.
    pub broadcast_critic: bool,
    /// Redraw `curves.png` every N iterations.
    pub plot_every: u64,
    /// Show a progress bar (off in tests and when stderr is not a terminal).
    pub progress: bool,
    /// Most trajectory-chunk payload queued on arrival, MiB, before the
    /// actors' sends are held back (one flat_g1 chunk is ~5.6 MB, so a
    /// slot count would bound nothing).
    pub traj_queue_mib: usize,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self {
            chunks_per_update: 0,
            batch_timeout_s: 30.0,
            min_chunks: 1,
            max_policy_lag: 4,
            iterations: 0,
            checkpoint_every: 25,
            torch_threads: 0,
            device: "cpu".into(),
            seed: 0,
            policy: "backbone".into(),
            broadcast_critic: false,
            plot_every: 5,
            progress: true,
            traj_queue_mib: 256,
        }
    }
}

impl LearnerConfig {
    /// Refuses settings the learner cannot run with, naming the field.
    pub fn validate(&self) -> Result<(), LearnerError> {
        let bad = |field: &'static str, reason: String| Err(LearnerError::Config { field, reason });
        if !(self.batch_timeout_s.is_finite() && self.batch_timeout_s > 0.0) {
            return bad("batch_timeout_s", format!("{} s: must be a positive, finite number of seconds", self.batch_timeout_s));
        }
        if self.batch_timeout_s > MAX_TIMEOUT_S {
            return bad("batch_timeout_s", format!("{} s: more than a day ({MAX_TIMEOUT_S} s)", self.batch_timeout_s));
        }
        if self.min_chunks == 0 {
            return bad("min_chunks", "0: an update needs at least one chunk".into());
        }
        if self.traj_queue_mib == 0 || self.traj_queue_mib > 1 << 20 {
            return bad("traj_queue_mib", format!("{}: must lie in 1..=1048576 MiB", self.traj_queue_mib));
        }
        if let Err(e) = lpnav_proto::keys::segment("policy", &self.policy) {
            return bad("policy", e.to_string());
        }
        let device_ok = self.device == "cpu"
            || self.device == "cuda"
            || self.device.strip_prefix("cuda:").is_some_and(|n| n.parse::<usize>().is_ok());
        if !device_ok {
            return bad("device", format!("`{}`: expected `cpu`, `cuda` or `cuda:N`", self.device));
        }
        Ok(())
    }
}

/// Longest timeout any config accepts, s: past it `Duration` arithmetic
/// gains nothing and a typo (1e30) would mean "never".
pub const MAX_TIMEOUT_S: f32 = 86_400.0;

/// This learner instance's epoch: its start time, ns since the Unix epoch
/// (persisted nowhere). A learner resumed from an older checkpoint gets a
/// larger one, which is how actors and latest-value queries tell it from
/// its predecessor although its versions are lower.
pub fn new_learner_epoch() -> u64 {
    lpnav_proto::envelope::now_ns().max(1)
}

/// Why the learner dropped a chunk on arrival (each alone: the chunks
/// beside it still train).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChunkRefusal {
    #[error("made with weights of learner epoch {chunk} (v{version}); this learner is epoch {ours}: a predecessor's policy, lag unknown")]
    ForeignEpoch { chunk: u64, ours: u64, version: u64 },
    #[error("claims weights v{version} of this learner's epoch, which has only reached v{ours}")]
    FutureVersion { version: u64, ours: u64 },
    #[error("{0}")]
    Misfit(String),
}

/// Chunks dropped on arrival, by cause.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RefusedChunks {
    /// Made with another learner epoch's weights (a learner restarted
    /// under long-lived actors).
    pub foreign_epoch: u64,
    /// Claiming a version this learner has not reached.
    pub future_version: u64,
    /// Not fitting the model or the run (widths, chunk length, no envs).
    pub misfit: u64,
}

impl RefusedChunks {
    pub fn total(&self) -> u64 {
        self.foreign_epoch + self.future_version + self.misfit
    }
    /// Counts `r`; true when it is the first of its cause (log it).
    fn count(&mut self, r: &ChunkRefusal) -> bool {
        let n = match r {
            ChunkRefusal::ForeignEpoch { .. } => &mut self.foreign_epoch,
            ChunkRefusal::FutureVersion { .. } => &mut self.future_version,
            ChunkRefusal::Misfit(_) => &mut self.misfit,
        };
        *n += 1;
        *n == 1
    }
}

/// The checks a chunk passes on arrival, before it may join a batch: this
/// learner's epoch, a version it has reached, and the model's widths and
/// chunk length (what PPO's batch check would otherwise refuse for the
/// whole batch). Shapes and values were checked when it was decoded.
pub fn check_arrival(
    chunk: &TrajectoryChunk,
    epoch: u64,
    version: u64,
    dims: lpnav_model::PolicyDims,
    steps_per_env: usize,
) -> Result<(), ChunkRefusal> {
    if chunk.learner_epoch != epoch {
        return Err(ChunkRefusal::ForeignEpoch { chunk: chunk.learner_epoch, ours: epoch, version: chunk.policy_version });
    }
    if chunk.policy_version > version {
        return Err(ChunkRefusal::FutureVersion { version: chunk.policy_version, ours: version });
    }
    let (o, c, a) = chunk.dims();
    for (what, expected, found) in [
        ("num_steps (vs steps_per_env)", steps_per_env, chunk.num_steps as usize),
        ("obs width", dims.obs, o),
        ("critic_obs width", dims.critic_obs, c),
        ("action width", dims.action, a),
    ] {
        if expected != found {
            return Err(ChunkRefusal::Misfit(format!("{what}: expected {expected}, found {found}")));
        }
    }
    if chunk.num_envs == 0 {
        return Err(ChunkRefusal::Misfit("num_envs: 0 envs".into()));
    }
    Ok(())
}

/// What the learner broadcasts: the policy (or everything with
/// `broadcast_critic`) of `ppo`'s current version, with the receipts of the
/// chunks taken so far (what on-policy actors wait on).
fn broadcast_weights(
    ppo: &Ppo<BackboneActorCritic>,
    cfg: &LearnerConfig,
    epoch: u64,
    chunks_taken: &BTreeMap<String, u64>,
) -> Result<WeightsUpdate, lpnav_model::ModelError> {
    let update = if cfg.broadcast_critic {
        ppo.model().to_weights_update(&cfg.policy, ppo.version())
    } else {
        ppo.model().to_policy_update(&cfg.policy, ppo.version())
    };
    let receipts = chunks_taken.iter().map(|(actor_id, &seq)| ChunkReceipt { actor_id: actor_id.clone(), seq }).collect();
    update.map(|u| u.with_epoch(epoch).with_chunks_taken(receipts))
}

#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    #[error("learner config `[learner] {field}` = {reason}")]
    Config { field: &'static str, reason: String },
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    #[error("model: {0}")]
    Model(#[from] lpnav_model::ModelError),
    #[error("ppo: {0}")]
    Ppo(#[from] lpnav_ppo::PpoError),
    #[error("writing {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("device `{0}` is not available (built without CUDA, or no GPU); use `cpu`")]
    Device(String),
    #[error("--resume: no checkpoint in {0}")]
    NothingToResume(String),
    #[error("curriculum state in checkpoint {path}: {reason}")]
    CurriculumState { path: String, reason: String },
    #[error("curriculum config: {0}")]
    CurriculumConfig(#[from] lpnav_nav::ConfigError),
}

/// User + system CPU time of this process so far, s (NaN where the OS
/// does not say).
fn process_cpu_seconds() -> f64 {
    let mut usage = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: getrusage writes one rusage into the pointer it is given.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, usage.as_mut_ptr()) };
    if rc != 0 {
        return f64::NAN;
    }
    // SAFETY: initialised by the successful call above.
    let u = unsafe { usage.assume_init() };
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    secs(u.ru_utime) + secs(u.ru_stime)
}

/// Checkpoint metadata key of the learner's curriculum state (JSON).
pub const META_CURRICULUM: &str = "lpnav.curriculum";

/// The curriculum as the learner broadcasts it.
fn curriculum_update(curriculum: &VelocityCurriculum, learner_version: u64, learner_epoch: u64) -> CurriculumUpdate {
    let s = curriculum.state();
    CurriculumUpdate {
        learner_version,
        learner_epoch,
        level: s.level as u32,
        v_max_mps: curriculum.v_max(),
        episodes_at_level: s.episodes_at_level,
        score_average: s.score_average,
    }
}

/// Restores the curriculum saved in a checkpoint's metadata; a checkpoint
/// from before curricula were saved starts the curriculum afresh (said on
/// stderr), a corrupt or out-of-range state is an error naming the file.
fn restore_curriculum(
    cfg: &VelocityCurriculumConfig,
    metadata: &BTreeMap<String, String>,
    path: &std::path::Path,
) -> Result<VelocityCurriculum, LearnerError> {
    let bad = |reason: String| LearnerError::CurriculumState { path: path.display().to_string(), reason };
    let Some(json) = metadata.get(META_CURRICULUM) else {
        eprintln!("learner: {} holds no curriculum state; the curriculum starts at level 0", path.display());
        return Ok(VelocityCurriculum::new(cfg.clone())?);
    };
    let state: VelocityCurriculumState = serde_json::from_str(json).map_err(|e| bad(format!("`{json}`: {e}")))?;
    VelocityCurriculum::from_state(cfg.clone(), state).map_err(|e| bad(e.to_string()))
}

/// The learner's libtorch threads when the config says 0 (automatic).
/// On-policy actors (`wait_for_weights`) sit idle while the learner updates,
/// so the update may take every core (measured on 2 cores: +27% end-to-end
/// env-steps/s with one actor, +45% with two); free-running actors on the
/// same machine keep one core each.
pub fn auto_learner_threads(cores: usize, actors_on_this_machine: usize, actors_wait_for_weights: bool) -> usize {
    if actors_wait_for_weights {
        cores.max(1)
    } else {
        cores.saturating_sub(actors_on_this_machine).max(1)
    }
}

/// Cores of this machine (1 if unknown).
pub fn machine_cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// Policy lag (learner version minus behaviour version) of every sample trained on.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LagHistogram {
    /// Samples by lag.
    pub counts: BTreeMap<u64, u64>,
    /// Chunks dropped for exceeding `max_policy_lag`.
    pub dropped_chunks: u64,
    /// Samples in those chunks.
    pub dropped_samples: u64,
}

impl LagHistogram {
    pub fn mean(&self) -> f64 {
        let n: u64 = self.counts.values().sum();
        if n == 0 {
            return 0.0;
        }
        self.counts.iter().map(|(l, c)| (*l * *c) as f64).sum::<f64>() / n as f64
    }
    pub fn render(&self) -> String {
        let total: u64 = self.counts.values().sum::<u64>().max(1);
        let mut s = String::new();
        for (lag, count) in &self.counts {
            let share = *count as f64 / total as f64;
            s.push_str(&format!("  lag {lag:>2}: {:>9} samples {:>5.1}% {}\n", count, 100.0 * share, "#".repeat((share * 40.0) as usize)));
        }
        s.push_str(&format!("  dropped: {} chunks ({} samples)\n", self.dropped_chunks, self.dropped_samples));
        s
    }
}

/// What the learner took from one actor (a slow or lossy link shows here).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ActorIntake {
    /// Chunks trained on.
    pub chunks: u64,
    /// Env steps in them.
    pub samples: u64,
    /// Sum of lag x samples, for the mean.
    pub lag_samples: u64,
    /// Chunks dropped for exceeding `max_policy_lag`.
    pub dropped_chunks: u64,
}

impl ActorIntake {
    /// Mean policy lag of this actor's samples.
    pub fn mean_lag(&self) -> f64 {
        if self.samples == 0 {
            0.0
        } else {
            self.lag_samples as f64 / self.samples as f64
        }
    }
}

/// What a learner run did.
#[derive(Debug, Clone, Default)]
pub struct LearnerSummary {
    pub first_iteration: u64,
    pub iterations: u64,
    pub env_steps: u64,
    pub episodes: u64,
    pub lag: LagHistogram,
    pub last_stats: Option<UpdateStats>,
    pub actors_seen: BTreeSet<String>,
    /// This learner's epoch (stamped on its weights and curriculum).
    pub epoch: u64,
    /// Chunks dropped on arrival, by cause (see [`check_arrival`]).
    pub refused: RefusedChunks,
    /// Actors live (holding their liveliness token) at the end.
    pub actors_live: BTreeSet<String>,
    /// Times an actor id that had left joined again (a restarted actor).
    pub actor_restarts: u64,
    /// Per actor id: chunks, samples and lag trained on.
    pub by_actor: BTreeMap<String, ActorIntake>,
    /// The trajectory subscriber's counters: chunks lost in transit (gaps
    /// in a sender's sequence numbers, e.g. while the router was down) and
    /// undecodable messages skipped.
    pub traj_stream: lpnav_bus::SubscriberStats,
    pub wall_s: f64,
    pub final_checkpoint: Option<std::path::PathBuf>,
    /// The curriculum's state at the end (saved in the final checkpoint).
    pub curriculum: VelocityCurriculumState,
}

fn device_of(name: &str) -> Result<Device, LearnerError> {
    match name {
        "cpu" => Ok(Device::Cpu),
        "cuda" if tch::Cuda::is_available() => Ok(Device::Cuda(0)),
        n if n.starts_with("cuda:") && tch::Cuda::is_available() => {
            n[5..].parse().map(Device::Cuda).map_err(|_| LearnerError::Device(n.into()))
        }
        other => Err(LearnerError::Device(other.into())),
    }
}

/// Runs the learner until `stop` is set or `cfg.iterations` are done.
pub fn run_learner(
    bus: &Bus,
    dir: &RunDir,
    cfg: &LearnerConfig,
    ppo_cfg: &PpoConfig,
    model_cfg: &BackboneConfig,
    curriculum_cfg: &VelocityCurriculumConfig,
    mirror: Option<lpnav_ppo::Mirror>,
    resume: bool,
    stop: &AtomicBool,
) -> Result<LearnerSummary, LearnerError> {
    cfg.validate()?;
    // 0 unresolved: a learner with the machine to itself (`lpnav learner`);
    // `lpnav train` resolves it first, knowing the actors it starts beside.
    let threads = if cfg.torch_threads == 0 { auto_learner_threads(machine_cores(), 0, true) } else { cfg.torch_threads };
    lpnav_model::runtime::set_threads(threads)?;
    // Denormal ratios made a PPO update 3.4x slower here: flush them to zero.
    lpnav_model::runtime::enable_flush_to_zero();
    tch::manual_seed(cfg.seed as i64);
    let device = device_of(&cfg.device)?;
    let model = BackboneActorCritic::new(model_cfg.clone(), device)?;
    // The behaviour log-probabilities in a chunk were computed with the
    // normaliser the actor had. Folding the batch into the statistics before
    // the update would change every ratio before a single gradient step (KL
    // in the tens on the first batch), so the learner folds it in *after*
    // the update: the new statistics travel with the next weights.
    let normalize_after = ppo_cfg.update_normalizers;
    let mut ppo = Ppo::new(model, PpoConfig { update_normalizers: false, ..ppo_cfg.clone() })?;
    if let Some(m) = mirror {
        ppo.set_mirror(m)?;
    }
    ppo.check_ready()?;
    let mut summary = LearnerSummary::default();
    // One curriculum for the whole run, fed by every actor's episodes: its
    // promotion thresholds describe the population, not one actor's envs.
    let mut curriculum = VelocityCurriculum::new(curriculum_cfg.clone())?;
    if resume {
        let (_, path) = dir.latest_checkpoint().ok_or_else(|| LearnerError::NothingToResume(dir.root.display().to_string()))?;
        let metadata = ppo.load_checkpoint(&path)?;
        curriculum = restore_curriculum(curriculum_cfg, &metadata, &path)?;
    }
    let checkpoint = |ppo: &Ppo<BackboneActorCritic>, curriculum: &VelocityCurriculum| -> Result<(), LearnerError> {
        let path = dir.checkpoint(ppo.version());
        let state = serde_json::to_string(curriculum.state()).map_err(|e| LearnerError::CurriculumState {
            path: path.display().to_string(),
            reason: format!("not serialisable: {e}"),
        })?;
        let extra = BTreeMap::from([(META_CURRICULUM.to_string(), state)]);
        ppo.save_checkpoint_with(&path, &extra)?;
        Ok(())
    };
    summary.first_iteration = ppo.version();
    let epoch = new_learner_epoch();
    summary.epoch = epoch;
    eprintln!("learner: epoch {epoch}, starting at version {}", ppo.version());
    let io = |path: &std::path::Path| {
        let p = path.display().to_string();
        move |source| LearnerError::Io { path: p, source }
    };
    if resume {
        // Rows written after the checkpoint (a run stopped between
        // checkpoints) would repeat once training continues from it.
        let dropped = dir.truncate_scalars_after(ppo.version()).map_err(io(&dir.scalars()))?;
        if dropped > 0 {
            eprintln!("learner: dropped {dropped} scalars.csv rows past the checkpoint's iteration {}", ppo.version());
        }
    }
    let mut log = ScalarLog::open(&dir.scalars(), resume).map_err(io(&dir.scalars()))?;
    // A resumed run's curves go on: samples, wall and CPU seconds continue
    // from the last row kept instead of starting again at 0 (curves against
    // samples or CPU hours then span every session of a campaign).
    let finite_or_zero = |v: f64| if v.is_finite() { v } else { 0.0 };
    let (steps_before, wall_before, cpu_before) = log.rows.last().map_or((0.0, 0.0, 0.0), |r| {
        (finite_or_zero(r.env_steps), finite_or_zero(r.wall_s), finite_or_zero(r.learner_cpu_s))
    });

    let keys = bus.keys().clone();
    let weights = bus.latest_publisher::<WeightsUpdate>(&keys.weights(&cfg.policy))?;
    // Bounded by bytes: a slot count of multi-MB chunks bounds nothing.
    let chunks = bus.subscribe_bytes_bounded::<TrajectoryChunk>(&keys.traj_all(), cfg.traj_queue_mib << 20)?;
    let stats = bus.subscribe::<EpisodeStats>(&keys.stats_all())?;
    let alive = bus.watch_alive(&keys.alive_all(AliveRole::PpoActor))?;
    let mut live = LiveActors::default();
    for key in bus.alive_now(&keys.alive_all(AliveRole::PpoActor), Duration::from_millis(300))? {
        live.joined(&key);
    }
    let curriculum_pub = bus.latest_publisher::<CurriculumUpdate>(&keys.curriculum(&cfg.policy))?;
    curriculum_pub.send(&curriculum_update(&curriculum, ppo.version(), epoch))?;
    // Per actor, the seq of its newest chunk taken off the wire (see
    // `WeightsUpdate::chunks_taken`); only actors alive or in the batch.
    let mut chunks_taken: BTreeMap<String, u64> = BTreeMap::new();
    weights.send(&broadcast_weights(&ppo, cfg, epoch, &chunks_taken)?)?;

    let bar = if cfg.progress { ProgressBar::new(cfg.iterations) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template("{spinner} iter {pos}/{len} {elapsed_precise} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    bar.set_position(ppo.version());
    let started = Instant::now();
    let mut rewards: Vec<f32> = vec![];
    let mut lengths: Vec<f32> = vec![];
    let mut flat_lengths: Vec<f32> = vec![];
    let mut tracking: Vec<f32> = vec![];
    // All episodes, those on obstacle layouts, those on flat ground.
    let (mut ends, mut obstacle_ends, mut flat_ends) = (EpisodeEnds::default(), EpisodeEnds::default(), EpisodeEnds::default());
    let mut pending: Vec<TrajectoryChunk> = vec![];
    let mut env_steps_window = 0u64;
    let mut window_start = Instant::now();
    let mut last_checkpoint_version = ppo.version();

    'outer: while !stop.load(Ordering::Relaxed) && (cfg.iterations == 0 || ppo.version() < cfg.iterations) {
        // 1. Assemble a batch: K chunks, or one from each live actor.
        let deadline = Instant::now() + Duration::from_secs_f32(cfg.batch_timeout_s);
        let mut from: BTreeSet<String> = pending.iter().map(|c| c.actor_id.clone()).collect();
        loop {
            while let Some(ev) = alive.try_recv()? {
                match ev {
                    AliveEvent::Joined(key) => {
                        if let Some(id) = live.joined(&key) {
                            summary.actor_restarts += 1;
                            eprintln!("learner: actor {id} is back ({} restarts in all)", summary.actor_restarts);
                        }
                    }
                    AliveEvent::Left(key) => {
                        if let Some(id) = live.left(&key) {
                            eprintln!("learner: actor {id} left at iteration {}; {} live", ppo.version(), live.len());
                        }
                    }
                }
            }
            while let Some(s) = stats.try_recv()? {
                summary.actors_seen.insert(s.message.actor_id.clone());
                for e in &s.message.episodes {
                    rewards.push(e.total_reward);
                    lengths.push(e.length_steps as f32);
                    ends.count(e.end);
                    if e.family == lpnav_proto::layout::LayoutFamily::Flat {
                        flat_ends.count(e.end);
                        flat_lengths.push(e.length_steps as f32);
                    } else {
                        obstacle_ends.count(e.end);
                    }
                    if let Some((_, v)) = e.reward_terms.iter().find(|(n, _)| n == "track_goal_velocity") {
                        tracking.push(*v);
                    }
                    if curriculum.record_episode(e.tracking_score) {
                        eprintln!(
                            "learner: curriculum promoted to level {} (v_max {} m/s) at iteration {}",
                            curriculum.level(),
                            curriculum.v_max(),
                            ppo.version()
                        );
                    }
                }
                summary.episodes += s.message.episodes.len() as u64;
            }
            let target = if cfg.chunks_per_update > 0 { cfg.chunks_per_update } else { live.len().max(1) };
            let full = if cfg.chunks_per_update > 0 {
                pending.len() >= target
            } else {
                live.ids().all(|a| from.contains(a)) && !pending.is_empty()
            };
            if full || (Instant::now() > deadline && pending.len() >= cfg.min_chunks) {
                break;
            }
            if stop.load(Ordering::Relaxed) {
                break 'outer;
            }
            if let Some(c) = chunks.recv_timeout(Duration::from_millis(50))? {
                let (seq, c) = (c.header.seq, c.message);
                summary.actors_seen.insert(c.actor_id.clone());
                // Checked alone on arrival (as the distiller's intake does):
                // one bad chunk must not cost the batch it would have joined.
                let dims = lpnav_model::ActorCritic::dims(ppo.model());
                let fit = check_arrival(&c, epoch, ppo.version(), dims, ppo.config().steps_per_env);
                if let Err(refusal) = fit {
                    if summary.refused.count(&refusal) {
                        eprintln!(
                            "learner: dropping a chunk from {} ({} refused in all; further ones of this kind only counted): {refusal}",
                            c.actor_id,
                            summary.refused.total()
                        );
                    }
                    continue;
                }
                // Taken, whether trained on or dropped below: the actor
                // that waits for it must not wait out its timeout.
                chunks_taken.insert(c.actor_id.clone(), seq);
                let lag = ppo.version() - c.policy_version;
                let samples = u64::from(c.num_envs) * u64::from(c.num_steps);
                if lag > cfg.max_policy_lag {
                    summary.by_actor.entry(c.actor_id.clone()).or_default().dropped_chunks += 1;
                    summary.lag.dropped_chunks += 1;
                    summary.lag.dropped_samples += samples;
                    continue;
                }
                from.insert(c.actor_id.clone());
                pending.push(c);
            }
        }
        // Lost chunks are said when they are noticed (the next chunk of
        // that sender shows the gap), not only in the final summary.
        let traj_stream = chunks.stats();
        if traj_stream.missing > summary.traj_stream.missing {
            eprintln!(
                "learner: {} trajectory chunks lost in transit before iteration {} ({} in all)",
                traj_stream.missing - summary.traj_stream.missing,
                ppo.version() + 1,
                traj_stream.missing
            );
        }
        summary.traj_stream = traj_stream;
        // 2. PPO on it.
        let batch: Vec<TrajectoryChunk> = std::mem::take(&mut pending);
        for c in &batch {
            let lag = ppo.version().saturating_sub(c.policy_version);
            *summary.lag.counts.entry(lag).or_default() += (c.num_envs * c.num_steps) as u64;
            let n = (c.num_envs * c.num_steps) as u64;
            let intake = summary.by_actor.entry(c.actor_id.clone()).or_default();
            intake.chunks += 1;
            intake.samples += n;
            intake.lag_samples += lag * n;
            summary.env_steps += n;
            env_steps_window += n;
        }
        let (upd, assembled) = match ppo.train_on_chunks(&batch) {
            Ok(r) => r,
            Err(e) => {
                // A malformed batch (NaN, wrong shapes, wrong chunk length)
                // is refused and reported; the learner keeps running.
                eprintln!("learner: skipped a batch of {} chunks: {e}", batch.len());
                continue;
            }
        };
        if normalize_after {
            // The assembled batch already holds the raw observations (whole
            // critic rows) on the device: fold them in as they are.
            ppo.fold_into_normalizers(&assembled.obs, &assembled.critic_obs)?;
        }
        // Bounded by the actors there are (chunk senders that stopped
        // without a liveliness token leave no entry behind).
        chunks_taken.retain(|id, _| live.contains(id) || from.contains(id));
        weights.send(&broadcast_weights(&ppo, cfg, epoch, &chunks_taken)?)?;
        // Every iteration, promoted or not: small, and it keeps each actor's
        // view (and the late-joiner queryable) current.
        curriculum_pub.send(&curriculum_update(&curriculum, ppo.version(), epoch))?;
        summary.iterations += 1;
        // 3. Log.
        let mean = |v: &[f32]| if v.is_empty() { f64::NAN } else { v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64 };
        let rate = env_steps_window as f64 / window_start.elapsed().as_secs_f64().max(1e-9);
        log.push(ScalarRow {
            iteration: ppo.version() as f64,
            env_steps: steps_before + summary.env_steps as f64,
            wall_s: wall_before + started.elapsed().as_secs_f64(),
            env_steps_per_s: rate,
            mean_reward: mean(&rewards),
            mean_episode_length: mean(&lengths),
            policy_loss: upd.policy_loss,
            value_loss: upd.value_loss,
            entropy: upd.entropy,
            approx_kl: upd.approx_kl,
            clip_fraction: upd.clip_fraction,
            explained_variance: upd.explained_variance,
            learning_rate: upd.learning_rate,
            mean_policy_lag: summary.lag.mean(),
            dropped_chunks: summary.lag.dropped_chunks as f64,
            track_goal_velocity: mean(&tracking),
            curriculum_v_max: curriculum.v_max() as f64,
            actor_restarts: summary.actor_restarts as f64,
            kl_before_update: upd.kl_before_update,
            kl_after_first_epoch: upd.kl_after_epoch.first().copied().unwrap_or(f64::NAN),
            kl_after_last_epoch: upd.kl_after_epoch.last().copied().unwrap_or(f64::NAN),
            kl_schedule: upd.gaussian_kl,
            kl_update: upd.kl_update,
            kl_top_dim: upd.kl_top_dim as f64,
            kl_top_dim_share: upd.kl_top_dim_share,
            kl_mean_share: upd.kl_mean_share,
            advantage_mean: upd.advantage_mean,
            advantage_std: upd.advantage_std,
            value_mean: upd.value_mean,
            value_std: upd.value_std,
            return_std: upd.return_std,
            grad_norm: upd.grad_norm,
            learner_cpu_s: cpu_before + process_cpu_seconds(),
            learning_rate_step_mean: upd.learning_rate_mean,
            learning_rate_step_max: upd.learning_rate_max,
            mini_batch_steps: upd.mini_batch_steps as f64,
            episodes_finished: ends.total as f64,
            fall_share: ends.share(ends.falls),
            collision_share: ends.share(ends.collisions),
            goal_share: ends.share(ends.goals),
            obstacle_episodes_finished: obstacle_ends.total as f64,
            obstacle_fall_share: obstacle_ends.share(obstacle_ends.falls),
            obstacle_collision_share: obstacle_ends.share(obstacle_ends.collisions),
            obstacle_goal_share: obstacle_ends.share(obstacle_ends.goals),
            flat_mean_episode_length: mean(&flat_lengths),
            flat_fall_share: flat_ends.share(flat_ends.falls),
        })
        .map_err(io(&dir.scalars()))?;
        bar.set_position(ppo.version());
        bar.set_message(format!(
            "{:.0} steps/s  reward {:.2}  ep len {:.0}  lag {:.2}  kl {:.4}  actors {}",
            rate,
            mean(&rewards),
            mean(&lengths),
            summary.lag.mean(),
            upd.approx_kl,
            live.len()
        ));
        rewards.clear();
        lengths.clear();
        flat_lengths.clear();
        tracking.clear();
        (ends, obstacle_ends, flat_ends) = (EpisodeEnds::default(), EpisodeEnds::default(), EpisodeEnds::default());
        env_steps_window = 0;
        window_start = Instant::now();
        if cfg.plot_every > 0 && ppo.version() % cfg.plot_every == 0 {
            let _ = log.save_png(&dir.curves());
        }
        if cfg.checkpoint_every > 0 && ppo.version() % cfg.checkpoint_every == 0 {
            checkpoint(&ppo, &curriculum)?;
            last_checkpoint_version = ppo.version();
        }
        summary.last_stats = Some(upd);
    }
    // Final checkpoint (also on Ctrl-C).
    if ppo.version() != last_checkpoint_version || dir.latest_checkpoint().is_none() {
        checkpoint(&ppo, &curriculum)?;
    }
    summary.curriculum = curriculum.state().clone();
    summary.traj_stream = chunks.stats();
    // The file of this run's last version (written above or at an earlier
    // checkpoint of this run), not whatever is newest in the directory.
    summary.final_checkpoint = Some(dir.checkpoint(ppo.version())).filter(|p| p.is_file());
    summary.actors_live = live.ids().cloned().collect();
    let _ = log.save_png(&dir.curves());
    bar.finish_and_clear();
    summary.wall_s = started.elapsed().as_secs_f64();
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::auto_learner_threads;

    #[test]
    fn automatic_threads_leave_free_running_actors_their_cores() {
        assert_eq!(auto_learner_threads(2, 1, true), 2, "on-policy actors idle during the update");
        assert_eq!(auto_learner_threads(2, 1, false), 1);
        assert_eq!(auto_learner_threads(2, 2, false), 1, "never below one thread");
        assert_eq!(auto_learner_threads(16, 4, false), 12);
        assert_eq!(auto_learner_threads(0, 0, true), 1);
    }
}

/// How the episodes of one iteration ended.
#[derive(Debug, Default, Clone, Copy)]
struct EpisodeEnds {
    total: u64,
    falls: u64,
    collisions: u64,
    goals: u64,
}

impl EpisodeEnds {
    fn count(&mut self, end: lpnav_proto::messages::EpisodeEnd) {
        use lpnav_proto::messages::EpisodeEnd;
        self.total += 1;
        match end {
            EpisodeEnd::Fall => self.falls += 1,
            EpisodeEnd::HardCollision => self.collisions += 1,
            EpisodeEnd::GoalReached => self.goals += 1,
            EpisodeEnd::TimeOut | EpisodeEnd::Unfinished => {}
        }
    }

    /// `n` of the iteration's episodes; NaN when none finished.
    fn share(&self, n: u64) -> f64 {
        if self.total == 0 {
            f64::NAN
        } else {
            n as f64 / self.total as f64
        }
    }
}

#[cfg(test)]
mod episode_end_tests {
    use super::EpisodeEnds;
    use lpnav_proto::messages::EpisodeEnd;

    #[test]
    fn shares_count_each_end_and_are_unknown_without_episodes() {
        let mut ends = EpisodeEnds::default();
        assert!(ends.share(ends.falls).is_nan());
        for end in [EpisodeEnd::Fall, EpisodeEnd::Fall, EpisodeEnd::GoalReached, EpisodeEnd::TimeOut, EpisodeEnd::HardCollision] {
            ends.count(end);
        }
        assert_eq!(ends.total, 5);
        assert_eq!((ends.share(ends.falls), ends.share(ends.goals), ends.share(ends.collisions)), (0.4, 0.2, 0.2));
    }
}
