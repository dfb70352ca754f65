//! The sequence replay: demo chunks stored as continuous per-(sender, env)
//! streams, sampled as fixed-length windows with burn-in.
//!
//! A `DemoChunk` holds `T` steps of `N` envs. Successive chunks of one
//! sender continue each env's stream, so a window may span a chunk
//! boundary exactly as the GRU saw it at rollout time. A sender whose
//! stream is interrupted (lost messages, restart, another env count) gets
//! fresh streams via [`SequenceReplay::break_streams`]: a window never
//! joins two pieces of experience that were not consecutive.
//!
//! Every chunk is validated against the planner's o_lp width and the
//! variant's label width before anything is stored; a bad chunk is
//! refused with a [`ChunkError`] naming what was wrong and counted, and the
//! replay is left as it was. The capacity is in steps; the oldest steps (of
//! any stream) are dropped first.
//!
//! Sampling (see [`SequenceReplay::sample`]): a window covers
//! `burn_in + window` stored steps starting at a uniformly drawn point of a
//! stream, with a zero hidden state at its start. Loss is masked on the
//! burn-in steps, on unlabelled steps (`masks` = 0) and on the padding
//! used where a window runs past either end of a stream. Start points are
//! drawn so that every stored step falls in the loss part of equally many
//! candidate windows, including the first and the newest steps.
//!
//! ```
//! use lpnav_distill::replay::{synthetic_chunk, SequenceReplay};
//! use lpnav_model::PlannerVariant;
//! use rand::SeedableRng;
//!
//! let variant = PlannerVariant::Odometry;
//! let mut replay = SequenceReplay::new(variant, 201, 10_000);
//! let chunk = synthetic_chunk(variant, 201, 20, 3, 0);
//! assert_eq!(replay.push("actor-0", &chunk).unwrap(), 60);
//! assert_eq!(replay.push("actor-0", &synthetic_chunk(variant, 201, 20, 3, 1)).unwrap(), 60);
//! assert_eq!(replay.num_streams(), 3); // one stream per env, 40 steps each
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let batch = replay.sample(4, 8, 16, &mut rng);
//! assert_eq!(batch.obs.len(), 24 * 4 * 201); // [T = 8 + 16, B = 4, D]
//! ```
use crate::error::ChunkError;
use lpnav_model::PlannerVariant;
use lpnav_proto::messages::DemoChunk;
use lpnav_proto::F32Array;
use rand::Rng;
use std::collections::{BTreeMap, HashMap, VecDeque};
use tch::{Device, Kind, Tensor};

/// `dead-reckoning` / `odometry`, for messages.
pub fn variant_name(variant: PlannerVariant) -> &'static str {
    match variant {
        PlannerVariant::DeadReckoning => "dead-reckoning",
        PlannerVariant::Odometry => "odometry",
    }
}

/// Label columns the variant is trained on: 2 (dpsi*, v_x) or 1 (dpsi*).
pub fn label_dim(variant: PlannerVariant) -> usize {
    match variant {
        PlannerVariant::DeadReckoning => 2,
        PlannerVariant::Odometry => 1,
    }
}

fn label_columns(variant: PlannerVariant) -> &'static str {
    match variant {
        PlannerVariant::DeadReckoning => "dpsi*, v_x",
        PlannerVariant::Odometry => "dpsi*",
    }
}

fn other(variant: PlannerVariant) -> PlannerVariant {
    match variant {
        PlannerVariant::DeadReckoning => PlannerVariant::Odometry,
        PlannerVariant::Odometry => PlannerVariant::DeadReckoning,
    }
}

/// The policy name planner weights are broadcast as (`keys.weights(..)`).
pub fn policy_name(variant: PlannerVariant) -> &'static str {
    match variant {
        PlannerVariant::DeadReckoning => "planner-dr",
        PlannerVariant::Odometry => "planner-odom",
    }
}

