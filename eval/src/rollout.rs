//! The rollout engine: one loop runs any condition (R1, a teacher, the
//! distilled planner) over an episode set on a [`NavFleet`], scores each
//! episode with the paper's metrics and, when asked, records teacher
//! demonstrations for both planner variants from the same rollout.
//!
//! Per policy step and env: read the last observation, let the teacher
//! label it (when one runs), run the planner batch (when one runs), pick
//! the command of whoever steers, step the fleet (the safety filter runs
//! in the body), then feed the metrics (first approach, sustained braking,
//! contacts) and end the episode on arrival, hard collision, fall or the
//! time limit. Envs refill from the episode set as they finish, so a batch
//! of N envs runs any number of episodes.
use crate::episodes::{mix, EpisodeSetup};
use crate::error::EvalError;
use crate::fleet::{BodyStep, NavFleet};
use indicatif::ProgressBar;
use lpnav_model::{PlannerGru, PlannerVariant};
use lpnav_nav::angles::{body_bearing, distance, world_to_body};
use lpnav_nav::metrics::{EpisodeMetrics, EpisodeSpec, EpisodeStep, MetricsConfig};
use lpnav_nav::planner_obs::{GoalIntegrator, ObsVariant, PlannerObsBuilder};
use lpnav_proto::messages::{Command, DemoChunk};
use lpnav_proto::F32Array;
use lpnav_report::{Condition, EpisodeRecord, LabelControl, PlannerMode, Variant};
use lpnav_teacher::{Teacher, TeacherConfig, TeacherInput, TeacherMode};
use tch::{Kind, Tensor};

/// The planner variant's observation variant.
pub fn obs_variant(v: PlannerVariant) -> ObsVariant {
    match v {
        PlannerVariant::DeadReckoning => ObsVariant::DeadReckoning,
        PlannerVariant::Odometry => ObsVariant::Odometry,
    }
}

/// The report's planner mode of a planner variant.
pub fn planner_mode(v: PlannerVariant) -> PlannerMode {
    match v {
        PlannerVariant::DeadReckoning => PlannerMode::Dr,
        PlannerVariant::Odometry => PlannerMode::Odom,
    }
}

/// The planner variant of a report mode.
pub fn planner_variant(m: PlannerMode) -> PlannerVariant {
    match m {
        PlannerMode::Dr => PlannerVariant::DeadReckoning,
        PlannerMode::Odom => PlannerVariant::Odometry,
    }
}

/// The teacher mode behind a label control.
pub fn teacher_mode(c: LabelControl) -> TeacherMode {
    match c {
        LabelControl::Dynamic => TeacherMode::Dynamic,
        LabelControl::WaypointOnly => TeacherMode::WaypointOnly,
        LabelControl::KeyGoalOnly => TeacherMode::KeyGoalOnly,
    }
}

/// Settings shared by every rollout of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutConfig {
    /// First-approach and braking definitions.
    pub metrics: MetricsConfig,
    /// The goal counts as reached within this distance, m.
    pub goal_radius_m: f32,
    /// Episode time limit, s.
    pub time_limit_s: f32,
    /// Keep every k-th base position in the record's path (5 at 50 Hz: 10 Hz).
    pub path_every_steps: u32,
    /// Grid, route and gate of the teacher (its mode and teacher-forcing
    /// flag are set per condition).
    pub teacher: TeacherConfig,
}

/// Who steers.
#[derive(Debug, Clone, Copy)]
enum Steering<'a> {
    /// R1: straight at the key goal.
    KeyGoal,
    /// The teacher's heading command.
    Teacher,
    /// The distilled planner (NoPP).
    Planner(&'a PlannerGru),
}

/// A DAgger-style student for demo collection.
#[derive(Debug, Clone, Copy)]
pub struct Student<'a> {
    pub planner: &'a PlannerGru,
    /// Probability per episode that the student drives (the teacher still labels).
    pub drive_prob: f32,
    /// Version stamped on the chunks (`planner_version`).
    pub version: u64,
}

