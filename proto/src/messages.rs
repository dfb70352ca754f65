//! The message kinds of the mission. Shapes use T = steps, N = envs.
use crate::array::F32Array;
use crate::envelope::{MessageKind, WireMessage};
use crate::error::ValidationError;
use serde::{Deserialize, Serialize};

fn finite(field: &'static str, index: usize, value: f32) -> Result<(), ValidationError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(ValidationError::NonFinite { field, index, value })
    }
}

/// Zones per ToF group (8x8) and groups (front, left, right).
pub const RAY_ZONES: usize = 64;
pub const RAY_GROUPS: usize = 3;

/// One actor's rollout of `num_steps` steps over `num_envs` envs, columnar.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryChunk {
    pub actor_id: String,
    /// Version of the weights that produced the actions (for policy lag).
    pub policy_version: u64,
    /// Epoch of the learner that sent those weights
    /// ([`WeightsUpdate::learner_epoch`]): a version means something only
    /// within its epoch, so a restarted learner recognises chunks made
    /// with its predecessor's weights. 0 = unknown.
    pub learner_epoch: u64,
    pub num_envs: u32,
    pub num_steps: u32,
    /// The first this-many columns of every critic row equal the first
    /// columns of its actor-observation row and are not sent again:
    /// `critic_obs` carries only the rest. The backbone's critic sees the
    /// actor observation plus privileged terms, so this drops 289 of 371
    /// critic floats per step (40% of a chunk). 0 = the whole row is sent.
    pub critic_shared_prefix: u32,
    /// Actor observation, [T, N, obs_dim], raw (unnormalised).
    pub obs: F32Array,
    /// Asymmetric critic observation after the shared prefix,
    /// [T, N, critic_dim - critic_shared_prefix], raw;
    /// [`critic_rows`](Self::critic_rows) gives whole rows.
    pub critic_obs: F32Array,
    /// Sampled actions, [T, N, act_dim].
    pub actions: F32Array,
    /// Behaviour log-probabilities of `actions`, [T, N].
    pub log_probs: F32Array,
    /// Behaviour Gaussian means, [T, N, act_dim] (for the KL diagnostics).
    pub action_mean: F32Array,
    /// Behaviour standard deviations, [act_dim] (state-independent).
    pub action_std: F32Array,
    /// Behaviour critic values, [T, N], or empty ([0]) when the actor acts
    /// with policy-only weights (lpnav's default: the learner recomputes
    /// values with its own critic, so actors do not run one). Diagnostics
    /// only.
    pub values: F32Array,
    /// Total weighted reward, [T, N].
    pub rewards: F32Array,
    /// 1 where the episode ended after this step (termination or time-out), [T, N].
    pub dones: F32Array,
    /// 1 where the episode ended by time-out only, [T, N]: PPO bootstraps these.
    pub timeouts: F32Array,
    /// Critic observation of the state each time-out ended in, [K, critic_dim],
    /// one row per nonzero entry of `timeouts` in row-major (t, n) order.
    pub timeout_critic_obs: F32Array,
    /// Critic observation after the last step, [N, critic_dim], for bootstrapping.
    pub last_critic_obs: F32Array,
}