/// What the replay has accepted, refused and dropped so far.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReplayStats {
    pub chunks_accepted: u64,
    pub chunks_rejected: u64,
    /// Refused chunks per [`ChunkError::class`].
    pub rejections: BTreeMap<&'static str, u64>,
    /// Steps stored over the replay's life.
    pub steps_added: u64,
    /// Steps of those with `masks` = 1.
    pub labelled_added: u64,
    /// Steps dropped to stay within the capacity.
    pub steps_dropped: u64,
}

/// One env's continuous experience. Steps live in flat vectors from
/// `head` on; dropping the oldest steps advances `head`, and the dead
/// prefix is compacted away once it is half the buffer (amortised O(1)).
#[derive(Debug)]
struct Stream {
    sender: String,
    env: usize,
    /// Still the stream that this (sender, env)'s next chunk continues.
    open: bool,
    head: usize,
    obs: Vec<f32>,
    labels: Vec<f32>,
    masks: Vec<f32>,
    starts: Vec<f32>,
}

impl Stream {
    fn len(&self) -> usize {
        self.masks.len() - self.head
    }

    fn drop_front(&mut self, steps: usize, obs_dim: usize, label_dim: usize) {
        self.head += steps;
        if self.head * 2 >= self.masks.len() {
            self.obs.drain(..self.head * obs_dim);
            self.labels.drain(..self.head * label_dim);
            self.masks.drain(..self.head);
            self.starts.drain(..self.head);
            self.head = 0;
        }
    }
}

/// A copy of one stream's stored steps (tests, diagnostics).
#[derive(Debug, Clone, PartialEq)]
pub struct StreamSteps {
    /// `[S, obs_dim]`, row-major.
    pub obs: Vec<f32>,
    /// `[S, label_dim]`.
    pub labels: Vec<f32>,
    pub masks: Vec<f32>,
    pub episode_starts: Vec<f32>,
}

impl StreamSteps {
    pub fn len(&self) -> usize {
        self.masks.len()
    }
    pub fn is_empty(&self) -> bool {
        self.masks.is_empty()
    }
}

/// A sampled batch in host memory, time-major: `[T, B, ..]`.
#[derive(Debug, Clone, PartialEq)]
pub struct HostBatch {
    /// Steps per window (`burn_in + window`).
    pub steps: usize,
    /// Windows.
    pub windows: usize,
    pub burn_in: usize,
    pub obs_dim: usize,
    pub label_dim: usize,
    /// `[T, B, obs_dim]`.
    pub obs: Vec<f32>,
    /// `[T, B, label_dim]`.
    pub labels: Vec<f32>,
    /// `[T, B]`: 1 where the step carries loss.
    pub loss_mask: Vec<f32>,
    /// `[T, B]`: 1 where the hidden state resets before the step.
    pub episode_starts: Vec<f32>,
}

impl HostBatch {
    /// Steps carrying loss.
    pub fn labelled(&self) -> usize {
        self.loss_mask.iter().filter(|&&m| m > 0.5).count()
    }

    /// The batch as tensors on `device`.
    pub fn to_tensors(&self, device: Device) -> WindowBatch {
        let (t, b) = (self.steps as i64, self.windows as i64);
        let f = |data: &[f32], shape: &[i64]| Tensor::from_slice(data).reshape(shape).to_device(device);
        WindowBatch {
            obs: f(&self.obs, &[t, b, self.obs_dim as i64]),
            labels: f(&self.labels, &[t, b, self.label_dim as i64]),
            loss_mask: f(&self.loss_mask, &[t, b]),
            episode_starts: f(&self.episode_starts, &[t, b]),
            burn_in: self.burn_in,
            labelled: self.labelled(),
        }
    }
}

/// A batch of windows as tensors, `T = burn_in + window` steps by `B` windows.
#[derive(Debug)]
pub struct WindowBatch {
    /// Raw o_lp `[T, B, D]` (the planner normalises internally).
    pub obs: Tensor,
    /// `[T, B, L]`: dpsi* (and v_x).
    pub labels: Tensor,
    /// `[T, B]`: 0 on burn-in, unlabelled and padded steps.
    pub loss_mask: Tensor,
    /// `[T, B]`: 1 where the GRU state resets before the step.
    pub episode_starts: Tensor,
    /// Leading steps that only warm the hidden state.
    pub burn_in: usize,
    /// Steps carrying loss.
    pub labelled: usize,
}