/// How demonstrations are collected.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoOptions {
    /// Which bearing the labels follow.
    pub control: LabelControl,
    /// The label drives the body (default); off, the key-goal bearing drives
    /// while the labels stay the shaped dpsi*.
    pub teacher_forcing: bool,
    /// Steps per chunk (T).
    pub chunk_steps: usize,
    /// `actor_id` of the chunks.
    pub actor_id: String,
    /// Variants to emit chunks for (both from the same rollout).
    pub variants: Vec<ObsVariant>,
    /// Labels dpsi* are clipped to +-this, rad (the planner head's
    /// dpsi_max): a larger target produces the same in-place turn on the
    /// body but would dominate the squared error of a bounded head. 0 = no clip.
    pub label_clip_rad: f32,
    /// Std of a slowly varying (Ornstein-Uhlenbeck) perturbation added to
    /// the executed heading of teacher-driven episodes, rad; the labels stay
    /// clean (DART-style noise injection). 0 = none.
    pub command_noise_rad: f32,
    /// Correlation time of that perturbation, s.
    pub command_noise_time_s: f32,
}

/// What a demo collection produced.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DemoStats {
    pub episodes: usize,
    /// Labelled steps per variant (equal for both).
    pub labelled_steps: usize,
    pub chunks: usize,
    /// Episodes the student drove.
    pub student_episodes: usize,
    /// Episode results of the collection rollouts (teacher quality check),
    /// in the order of the episode set.
    pub results: Vec<lpnav_nav::metrics::EpisodeResult>,
}

/// Builds the (T, N) demo chunks of one collection.
struct DemoRecorder {
    opts: DemoOptions,
    n: usize,
    t: usize,
    planner_version: u64,
    obs: Vec<Vec<f32>>,
    labels: Vec<Vec<f32>>,
    masks: Vec<f32>,
    starts: Vec<f32>,
    student: Vec<f32>,
    builders: Vec<PlannerObsBuilder>,
}

impl DemoRecorder {
    fn new(opts: DemoOptions, n: usize, planner_version: u64) -> Self {
        let t_max = opts.chunk_steps.max(1);
        let builders: Vec<_> = opts.variants.iter().map(|&v| PlannerObsBuilder::new(v)).collect();
        let obs = builders.iter().map(|b| vec![0.0; t_max * n * b.dim()]).collect();
        let labels = opts.variants.iter().map(|v| vec![0.0; t_max * n * v.label_dim()]).collect();
        Self {
            opts,
            n,
            t: 0,
            planner_version,
            obs,
            labels,
            masks: vec![0.0; t_max * n],
            starts: vec![0.0; t_max * n],
            student: vec![0.0; t_max * n],
            builders,
        }
    }

    /// Records env `env` at the current step.
    #[allow(clippy::too_many_arguments)]
    fn record(
        &mut self,
        env: usize,
        obs: &BodyStep,
        dr_goal_body: [f32; 2],
        odom_goal_body: [f32; 2],
        label_dpsi: f32,
        start: bool,
        student: bool,
    ) -> Result<(), EvalError> {
        let cell = self.t * self.n + env;
        let clip = self.opts.label_clip_rad;
        let label_dpsi = if clip > 0.0 { label_dpsi.clamp(-clip, clip) } else { label_dpsi };
        for (k, b) in self.builders.iter().enumerate() {
            let d = b.dim();
            let row = &mut self.obs[k][cell * d..(cell + 1) * d];
            match b.variant() {
                ObsVariant::DeadReckoning => {
                    b.write(obs.pose.yaw, &obs.joint_vel, &obs.rays, dr_goal_body, row)?;
                    self.labels[k][cell * 2] = label_dpsi;
                    self.labels[k][cell * 2 + 1] = obs.v_body[0];
                }
                ObsVariant::Odometry => {
                    b.write(obs.pose.yaw, &[obs.v_body[0], obs.v_body[1], obs.yaw_rate], &obs.rays, odom_goal_body, row)?;
                    self.labels[k][cell] = label_dpsi;
                }
            }
        }
        self.masks[cell] = 1.0;
        self.starts[cell] = if start { 1.0 } else { 0.0 };
        self.student[cell] = if student { 1.0 } else { 0.0 };
        Ok(())
    }

    /// Ends a step; emits the chunks when T steps are full.
    fn end_step(&mut self, sink: &mut dyn FnMut(ObsVariant, DemoChunk) -> Result<(), EvalError>, stats: &mut DemoStats) -> Result<(), EvalError> {
        self.t += 1;
        if self.t >= self.opts.chunk_steps.max(1) {
            self.flush(sink, stats)?;
        }
        Ok(())
    }