impl TrajectoryChunk {
    /// A well-formed chunk of `steps` x `envs` with the given widths and
    /// small finite values (observations 0.1.., actions 0, log-probs -30,
    /// rewards 0.1.., no episode ends): for tests and benchmarks that need a
    /// chunk the learner takes, not a recorded one.
    pub fn filled(actor_id: &str, learner_epoch: u64, policy_version: u64, steps: u32, envs: u32, widths: [u32; 3]) -> Self {
        let (t, n) = (steps, envs);
        let [o, c, a] = widths;
        let fill = |shape: &[u32], v: f32| {
            let len: usize = shape.iter().map(|&x| x as usize).product();
            F32Array::new(shape.to_vec(), (0..len).map(|i| v + (i % 7) as f32 * 0.01).collect())
        };
        TrajectoryChunk {
            actor_id: actor_id.into(),
            policy_version,
            learner_epoch,
            num_envs: n,
            num_steps: t,
            critic_shared_prefix: 0,
            obs: fill(&[t, n, o], 0.1),
            critic_obs: fill(&[t, n, c], 0.1),
            actions: fill(&[t, n, a], 0.0),
            log_probs: fill(&[t, n], -30.0),
            action_mean: fill(&[t, n, a], 0.0),
            action_std: fill(&[a], 1.0),
            values: F32Array::zeros(&[0]),
            rewards: fill(&[t, n], 0.1),
            dones: F32Array::zeros(&[t, n]),
            timeouts: F32Array::zeros(&[t, n]),
            timeout_critic_obs: F32Array::zeros(&[0, c]),
            last_critic_obs: fill(&[n, c], 0.1),
        }
    }

    /// Observation, (whole) critic and action widths implied by the shapes.
    pub fn dims(&self) -> (usize, usize, usize) {
        let last = |a: &F32Array| a.shape.last().copied().unwrap_or(0) as usize;
        (last(&self.obs), (self.critic_shared_prefix as usize).saturating_add(last(&self.critic_obs)), last(&self.actions))
    }

    /// Whole critic rows, [T * N, critic_dim], with the shared prefix put
    /// back from `obs` (borrowed as-is when nothing is shared). Meant for
    /// validated chunks; on one that is not, rows whose parts are missing
    /// are left out instead of being read out of bounds.
    pub fn critic_rows(&self) -> std::borrow::Cow<'_, [f32]> {
        let prefix = self.critic_shared_prefix as usize;
        if prefix == 0 {
            return std::borrow::Cow::Borrowed(&self.critic_obs.data);
        }
        let last = |a: &F32Array| a.shape.last().copied().unwrap_or(0) as usize;
        let (o, tail) = (last(&self.obs), last(&self.critic_obs));
        let rows = self.obs.data.len().checked_div(o).unwrap_or(0);
        let rows = self.critic_obs.data.len().checked_div(tail).map_or(rows, |r| rows.min(r));
        // Sized by the data present, never by the widths claimed (found by
        // `cargo fuzz run chunk_shapes`: a claimed width reserved 94 GB).
        let cap = rows.saturating_mul(prefix.saturating_add(tail)).min(self.obs.data.len() + self.critic_obs.data.len());
        let mut out = Vec::with_capacity(cap);
        for r in 0..rows {
            let head = self.obs.data.get(r * o..).and_then(|row| row.get(..prefix));
            let rest = self.critic_obs.data.get(r * tail..).and_then(|row| row.get(..tail));
            let (Some(head), Some(rest)) = (head, rest) else { break };
            out.extend_from_slice(head);
            out.extend_from_slice(rest);
        }
        std::borrow::Cow::Owned(out)
    }
}