impl WindowBatch {
    /// Builds a batch from tensors (custom data, tests); shapes are checked
    /// by the consumer.
    pub fn from_tensors(obs: Tensor, labels: Tensor, loss_mask: Tensor, episode_starts: Tensor, burn_in: usize) -> Self {
        let labelled = tch::no_grad(|| loss_mask.gt(0.5).sum(Kind::Int64).int64_value(&[])) as usize;
        Self { obs, labels, loss_mask, episode_starts, burn_in, labelled }
    }
}

/// Demo sequences by (sender, env) stream, bounded in steps.
#[derive(Debug)]
pub struct SequenceReplay {
    variant: PlannerVariant,
    obs_dim: usize,
    label_dim: usize,
    capacity: usize,
    /// By id; ids only grow, so iteration order (and with it sampling) is
    /// deterministic and a dropped stream's id is never reused.
    streams: BTreeMap<u64, Stream>,
    next_id: u64,
    /// Open stream of each (sender, env).
    open: HashMap<(String, usize), u64>,
    /// Env count of each sender's open streams.
    sender_envs: HashMap<String, usize>,
    /// Insertion order: (stream, steps), oldest first.
    fifo: VecDeque<(u64, usize)>,
    len: usize,
    stats: ReplayStats,
}

impl SequenceReplay {
    /// An empty replay for `variant` observations of width `obs_dim`,
    /// holding at most `capacity` steps.
    pub fn new(variant: PlannerVariant, obs_dim: usize, capacity: usize) -> Self {
        Self {
            variant,
            obs_dim,
            label_dim: label_dim(variant),
            capacity,
            streams: BTreeMap::new(),
            next_id: 0,
            open: HashMap::new(),
            sender_envs: HashMap::new(),
            fifo: VecDeque::new(),
            len: 0,
            stats: ReplayStats::default(),
        }
    }

    pub fn variant(&self) -> PlannerVariant {
        self.variant
    }
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    pub fn label_dim(&self) -> usize {
        self.label_dim
    }
    pub fn capacity(&self) -> usize {
        self.capacity
    }
    /// Stored steps.
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Streams holding at least one step.
    pub fn num_streams(&self) -> usize {
        self.streams.values().filter(|s| s.len() > 0).count()
    }
    pub fn stats(&self) -> &ReplayStats {
        &self.stats
    }