    /// Emits the steps recorded so far (a short last chunk) and clears.
    fn flush(&mut self, sink: &mut dyn FnMut(ObsVariant, DemoChunk) -> Result<(), EvalError>, stats: &mut DemoStats) -> Result<(), EvalError> {
        let (t, n) = (self.t, self.n);
        if t == 0 {
            return Ok(());
        }
        let flags = |v: &[f32]| F32Array::new(vec![t as u32, n as u32], v[..t * n].to_vec());
        for (k, &variant) in self.opts.variants.iter().enumerate() {
            let (d, l) = (variant.obs_dim(), variant.label_dim());
            let chunk = DemoChunk {
                actor_id: self.opts.actor_id.clone(),
                backbone_version: 0,
                planner_version: self.planner_version,
                num_envs: n as u32,
                num_steps: t as u32,
                obs: F32Array::new(vec![t as u32, n as u32, d as u32], self.obs[k][..t * n * d].to_vec()),
                labels: F32Array::new(vec![t as u32, n as u32, l as u32], self.labels[k][..t * n * l].to_vec()),
                masks: flags(&self.masks),
                episode_starts: flags(&self.starts),
                student_drove: flags(&self.student),
            };
            sink(variant, chunk)?;
        }
        stats.chunks += 1;
        for v in self.obs.iter_mut().chain(self.labels.iter_mut()) {
            v.fill(0.0);
        }
        for v in [&mut self.masks, &mut self.starts, &mut self.student] {
            v.fill(0.0);
        }
        self.t = 0;
        Ok(())
    }
}

/// One env's running episode.
struct Slot {
    setup: usize,
    metrics: EpisodeMetrics,
    steps: u32,
    path: Vec<[f32; 2]>,
    obs: BodyStep,
    /// DR goal estimate from the measured v_x (demo labels' xi).
    dr_true: GoalIntegrator,
    /// DR goal estimate from the planner's predicted v_x (what the DR planner sees).
    dr_pred: GoalIntegrator,
    /// The next step is the episode's first (GRU reset).
    start: bool,
    /// The student drives this episode (DAgger).
    student: bool,
    /// Heading perturbation of noisy teacher-driven demos, rad, and its RNG.
    noise: f32,
    rng: rand_chacha::ChaCha8Rng,
}

/// One draw from N(0, 1) (Box-Muller).
fn normal(rng: &mut impl rand::Rng) -> f32 {
    let u1 = 1.0 - rng.random::<f32>();
    let u2 = rng.random::<f32>();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

struct Plan<'a> {
    condition: Condition,
    steering: Steering<'a>,
    /// Teacher config when a teacher runs (Teacher steering or demos).
    teacher: Option<TeacherConfig>,
    safety_filter: bool,
    demo: Option<(DemoOptions, Option<Student<'a>>)>,
}

/// The condition's teacher mode, safety setting and steering.
fn plan_for<'a>(condition: Condition, planner: Option<&'a PlannerGru>, base: &TeacherConfig) -> Result<Plan<'a>, EvalError> {
    let teacher = |control: LabelControl| TeacherConfig { mode: teacher_mode(control), teacher_forcing: true, ..base.clone() };
    Ok(match condition {
        Condition::R1 => Plan { condition, steering: Steering::KeyGoal, teacher: None, safety_filter: true, demo: None },
        Condition::Teacher { control, safety_filter } => {
            Plan { condition, steering: Steering::Teacher, teacher: Some(teacher(control)), safety_filter, demo: None }
        }
        Condition::Planner { mode, variant } => {
            let needed = planner_variant(mode);
            let p = planner.ok_or_else(|| EvalError::MissingPlanner {
                condition: condition.display(),
                needed: lpnav_distill::replay::variant_name(needed),
            })?;
            if p.config().variant != needed {
                return Err(EvalError::MissingPlanner {
                    condition: condition.display(),
                    needed: lpnav_distill::replay::variant_name(needed),
                });
            }
            Plan { condition, steering: Steering::Planner(p), teacher: None, safety_filter: variant != Variant::NoSafetyFilter, demo: None }
        }
    })
}