impl WireMessage for TrajectoryChunk {
    const KIND: MessageKind = MessageKind::Trajectory;
    fn validate(&self) -> Result<(), ValidationError> {
        // Every width is taken from a shape as sent and checked against the
        // data it came with before any arithmetic: a crafted chunk must get
        // an error, never an overflow.
        let (t, n) = (self.num_steps, self.num_envs);
        let last = |a: &F32Array| a.shape.last().copied().unwrap_or(0);
        let (o, tail, a) = (last(&self.obs), last(&self.critic_obs), last(&self.actions));
        let prefix = self.critic_shared_prefix;
        self.obs.check_shape("obs", &[t, n, o])?;
        if prefix > o {
            return Err(ValidationError::Inconsistent {
                field: "critic_shared_prefix",
                reason: format!("{prefix} shared columns but observation rows have {o}"),
            });
        }
        self.critic_obs.check_shape("critic_obs", &[t, n, tail])?;
        let c = prefix.checked_add(tail).ok_or_else(|| ValidationError::Inconsistent {
            field: "critic_obs",
            reason: format!("{prefix} shared + {tail} sent critic columns overflow a u32 width"),
        })?;
        self.actions.check_shape("actions", &[t, n, a])?;
        self.action_mean.check_shape("action_mean", &[t, n, a])?;
        self.action_std.check_shape("action_std", &[a])?;
        if self.values.shape != [0] {
            self.values.check_shape("values", &[t, n])?;
        }
        for (name, arr) in [
            ("log_probs", &self.log_probs),
            ("rewards", &self.rewards),
            ("dones", &self.dones),
            ("timeouts", &self.timeouts),
        ] {
            arr.check_shape(name, &[t, n])?;
        }
        let k = self.timeouts.data.iter().filter(|&&v| v != 0.0).count();
        let k = u32::try_from(k).map_err(|_| ValidationError::Inconsistent {
            field: "timeouts",
            reason: format!("{k} time-outs do not fit a u32 row count"),
        })?;
        self.timeout_critic_obs.check_shape("timeout_critic_obs", &[k, c])?;
        self.last_critic_obs.check_shape("last_critic_obs", &[n, c])?;
        if let Some(i) = self.timeouts.data.iter().zip(&self.dones.data).position(|(&to, &d)| to != 0.0 && d == 0.0) {
            return Err(ValidationError::Inconsistent {
                field: "timeouts",
                reason: format!("time-out at flat index {i} without a matching done"),
            });
        }
        Ok(())
    }
}

/// Teacher demonstrations for the planner: N recurrent sequences of T steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoChunk {
    pub actor_id: String,
    pub backbone_version: u64,
    /// Version of the student planner that drove (DAgger-style); 0 = teacher only.
    pub planner_version: u64,
    pub num_envs: u32,
    pub num_steps: u32,
    /// Planner observation o_lp, [T, N, obs_dim].
    pub obs: F32Array,
    /// Teacher labels, [T, N, label_dim]: dpsi* (and v_x for dead reckoning).
    pub labels: F32Array,
    /// 1 where the step is a real, labelled sample; 0 = padding, [T, N].
    pub masks: F32Array,
    /// 1 where a new episode starts at this step (GRU state resets), [T, N].
    pub episode_starts: F32Array,
    /// 1 where the student, not the teacher, drove this step, [T, N].
    pub student_drove: F32Array,
}

impl WireMessage for DemoChunk {
    const KIND: MessageKind = MessageKind::Demo;
    fn validate(&self) -> Result<(), ValidationError> {
        let (t, n) = (self.num_steps, self.num_envs);
        let last = |a: &F32Array| a.shape.last().copied().unwrap_or(0);
        self.obs.check_shape("obs", &[t, n, last(&self.obs)])?;
        self.labels.check_shape("labels", &[t, n, last(&self.labels)])?;
        for (name, arr) in
            [("masks", &self.masks), ("episode_starts", &self.episode_starts), ("student_drove", &self.student_drove)]
        {
            arr.check_shape(name, &[t, n])?;
        }
        Ok(())
    }
}

/// One named tensor of a weights update.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NamedTensor {
    pub name: String,
    pub value: F32Array,
}

/// Versioned weights of one policy (backbone, planner) with their
/// observation normaliser, broadcast by a learner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WeightsUpdate {
    /// `backbone`, `planner-dr`, `planner-odom`, ...
    pub policy: String,
    pub version: u64,
    /// Instance id of the learner that sent this: its start time, ns since
    /// the Unix epoch, kept nowhere. Versions count within one epoch; a
    /// learner resumed from an older checkpoint has a new, larger epoch, so
    /// followers adopt its weights although their version is lower, and
    /// latest-value queries rank (epoch, version). 0 = not from a learner
    /// that sets one (the distiller, files).
    pub learner_epoch: u64,
    /// Fingerprint of the observation layout the weights expect; a runtime
    /// with another layout refuses them.
    pub obs_layout: String,
    pub tensors: Vec<NamedTensor>,
    /// CRC32 over every tensor's name, shape and data.
    pub checksum: u32,
    /// Per actor, the newest of its trajectory chunks the learner had taken
    /// off the wire before it computed these weights (trained on, or
    /// dropped as too stale). An on-policy actor waits on this, not on the
    /// version count: a chunk still queued at the learner is not in it, so
    /// an actor can never run more than its `policy_lag` chunks ahead.
    /// Empty from senders that train on no chunks (the distiller, files).
    pub chunks_taken: Vec<ChunkReceipt>,
}