    /// Checks a chunk without storing it.
    pub fn validate(&self, chunk: &DemoChunk) -> Result<(), ChunkError> {
        let (t, n) = (chunk.num_steps, chunk.num_envs);
        let three_d = |field: &'static str, a: &F32Array, width: String| {
            if a.shape.len() != 3 || a.shape[0] != t || a.shape[1] != n {
                return Err(ChunkError::Shape { field, expected: format!("[{t}, {n}, {width}]"), found: a.shape.clone() });
            }
            Ok(())
        };
        three_d("obs", &chunk.obs, self.obs_dim.to_string())?;
        three_d("labels", &chunk.labels, self.label_dim.to_string())?;
        let flags = [("masks", &chunk.masks), ("episode_starts", &chunk.episode_starts), ("student_drove", &chunk.student_drove)];
        for (field, a) in flags {
            if a.shape != [t, n] {
                return Err(ChunkError::Shape { field, expected: format!("[{t}, {n}]"), found: a.shape.clone() });
            }
        }
        let arrays = [("obs", &chunk.obs), ("labels", &chunk.labels)].into_iter().chain(flags);
        for (field, a) in arrays.clone() {
            if a.numel() != a.data.len() {
                return Err(ChunkError::DataLength { field, shape: a.shape.clone(), expected: a.numel(), found: a.data.len() });
            }
        }
        let (obs_w, label_w) = (chunk.obs.shape[2] as usize, chunk.labels.shape[2] as usize);
        if obs_w != self.obs_dim || label_w != self.label_dim {
            let other = other(self.variant);
            if label_w == label_dim(other) && obs_w != self.obs_dim {
                return Err(ChunkError::VariantMismatch {
                    expected: variant_name(self.variant),
                    found: variant_name(other),
                    obs_dim: obs_w,
                    label_dim: label_w,
                    expected_obs_dim: self.obs_dim,
                    expected_label_dim: self.label_dim,
                });
            }
            if obs_w != self.obs_dim {
                return Err(ChunkError::ObsDim { expected: self.obs_dim, found: obs_w, variant: variant_name(self.variant) });
            }
            return Err(ChunkError::LabelWidth {
                expected: self.label_dim,
                found: label_w,
                variant: variant_name(self.variant),
                columns: label_columns(self.variant),
            });
        }
        for (field, a) in arrays {
            let width = if a.shape.len() == 3 { a.shape[2] as usize } else { 1 };
            if let Some((i, &value)) = a.data.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                let row = i / width.max(1);
                return Err(ChunkError::NonFinite { field, step: row / n as usize, env: row % n as usize, value });
            }
        }
        for (field, a) in flags {
            if let Some((i, &value)) = a.data.iter().enumerate().find(|(_, v)| **v != 0.0 && **v != 1.0) {
                return Err(ChunkError::NotAFlag { field, step: i / n as usize, env: i % n as usize, value });
            }
        }
        Ok(())
    }

    /// Validates and stores a chunk from `sender`, continuing that sender's
    /// streams; returns the steps stored (`T * N`). A refused chunk is
    /// counted and changes nothing else.
    pub fn push(&mut self, sender: &str, chunk: &DemoChunk) -> Result<usize, ChunkError> {
        if let Err(error) = self.validate(chunk) {
            self.stats.chunks_rejected += 1;
            *self.stats.rejections.entry(error.class()).or_default() += 1;
            return Err(error);
        }
        self.stats.chunks_accepted += 1;
        let (t, n) = (chunk.num_steps as usize, chunk.num_envs as usize);
        if t == 0 || n == 0 {
            return Ok(0);
        }
        // Env i of a sender with another env count is not the same env.
        if self.sender_envs.get(sender).is_some_and(|&envs| envs != n) {
            self.break_streams(sender);
        }
        self.sender_envs.insert(sender.to_string(), n);
        let (d, l) = (self.obs_dim, self.label_dim);
        for env in 0..n {
            let id = match self.open.get(&(sender.to_string(), env)) {
                Some(&id) => id,
                None => {
                    let id = self.next_id;
                    self.next_id += 1;
                    self.open.insert((sender.to_string(), env), id);
                    let stream = Stream {
                        sender: sender.to_string(),
                        env,
                        open: true,
                        head: 0,
                        obs: Vec::new(),
                        labels: Vec::new(),
                        masks: Vec::new(),
                        starts: Vec::new(),
                    };
                    self.streams.insert(id, stream);
                    id
                }
            };
            let Some(stream) = self.streams.get_mut(&id) else { continue };
            stream.obs.reserve(t * d);
            for step in 0..t {
                let row = step * n + env;
                stream.obs.extend_from_slice(&chunk.obs.data[row * d..(row + 1) * d]);
                stream.labels.extend_from_slice(&chunk.labels.data[row * l..(row + 1) * l]);
                stream.masks.push(chunk.masks.data[row]);
                stream.starts.push(chunk.episode_starts.data[row]);
            }
            self.fifo.push_back((id, t));
        }
        self.len += t * n;
        self.stats.steps_added += (t * n) as u64;
        self.stats.labelled_added += chunk.masks.data.iter().filter(|&&m| m > 0.5).count() as u64;
        self.evict();
        Ok(t * n)
    }

    /// Ends `sender`'s open streams: its next chunk starts new ones (use
    /// when its chunks stopped being consecutive). Stored steps stay.
    pub fn break_streams(&mut self, sender: &str) {
        let ids: Vec<u64> = self.open.iter().filter(|((s, _), _)| s == sender).map(|(_, &id)| id).collect();
        self.open.retain(|(s, _), _| s != sender);
        self.sender_envs.remove(sender);
        for id in ids {
            let empty = match self.streams.get_mut(&id) {
                Some(stream) => {
                    stream.open = false;
                    stream.len() == 0
                }
                None => false,
            };
            if empty {
                self.streams.remove(&id);
            }
        }
    }

    fn evict(&mut self) {
        while self.len > self.capacity {
            let Some(front) = self.fifo.front_mut() else { break };
            let k = (self.len - self.capacity).min(front.1);
            let id = front.0;
            front.1 -= k;
            if front.1 == 0 {
                self.fifo.pop_front();
            }
            self.len -= k;
            self.stats.steps_dropped += k as u64;
            if let Some(stream) = self.streams.get_mut(&id) {
                stream.drop_front(k, self.obs_dim, self.label_dim);
                if stream.len() == 0 && !stream.open {
                    self.streams.remove(&id);
                }
            }
        }
    }

    /// Stored steps of the open stream of (`sender`, `env`), oldest first.
    pub fn open_stream(&self, sender: &str, env: usize) -> Option<StreamSteps> {
        let id = self.open.get(&(sender.to_string(), env))?;
        let s = self.streams.get(id)?;
        let (d, l) = (self.obs_dim, self.label_dim);
        Some(StreamSteps {
            obs: s.obs[s.head * d..].to_vec(),
            labels: s.labels[s.head * l..].to_vec(),
            masks: s.masks[s.head..].to_vec(),
            episode_starts: s.starts[s.head..].to_vec(),
        })
    }

    /// (sender, env, stored steps) of every non-empty stream, in id order.
    pub fn stream_summary(&self) -> Vec<(String, usize, usize)> {
        self.streams.values().filter(|s| s.len() > 0).map(|s| (s.sender.clone(), s.env, s.len())).collect()
    }

    /// Draws `windows` windows of `burn_in + window` steps.
    ///
    /// A window starting at stream position `s` covers positions
    /// `s .. s + T`; `s` is uniform over `-(T-1) ..= len - burn_in - 1` of a
    /// stream chosen with probability proportional to that range's size
    /// (`len + window - 1`), so every stored step lies in the loss part of
    /// exactly `window` candidate windows. Positions before the stream are
    /// padding with a hidden-state reset at each of them and at the first
    /// real step (the state there is the stream's zero start); positions
    /// past its end are padding that can only follow every real step.
    /// Padding carries zero obs and labels and no loss. An empty replay
    /// gives an all-padding batch (loss mask all 0).
    pub fn sample(&self, windows: usize, burn_in: usize, window: usize, rng: &mut impl Rng) -> HostBatch {
        let t = burn_in + window;
        let (d, l) = (self.obs_dim, self.label_dim);
        let mut batch = HostBatch {
            steps: t,
            windows,
            burn_in,
            obs_dim: d,
            label_dim: l,
            obs: vec![0.0; t * windows * d],
            labels: vec![0.0; t * windows * l],
            loss_mask: vec![0.0; t * windows],
            episode_starts: vec![0.0; t * windows],
        };
        let live: Vec<&Stream> = self.streams.values().filter(|s| s.len() > 0).collect();
        let mut cumulative = Vec::with_capacity(live.len());
        let mut total = 0u64;
        for s in &live {
            total += (s.len() + window - 1) as u64;
            cumulative.push(total);
        }
        if total == 0 || t == 0 {
            batch.episode_starts.iter_mut().for_each(|x| *x = 1.0);
            return batch;
        }
        for b in 0..windows {
            let r = rng.random_range(0..total);
            let i = cumulative.partition_point(|&c| c <= r);
            let offset = r - if i == 0 { 0 } else { cumulative[i - 1] };
            let s = live[i];
            let start = offset as i64 - (t as i64 - 1);
            for k in 0..t {
                let cell = k * windows + b;
                let p = start + k as i64;
                if p < 0 {
                    batch.episode_starts[cell] = 1.0;
                    continue;
                }
                let p = p as usize;
                if p >= s.len() {
                    continue;
                }
                let q = s.head + p;
                batch.obs[cell * d..(cell + 1) * d].copy_from_slice(&s.obs[q * d..(q + 1) * d]);
                batch.labels[cell * l..(cell + 1) * l].copy_from_slice(&s.labels[q * l..(q + 1) * l]);
                batch.loss_mask[cell] = if k >= burn_in { s.masks[q] } else { 0.0 };
                // The window's first real step starts from a zero state.
                let first_real = k == 0 || p == 0;
                batch.episode_starts[cell] = if first_real { 1.0 } else { s.starts[q] };
            }
        }
        batch
    }
}