/// Runs `condition` on every episode of `setups`; returns one record per
/// episode, in `setups` order. `planner` must be the condition's variant
/// for planner conditions (ignored otherwise). The fleet's safety filter is
/// set as the condition requires.
pub fn evaluate_condition(
    fleet: &mut dyn NavFleet,
    condition: Condition,
    setups: &[EpisodeSetup],
    planner: Option<&PlannerGru>,
    cfg: &RolloutConfig,
    progress: Option<&ProgressBar>,
) -> Result<Vec<EpisodeRecord>, EvalError> {
    let plan = plan_for(condition, planner, &cfg.teacher)?;
    let mut records: Vec<Option<EpisodeRecord>> = vec![None; setups.len()];
    run(fleet, &plan, setups, cfg, progress, &mut |i, r| {
        records[i] = Some(r);
    }, None)?;
    Ok(records.into_iter().flatten().collect())
}

/// Collects teacher demonstrations on `setups` and hands each finished
/// chunk to `sink` (one per variant in `opts.variants`, same steps, same
/// order). With a `student`, each episode is driven by it with probability
/// `drive_prob` while the teacher still labels every step. This is the
/// function an actor process calls; the sink publishes.
pub fn collect_demos(
    fleet: &mut dyn NavFleet,
    setups: &[EpisodeSetup],
    opts: &DemoOptions,
    student: Option<Student>,
    cfg: &RolloutConfig,
    sink: &mut dyn FnMut(ObsVariant, DemoChunk) -> Result<(), EvalError>,
    progress: Option<&ProgressBar>,
) -> Result<DemoStats, EvalError> {
    if opts.variants.is_empty() {
        return Err(EvalError::Config { field: "demo.variants".into(), reason: "no planner variant to record for".into() });
    }
    let teacher = TeacherConfig { mode: teacher_mode(opts.control), teacher_forcing: opts.teacher_forcing, ..cfg.teacher.clone() };
    let plan = Plan {
        condition: Condition::Teacher { control: opts.control, safety_filter: true },
        steering: Steering::Teacher,
        teacher: Some(teacher),
        safety_filter: true,
        demo: Some((opts.clone(), student)),
    };
    let mut stats = DemoStats::default();
    let mut results = vec![None; setups.len()];
    run(fleet, &plan, setups, cfg, progress, &mut |i, r| results[i] = Some(r.result), Some((sink, &mut stats)))?;
    stats.results = results.into_iter().flatten().collect();
    stats.episodes = stats.results.len();
    Ok(stats)
}

type DemoSink<'s> = (&'s mut dyn FnMut(ObsVariant, DemoChunk) -> Result<(), EvalError>, &'s mut DemoStats);