/// One actor's entry in [`WeightsUpdate::chunks_taken`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChunkReceipt {
    pub actor_id: String,
    /// The envelope sequence number of that actor's newest chunk taken.
    pub seq: u64,
}

/// Most actors one update may list receipts for: bounds what a peer can
/// make every follower of the weights decode.
pub const MAX_CHUNK_RECEIPTS: usize = 4096;

impl WeightsUpdate {
    /// Builds an update and stamps its checksum.
    pub fn new(policy: &str, version: u64, obs_layout: &str, tensors: Vec<NamedTensor>) -> Self {
        let checksum = Self::compute_checksum(&tensors);
        Self {
            policy: policy.into(),
            version,
            learner_epoch: 0,
            obs_layout: obs_layout.into(),
            tensors,
            checksum,
            chunks_taken: Vec::new(),
        }
    }
    /// The same update stamped with its learner's epoch.
    pub fn with_epoch(mut self, learner_epoch: u64) -> Self {
        self.learner_epoch = learner_epoch;
        self
    }
    /// The same update carrying the learner's chunk receipts.
    pub fn with_chunks_taken(mut self, chunks_taken: Vec<ChunkReceipt>) -> Self {
        self.chunks_taken = chunks_taken;
        self
    }
    /// The seq of `actor_id`'s newest chunk reflected in these weights.
    pub fn chunk_taken(&self, actor_id: &str) -> Option<u64> {
        self.chunks_taken.iter().find(|r| r.actor_id == actor_id).map(|r| r.seq)
    }
    pub fn compute_checksum(tensors: &[NamedTensor]) -> u32 {
        let mut h = crc32fast::Hasher::new();
        for t in tensors {
            h.update(t.name.as_bytes());
            for d in &t.value.shape {
                h.update(&d.to_le_bytes());
            }
            // One call over the whole array (the in-memory f32s are the
            // little-endian bytes): per-value calls made this checksum the
            // slowest part of receiving weights.
            #[cfg(target_endian = "little")]
            h.update(bytemuck::cast_slice(&t.value.data));
            #[cfg(not(target_endian = "little"))]
            for v in &t.value.data {
                h.update(&v.to_le_bytes());
            }
        }
        h.finalize()
    }
    pub fn tensor(&self, name: &str) -> Option<&F32Array> {
        self.tensors.iter().find(|t| t.name == name).map(|t| &t.value)
    }
}

impl WireMessage for WeightsUpdate {
    const KIND: MessageKind = MessageKind::Weights;
    fn freshness(&self) -> Option<(u64, u64)> {
        Some((self.learner_epoch, self.version))
    }
    fn validate(&self) -> Result<(), ValidationError> {
        for t in &self.tensors {
            t.value.check("tensors")?;
        }
        let computed = Self::compute_checksum(&self.tensors);
        if computed != self.checksum {
            return Err(ValidationError::Checksum { declared: self.checksum, computed });
        }
        if self.chunks_taken.len() > MAX_CHUNK_RECEIPTS {
            return Err(ValidationError::Inconsistent {
                field: "chunks_taken",
                reason: format!("{} receipts, more than the {MAX_CHUNK_RECEIPTS} allowed", self.chunks_taken.len()),
            });
        }
        Ok(())
    }
}

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum EpisodeEnd {
    TimeOut,
    Fall,
    HardCollision,
    GoalReached,
    /// Still running when the actor stopped.
    Unfinished,
}