/// A well-formed chunk of `steps` x `envs` with a simple teacher rule
/// (examples, tests, benchmarks): random rays, yaw and nu; a random goal
/// bearing beta in xi; label dpsi* = clamp(beta, +-pi/2) and, for dead
/// reckoning, v_x = 0.5 + 0.25 nu_0. Every env starts an episode at its
/// first step of chunk 0 and then every 40 steps.
pub fn synthetic_chunk(variant: PlannerVariant, obs_dim: usize, steps: usize, envs: usize, chunk_index: u64) -> DemoChunk {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5eed ^ chunk_index.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let l = label_dim(variant);
    let nu = match variant {
        PlannerVariant::DeadReckoning => 4,
        PlannerVariant::Odometry => 3,
    };
    let (mut obs, mut labels) = (Vec::with_capacity(steps * envs * obs_dim), Vec::with_capacity(steps * envs * l));
    let mut starts = Vec::with_capacity(steps * envs);
    for step in 0..steps {
        for _env in 0..envs {
            let global_step = chunk_index as usize * steps + step;
            starts.push(if global_step % 40 == 0 { 1.0 } else { 0.0 });
            let mut row = vec![0f32; obs_dim];
            let psi: f32 = rng.random_range(-3.1..3.1);
            row[0] = psi.cos();
            row[1] = psi.sin();
            for x in row.iter_mut().take((2 + nu).min(obs_dim)).skip(2) {
                *x = rng.random_range(-2.0..2.0);
            }
            let goal_start = obs_dim.saturating_sub(4);
            for x in row.iter_mut().take(goal_start).skip(2 + nu) {
                *x = rng.random_range(0.0..1.0);
            }
            let beta: f32 = rng.random_range(-2.2..2.2);
            let dist: f32 = rng.random_range(0.5..10.0);
            if obs_dim >= 4 {
                row[goal_start] = dist * beta.cos() / 10.0;
                row[goal_start + 1] = dist * beta.sin() / 10.0;
                row[goal_start + 2] = beta.cos();
                row[goal_start + 3] = beta.sin();
            }
            labels.push(beta.clamp(-std::f32::consts::FRAC_PI_2, std::f32::consts::FRAC_PI_2));
            if l == 2 {
                labels.push(0.5 + 0.25 * row[2]);
            }
            obs.extend_from_slice(&row);
        }
    }
    let (t, n) = (steps as u32, envs as u32);
    DemoChunk {
        actor_id: "synthetic".into(),
        backbone_version: 0,
        planner_version: 0,
        num_envs: n,
        num_steps: t,
        obs: F32Array::new(vec![t, n, obs_dim as u32], obs),
        labels: F32Array::new(vec![t, n, l as u32], labels),
        masks: F32Array::new(vec![t, n], vec![1.0; steps * envs]),
        episode_starts: F32Array::new(vec![t, n], starts),
        student_drove: F32Array::new(vec![t, n], vec![0.0; steps * envs]),
    }
}