#[allow(clippy::too_many_lines)]
fn run(
    fleet: &mut dyn NavFleet,
    plan: &Plan,
    setups: &[EpisodeSetup],
    cfg: &RolloutConfig,
    progress: Option<&ProgressBar>,
    on_finish: &mut dyn FnMut(usize, EpisodeRecord),
    mut demo_sink: Option<DemoSink>,
) -> Result<(), EvalError> {
    let n = fleet.len();
    if n == 0 {
        return Err(EvalError::Fleet { body: fleet.body(), reason: "a fleet of zero envs".into() });
    }
    fleet.set_safety_filter(plan.safety_filter)?;
    let dt = fleet.dt();
    let body = fleet.body();

    let student = plan.demo.as_ref().and_then(|(_, s)| *s);
    // The network that runs this rollout, if any: the evaluated planner or a DAgger student.
    let net: Option<&PlannerGru> = match plan.steering {
        Steering::Planner(p) => Some(p),
        _ => student.map(|s| s.planner),
    };
    let net_builder = net.map(|p| PlannerObsBuilder::new(obs_variant(p.config().variant)));
    let net_dim = net_builder.map_or(0, |b| b.dim());
    if let (Some(p), Some(b)) = (net, net_builder) {
        if p.obs_dim() != b.dim() {
            return Err(EvalError::Config {
                field: "planner".into(),
                reason: format!("planner takes {} inputs, the {:?} o_lp has {}", p.obs_dim(), b.variant(), b.dim()),
            });
        }
    }
    let mut recorder = plan.demo.as_ref().map(|(opts, s)| DemoRecorder::new(opts.clone(), n, s.map_or(0, |s| s.version)));

    let mut teachers: Vec<Option<Teacher>> = (0..n).map(|_| None).collect();
    let mut slots: Vec<Option<Slot>> = (0..n).map(|_| None).collect();
    let mut next = 0usize;
    let mut hidden = net.map(|p| p.initial_state(n));
    let mut obs_buf = vec![0.0f32; n * net_dim];
    let mut starts_buf = vec![0.0f32; n];
    let mut net_dpsi = vec![0.0f32; n];
    let mut net_vx = vec![0.0f32; n];
    let mut commands = vec![Command::default(); n];
    let mut active = vec![false; n];
    let mut out = vec![BodyStep::default(); n];
    let mut labels = vec![0.0f32; n];
    let mut heading = vec![0.0f32; n];
    let max_steps = (cfg.time_limit_s / dt).round().max(1.0) as u32;
    let (noise_std, noise_rho) = match &plan.demo {
        Some((o, _)) if o.command_noise_rad > 0.0 => {
            (o.command_noise_rad, (-dt / o.command_noise_time_s.max(dt)).exp())
        }
        _ => (0.0, 0.0),
    };

    loop {
        // Refill idle envs from the episode set.
        for i in 0..n {
            if slots[i].is_some() || next >= setups.len() {
                continue;
            }
            let s = &setups[next];
            let obs = fleet.reset(i, &s.layout, s.noise_seed)?;
            if let Some(tc) = &plan.teacher {
                let err = |source| EvalError::Teacher { task: s.task, seed: s.seed, episode: s.episode, source };
                match &mut teachers[i] {
                    Some(t) => t.reset(&s.layout).map_err(err)?,
                    None => teachers[i] = Some(Teacher::new(tc.clone(), &s.layout).map_err(err)?),
                }
            }
            let spec = EpisodeSpec {
                start: [s.layout.spawn.x, s.layout.spawn.y],
                goal: s.layout.goal,
                commanded_speed_mps: s.v_cmd,
                route_length_m: s.route_length_m,
            };
            let metrics = EpisodeMetrics::new(&cfg.metrics, spec).map_err(|source| EvalError::Episode {
                what: "spec",
                task: s.task,
                seed: s.seed,
                episode: s.episode,
                source,
            })?;
            let goal_body = world_to_body(obs.pose, s.layout.goal);
            let mut dr = GoalIntegrator::new();
            dr.reset(goal_body, obs.pose.yaw);
            let coin = (mix(s.noise_seed ^ 0xda66e4) >> 40) as f32 / (1u64 << 24) as f32;
            let student_drives = student.is_some_and(|st| coin < st.drive_prob);
            slots[i] = Some(Slot {
                setup: next,
                metrics,
                steps: 0,
                path: vec![[obs.pose.x, obs.pose.y]],
                obs,
                dr_true: dr,
                dr_pred: dr,
                start: true,
                student: student_drives,
                noise: 0.0,
                rng: rand::SeedableRng::seed_from_u64(mix(s.noise_seed ^ 0x0d1e)),
            });
            next += 1;
        }
        if slots.iter().all(Option::is_none) {
            break;
        }

        // Teacher labels and heading commands.
        for i in 0..n {
            let (Some(slot), Some(teacher)) = (&slots[i], &mut teachers[i]) else { continue };
            if plan.teacher.is_none() {
                continue;
            }
            let s = &setups[slot.setup];
            let decision = TeacherInput::from_stacked(slot.obs.pose, &slot.obs.obstacle_rays, s.layout.goal, None)
                .and_then(|input| teacher.step(&input))
                .map_err(|source| EvalError::Teacher { task: s.task, seed: s.seed, episode: s.episode, source })?;
            labels[i] = decision.label;
            heading[i] = decision.heading_command;
        }

        // The planner batch (evaluated planner or DAgger student).
        if let (Some(p), Some(b)) = (net, net_builder) {
            for i in 0..n {
                let row = &mut obs_buf[i * net_dim..(i + 1) * net_dim];
                match &slots[i] {
                    Some(slot) => {
                        let s = &setups[slot.setup];
                        let o = &slot.obs;
                        match b.variant() {
                            ObsVariant::DeadReckoning => b.write(o.pose.yaw, &o.joint_vel, &o.rays, slot.dr_pred.goal_body(), row)?,
                            ObsVariant::Odometry => b.write(
                                o.pose.yaw,
                                &[o.v_body[0], o.v_body[1], o.yaw_rate],
                                &o.rays,
                                world_to_body(o.pose, s.layout.goal),
                                row,
                            )?,
                        }
                        starts_buf[i] = if slot.start { 1.0 } else { 0.0 };
                    }
                    None => {
                        row.fill(0.0);
                        starts_buf[i] = 1.0;
                    }
                }
            }
            let obs_t = Tensor::from_slice(&obs_buf).reshape([n as i64, net_dim as i64]);
            let starts_t = Tensor::from_slice(&starts_buf);
            let h = hidden.as_ref().map_or_else(|| p.initial_state(n), Tensor::shallow_clone);
            let step = tch::no_grad(|| p.step(&obs_t, &h, &starts_t));
            net_dpsi = lpnav_model::to_f32_vec(&step.dpsi.to_kind(Kind::Float))?;
            if let Some(vx) = &step.vx {
                net_vx = lpnav_model::to_f32_vec(vx)?;
            }
            hidden = Some(step.hidden);
        }

        // Demo rows of this step (before the step: o_lp at t, label at t).
        if let (Some(rec), Some(_)) = (&mut recorder, &demo_sink) {
            for i in 0..n {
                let Some(slot) = &slots[i] else { continue };
                let s = &setups[slot.setup];
                let odom_goal = world_to_body(slot.obs.pose, s.layout.goal);
                rec.record(i, &slot.obs, slot.dr_true.goal_body(), odom_goal, labels[i], slot.start, slot.student)?;
            }
        }

        // Commands.
        for i in 0..n {
            active[i] = slots[i].is_some();
            let Some(slot) = &mut slots[i] else {
                commands[i] = Command::default();
                continue;
            };
            let s = &setups[slot.setup];
            let dpsi = match plan.steering {
                Steering::KeyGoal => body_bearing(slot.obs.pose, s.layout.goal),
                Steering::Planner(_) => net_dpsi[i],
                Steering::Teacher if slot.student => net_dpsi[i],
                Steering::Teacher if noise_std > 0.0 => {
                    // Stationary OU process: std noise_std, correlation time tau.
                    slot.noise = noise_rho * slot.noise + noise_std * (1.0 - noise_rho * noise_rho).sqrt() * normal(&mut slot.rng);
                    heading[i] + slot.noise
                }
                Steering::Teacher => heading[i],
            };
            commands[i] = Command { dpsi, speed: s.v_cmd };
        }

        fleet.step(&commands, &active, &mut out)?;
        if let (Some(rec), Some((sink, stats))) = (&mut recorder, &mut demo_sink) {
            rec.end_step(*sink, stats)?;
        }

        // Integrate, score, end episodes.
        for i in 0..n {
            let Some(slot) = &mut slots[i] else { continue };
            let s = &setups[slot.setup];
            let o = out[i].clone();
            slot.dr_true.step(o.v_body[0], o.pose.yaw, dt);
            slot.dr_pred.step(if net.is_some() { net_vx[i] } else { o.v_body[0] }, o.pose.yaw, dt);
            slot.steps += 1;
            slot.start = false;
            let time_s = slot.steps as f32 * dt;
            let pos = [o.pose.x, o.pose.y];
            let d = distance(pos, s.layout.goal);
            let reached = d < cfg.goal_radius_m && !o.hard_collision;
            slot.metrics.step(&EpisodeStep {
                time_s,
                pos,
                goal_distance_m: d,
                braking: o.filter.braking,
                contact_brush: o.contact_brush,
                hard_collision: o.hard_collision,
                reached,
            });
            let done = reached || o.hard_collision || o.fell || slot.steps >= max_steps;
            if slot.steps % cfg.path_every_steps.max(1) == 0 || done {
                slot.path.push(pos);
            }
            slot.obs = o;
            if done {
                if let Some((_, stats)) = &mut demo_sink {
                    stats.labelled_steps += slot.steps as usize;
                    stats.student_episodes += usize::from(slot.student);
                }
                let record = EpisodeRecord {
                    task: s.task,
                    condition: plan.condition,
                    seed: s.seed,
                    episode: s.episode,
                    body: body.to_string(),
                    layout: s.layout.clone(),
                    result: slot.metrics.finish(),
                    path: std::mem::take(&mut slot.path),
                };
                on_finish(slot.setup, record);
                if let Some(bar) = progress {
                    bar.inc(1);
                }
                slots[i] = None;
            }
        }
    }
    if let (Some(rec), Some((sink, stats))) = (&mut recorder, &mut demo_sink) {
        rec.flush(*sink, stats)?;
    }
    Ok(())
}