/// Summary of one finished episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    pub length_steps: u32,
    pub total_reward: f32,
    pub end: EpisodeEnd,
    /// Per-term reward sums, names as in the reward config.
    pub reward_terms: Vec<(String, f32)>,
    /// Episode mean of the goal-velocity tracking kernel, in [0, 1]: what
    /// the learner's velocity curriculum promotes on.
    pub tracking_score: f32,
    /// The layout family the episode ran on: with a mix of stages
    /// (`[[env.mix]]`) the learner logs the obstacle episodes' ends apart.
    pub family: crate::layout::LayoutFamily,
}

/// Episodes an actor finished since its last report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    pub actor_id: String,
    pub policy_version: u64,
    /// Env steps the actor has taken in total.
    pub env_steps: u64,
    pub episodes: Vec<EpisodeSummary>,
    /// Curriculum state name/level as the actor sees it.
    pub curriculum: Vec<(String, f32)>,
}

impl WireMessage for EpisodeStats {
    const KIND: MessageKind = MessageKind::EpisodeStats;
    fn validate(&self) -> Result<(), ValidationError> {
        for (index, e) in self.episodes.iter().enumerate() {
            finite("episodes.total_reward", index, e.total_reward)?;
            for (_, v) in &e.reward_terms {
                finite("episodes.reward_terms", index, *v)?;
            }
            finite("episodes.tracking_score", index, e.tracking_score)?;
        }
        for (index, (_, v)) in self.curriculum.iter().enumerate() {
            finite("curriculum", index, *v)?;
        }
        Ok(())
    }
}

/// The velocity curriculum's state, owned by the learner (one level for the
/// whole population of envs, whichever actor runs them) and broadcast to
/// every actor; late joiners fetch the latest with a query.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurriculumUpdate {
    /// Learner iteration when this state was sent.
    pub learner_version: u64,
    /// The sending learner's epoch ([`WeightsUpdate::learner_epoch`]).
    pub learner_epoch: u64,
    /// Index into the configured speed levels.
    pub level: u32,
    /// Commanded-speed cap of that level, m/s.
    pub v_max_mps: f32,
    /// Episodes recorded at this level so far.
    pub episodes_at_level: u64,
    /// Moving average of the tracking score at this level.
    pub score_average: f32,
}

impl WireMessage for CurriculumUpdate {
    const KIND: MessageKind = MessageKind::Curriculum;
    fn freshness(&self) -> Option<(u64, u64)> {
        Some((self.learner_epoch, self.learner_version))
    }
    fn validate(&self) -> Result<(), ValidationError> {
        finite("curriculum.v_max_mps", 0, self.v_max_mps)?;
        if self.v_max_mps <= 0.0 {
            return Err(ValidationError::Inconsistent {
                field: "curriculum.v_max_mps",
                reason: format!("speed cap {} m/s is not positive", self.v_max_mps),
            });
        }
        finite("curriculum.score_average", 0, self.score_average)
    }
}

/// An actor announcing itself (also carried by its liveliness token's key).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActorHello {
    pub actor_id: String,
    pub host: String,
    pub pid: u32,
    pub num_envs: u32,
    pub obs_layout: String,
    /// The actor's resolved config, TOML.
    pub config_toml: String,
}

impl WireMessage for ActorHello {
    const KIND: MessageKind = MessageKind::ActorHello;
}

/// A (heading error, speed) command, dpsi in radians, v in m/s.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Command {
    pub dpsi: f32,
    pub speed: f32,
}

/// State of the command-side safety filter at one step.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FilterState {
    /// The filter lowered the forward speed this step.
    pub braking: bool,
    /// The filter damped the yaw command this step.
    pub yaw_damped: bool,
    /// Speed cap from the front rays' stopping time, m/s.
    pub speed_cap: f32,
    /// Nearest front return, m.
    pub front_clearance: f32,
}

/// One control step of a robot (real, simulated or a training actor's env).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    /// Robot/sim time since the run started, seconds.
    pub time_s: f64,
    pub step: u64,
    /// Base position (world), m.
    pub base_pos: [f32; 3],
    /// Base orientation quaternion (w, x, y, z).
    pub base_quat: [f32; 4],
    /// Base linear velocity, body frame, m/s.
    pub base_lin_vel: [f32; 3],
    /// Base angular velocity, body frame, rad/s.
    pub base_ang_vel: [f32; 3],
    pub yaw: f32,
    /// Command as produced by the goal controller (R1/teacher), before the planner.
    pub cmd_goal: Command,
    /// After the local planner overwrote the heading.
    pub cmd_planner: Command,
    /// After the safety filter: what the backbone received.
    pub cmd_filtered: Command,
    pub filter: FilterState,
    /// Normalised ToF returns, 3 x 64 (front, left, right; row-major 8x8), 1 = no return.
    pub rays: Vec<f32>,
    /// Goal offset in the body frame, m.
    pub goal_body: [f32; 2],
    /// Goal in the world frame, m (NaN-free; zeros on a real robot without odometry).
    pub goal_world: [f32; 2],
    /// Body or foot touches an obstacle (below hard-collision level).
    pub contact_brush: bool,
    /// Termination-level collision.
    pub hard_collision: bool,
    /// Left/right foot in contact with the ground.
    pub foot_contacts: [bool; 2],
    pub backbone_version: u64,
    pub planner_version: u64,
    /// Time the control step's computation took, microseconds.
    pub loop_compute_us: f32,
    /// Period since the previous step started, microseconds (jitter = deviation from 20000).
    pub loop_period_us: f32,
    /// Free-form mode string: "walk", "damping", "stopped (stale command)", ...
    pub mode: String,
}

impl WireMessage for Telemetry {
    const KIND: MessageKind = MessageKind::Telemetry;
    fn validate(&self) -> Result<(), ValidationError> {
        let scalars = [
            self.yaw,
            self.cmd_goal.dpsi,
            self.cmd_goal.speed,
            self.cmd_planner.dpsi,
            self.cmd_planner.speed,
            self.cmd_filtered.dpsi,
            self.cmd_filtered.speed,
            self.filter.speed_cap,
            self.filter.front_clearance,
            self.loop_compute_us,
            self.loop_period_us,
        ];
        let groups: [(&'static str, &[f32]); 8] = [
            ("scalars", &scalars),
            ("base_pos", &self.base_pos),
            ("base_quat", &self.base_quat),
            ("base_lin_vel", &self.base_lin_vel),
            ("base_ang_vel", &self.base_ang_vel),
            ("goal_body", &self.goal_body),
            ("goal_world", &self.goal_world),
            ("rays", &self.rays),
        ];
        for (field, vals) in groups {
            for (index, &v) in vals.iter().enumerate() {
                finite(field, index, v)?;
            }
        }
        if !self.time_s.is_finite() {
            return Err(ValidationError::NonFinite { field: "time_s", index: 0, value: self.time_s as f32 });
        }
        if self.rays.len() != RAY_GROUPS * RAY_ZONES {
            return Err(ValidationError::ShapeMismatch {
                field: "rays",
                shape: vec![RAY_GROUPS as u32, RAY_ZONES as u32],
                expected: RAY_GROUPS * RAY_ZONES,
                found: self.rays.len(),
            });
        }
        Ok(())
    }
}

/// A staged body-frame target and commanded speed for a deployed robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NavGoal {
    /// Target offset in the robot's body frame when sent, m.
    pub goal_body: [f32; 2],
    /// Commanded speed, m/s.
    pub speed: f32,
    /// Sender clock, ns; the runtime stops the robot when commands go stale.
    pub stamp_ns: u64,
}

impl WireMessage for NavGoal {
    const KIND: MessageKind = MessageKind::NavGoal;
    fn validate(&self) -> Result<(), ValidationError> {
        let vals = [self.goal_body[0], self.goal_body[1], self.speed];
        if let Some(index) = crate::array::first_non_finite(&vals) {
            return Err(ValidationError::NonFinite { field: "nav_goal", index, value: vals[index] });
        }
        Ok(())
    }
}
