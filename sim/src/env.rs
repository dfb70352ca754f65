//! One G1 env and the batched [`VecEnv`] that actors, the evaluator and the
//! deploy sim-robot step.
//!
//! A policy step is: PD targets from the action, `decimation` physics steps,
//! the state read once, terminations, reward terms, episode metrics, then
//! the next command (the training command source, straight-at-goal R1, or a
//! caller's override such as a teacher or the learned planner) passed
//! through the shared safety filter against the 12 Hz-held rays.
use crate::layouts::{self, LayoutConfig, ObstaclePool};
use crate::obs::{self, HEIGHT_SCAN};
use crate::randomize::{DomainRandomization, Randomizer};
use crate::robot::{RobotConfig, G1};
use crate::state::RobotState;
use crate::tof::TofCaster;
use lpnav_mujoco::{Data, Model};
use lpnav_nav::angles::{body_bearing, distance};
use lpnav_nav::command::{CommandSource, VelocityCurriculum};
use lpnav_nav::metrics::{EpisodeMetrics, EpisodeResult, EpisodeSpec, EpisodeStep};
use lpnav_nav::raygrid::{RayFrame, RayGeometry, RaySensor};
use lpnav_nav::reward::{RewardManager, RewardState, RewardSums, RewardTerm};
use lpnav_nav::safety::{BrushTracker, SafetyFilter};
use lpnav_nav::termination::{is_truncation, Termination, TerminationInput};
use lpnav_nav::{NavConfig, NavRng};
use lpnav_proto::layout::{LayoutFamily, LayoutSpec, Pose2};
use lpnav_proto::messages::{Command, EpisodeEnd, EpisodeSummary, FilterState};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// Who produces the heading-speed command when the caller does not override it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Driver {
    /// The training command source (circular or fixed sequence, eq. 3).
    #[default]
    TrainingCommand,
    /// R1: heading straight at the layout's key goal at the commanded speed.
    GoalSeeking,
    /// The paper's curriculum stage 2 (A-star-guided visual
    /// generalisation): the A-star waypoint teacher with its route-shaping
    /// gate (`[env.teacher]`) steers toward the layout's goal around its
    /// obstacles, at the episode's speed. The backbone still sees only
    /// (dpsi, v*), so obstacles enter its rays while the teacher keeps the
    /// commands reachable. Should the teacher fail on a layout, the episode
    /// heads straight at the goal (counted by [`G1Env::teacher_failures`]).
    Teacher,
}

/// Everything one env needs. Defaults follow the paper and mjlab.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// Physics timestep, s: 200 Hz, as mjlab.
    pub physics_dt: f64,
    /// Physics steps per policy step: 4 gives the paper's 50 Hz policy.
    pub decimation: u32,
    /// Obstacle boxes pre-allocated in the model; layouts use up to this many.
    pub obstacle_pool: usize,
    /// Gait clock period for the phase feature b_t, s. 0.8 s is a natural
    /// G1 walking stride (two steps).
    pub gait_period_s: f32,
    /// Layout family generated at reset.
    pub family: LayoutFamily,
    /// Who commands heading and speed.
    pub driver: Driver,
    /// Commanded speed range for navigation episodes, m/s (the paper's open
    /// wall approaches at 0.5-1.2 m/s).
    pub nav_speed_mps: [f32; 2],
    /// Spacing of the critic's height-scan grid, m.
    pub height_scan_spacing_m: f32,
    /// Base seed; env i of a batch uses seed + i.
    pub seed: u64,
    pub robot: RobotConfig,
    pub layouts: LayoutConfig,
    pub nav: NavConfig,
    /// The A-star teacher's grid and route settings: they define the
    /// nominal route length L_obj of navigation episodes and which layouts
    /// count as reachable.
    pub teacher: lpnav_teacher::TeacherConfig,
    /// Per-episode physics, start-pose and push randomisation (all off by
    /// default; see [`crate::randomize`]).
    pub randomization: DomainRandomization,
    /// Shares of a batch's envs on another family and driver, e.g. a
    /// quarter on obstacle layouts under the teacher while the rest keep
    /// the flat circular command: curriculum stages side by side, so a new
    /// stage does not make the policy forget the last. Empty: every env
    /// runs `family` and `driver`.
    pub mix: Vec<EnvShare>,
}

/// A share of the envs of every batch with their own family and driver.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvShare {
    /// Fraction of each actor's envs, (0, 1]; rounded to whole envs.
    pub share: f32,
    pub family: LayoutFamily,
    pub driver: Driver,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            physics_dt: 0.005,
            decimation: 4,
            obstacle_pool: 16,
            gait_period_s: 0.8,
            family: LayoutFamily::Flat,
            driver: Driver::TrainingCommand,
            nav_speed_mps: [0.5, 1.2],
            height_scan_spacing_m: 0.1,
            seed: 0,
            robot: RobotConfig::default(),
            layouts: LayoutConfig::default(),
            nav: NavConfig::default(),
            teacher: lpnav_teacher::TeacherConfig::default(),
            randomization: DomainRandomization::default(),
            mix: Vec::new(),
        }
    }
}

impl EnvConfig {
    pub fn policy_dt(&self) -> f32 {
        (self.physics_dt * self.decimation as f64) as f32
    }

    /// Refuses a mix whose shares are not in (0, 1] or add up past 1.
    pub fn validate_mix(&self) -> Result<(), String> {
        let mut total = 0.0f32;
        for (i, m) in self.mix.iter().enumerate() {
            if !(m.share > 0.0 && m.share <= 1.0) {
                return Err(format!("env.mix[{i}].share = {}: must lie in (0, 1]", m.share));
            }
            total += m.share;
        }
        if total > 1.0 + 1e-6 {
            return Err(format!("env.mix shares add up to {total}: at most 1"));
        }
        Ok(())
    }

    /// The config env `index` of `n` runs: the mix's shares take the last
    /// envs of the batch, in the mix's order; the rest keep the main family
    /// and driver.
    pub fn for_env(&self, index: usize, n: usize) -> EnvConfig {
        let mut cfg = self.clone();
        let mut end = n;
        for m in &self.mix {
            let count = ((m.share * n as f32).round() as usize).min(end);
            if index >= end - count && index < end {
                cfg.family = m.family;
                cfg.driver = m.driver;
            }
            end -= count;
        }
        cfg
    }
}

#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error(transparent)]
    Scene(#[from] crate::scene::SceneError),
    #[error(transparent)]
    Robot(#[from] crate::robot::RobotError),
    #[error("config: {0}")]
    Config(#[from] lpnav_nav::ConfigError),
    #[error(transparent)]
    Pool(#[from] crate::layouts::PoolTooSmall),
    #[error("reward input: {0}")]
    Reward(#[from] lpnav_nav::InputError),
    #[error("copying the model failed (out of memory?)")]
    ModelCopy,
    #[error("config: {0}")]
    Setting(String),
    #[error("action for env {env} has {found} values, the G1 takes 29")]
    ActionSize { env: usize, found: usize },
}

/// What one policy step produced.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepInfo {
    pub reward: f32,
    /// The episode ended after this step (the env has already reset).
    pub done: bool,
    /// It ended by time-out (PPO bootstraps these).
    pub timeout: bool,
}

/// A finished episode: the summary actors publish and the paper's metrics.
#[derive(Debug, Clone)]
pub struct FinishedEpisode {
    pub summary: EpisodeSummary,
    pub metrics: EpisodeResult,
    pub layout_seed: u64,
}

/// One MuJoCo G1 env.
pub struct G1Env {
    cfg: EnvConfig,
    index: usize,
    model: Model,
    data: Data,
    g1: G1,
    pool: ObstaclePool,
    caster: TofCaster,
    sensor: RaySensor,
    filter: SafetyFilter,
    brush: BrushTracker,
    rewards: RewardManager,
    reward_out: lpnav_nav::reward::RewardOutput,
    sums: RewardSums,
    termination: Termination,
    command_source: Box<dyn CommandSource + Send>,
    /// The stage-2 teacher (`Driver::Teacher` only), replanned per episode.
    teacher: Option<lpnav_teacher::Teacher>,
    teacher_failures: u64,
    randomizer: Randomizer,
    rng: NavRng,
    layout: LayoutSpec,
    layout_seed: u64,
    /// L_obj of this episode's layout (None: straight line).
    route_length: Option<f32>,
    episode: u64,
    state: RobotState,
    targets: Vec<f64>,
    last_action: Vec<f32>,
    action: Vec<f32>,
    joint_limits: Vec<[f32; 2]>,
    /// f32 copies of the joint state for the reward terms (reused buffers).
    joint_pos_f32: Vec<f32>,
    joint_vel_f32: Vec<f32>,
    /// q0 in f32 and the per-joint posture widths, for the reward terms.
    joint_pos_nominal_f32: Vec<f32>,
    posture_sigma: Vec<f32>,
    /// Height of the feet's body origins at the nominal standing pose, m:
    /// the zero of the swing-height term.
    foot_rest_z: f32,
    /// Command before and after the safety filter, and the filter's state.
    raw_cmd: Command,
    cmd: Command,
    filter_state: FilterState,
    nav_speed: f32,
    steps: u32,
    time_s: f32,
    metrics: EpisodeMetrics,
    tracking_sum: f32,
    /// Critic observation of the state the last time-out ended in.
    pub terminal_critic_obs: Vec<f32>,
    finished: Option<FinishedEpisode>,
}

fn f32s(v: [f64; 3]) -> [f32; 3] {
    v.map(|x| x as f32)
}

impl G1Env {
    /// An env on its own copy of `base` (the compiled training model).
    pub fn new(base: &Model, cfg: &EnvConfig, index: usize) -> Result<Self, EnvError> {
        cfg.nav.validate()?;
        cfg.randomization.validate("env.randomization").map_err(EnvError::Setting)?;
        let mut model = base.try_clone().ok_or(EnvError::ModelCopy)?;
        model.set_timestep(cfg.physics_dt);
        let g1 = G1::configure(&mut model, &cfg.robot)?;
        let randomizer = Randomizer::new(&model, &g1, &cfg.randomization);
        let pool = ObstaclePool::find(&model);
        let geometry = RayGeometry::new(&cfg.nav.sensors.grid, &cfg.nav.sensors.mounts);
        let caster = TofCaster::from_geometry(&geometry, cfg.nav.sensors.grid.range_m).with_floor(cfg.nav.sensors.floor.returns);
        let rewards = RewardManager::new(cfg.nav.reward.clone())?;
        let sums = RewardSums::new(&rewards);
        let data = Data::new(&model);
        let seed = cfg.seed.wrapping_add(index as u64);
        let mut env = G1Env {
            index,
            sensor: RaySensor::new(&cfg.nav.sensors)?,
            filter: SafetyFilter::new(cfg.nav.safety.clone(), &cfg.nav.sensors.grid)?,
            brush: BrushTracker::new(&cfg.nav.metrics.brush)?,
            reward_out: lpnav_nav::reward::RewardOutput { total: 0.0, terms: vec![0.0; rewards.term_names().len()] },
            rewards,
            sums,
            termination: Termination::new(cfg.nav.termination.clone())?,
            command_source: cfg.nav.command.build()?,
            teacher: None,
            teacher_failures: 0,
            randomizer,
            rng: NavRng::seed_from_u64(seed),
            layout: layouts::generate(&cfg.layouts, cfg.family, seed),
            layout_seed: seed,
            route_length: None,
            episode: 0,
            state: RobotState::default(),
            targets: vec![0.0; 29],
            last_action: vec![0.0; 29],
            action: vec![0.0; 29],
            joint_limits: g1.limits.iter().map(|l| [l[0] as f32, l[1] as f32]).collect(),
            joint_pos_f32: vec![0.0; 29],
            joint_vel_f32: vec![0.0; 29],
            joint_pos_nominal_f32: g1.q0.iter().map(|&q| q as f32).collect(),
            posture_sigma: g1
                .joint_names
                .iter()
                .map(|name| lpnav_nav::reward::posture_sigma(name, &cfg.nav.reward.params))
                .collect(),
            foot_rest_z: 0.0,
            raw_cmd: Command::default(),
            cmd: Command::default(),
            filter_state: FilterState::default(),
            nav_speed: 1.0,
            steps: 0,
            time_s: 0.0,
            metrics: EpisodeMetrics::new(
                &cfg.nav.metrics,
                EpisodeSpec { start: [0.0, 0.0], goal: [1.0, 0.0], commanded_speed_mps: 1.0, route_length_m: None },
            )?,
            tracking_sum: 0.0,
            terminal_critic_obs: vec![0.0; obs::backbone_critic().dim()],
            finished: None,
            cfg: cfg.clone(),
            model,
            data,
            g1,
            pool,
            caster,
        };
        // The swing-height zero comes from the exact nominal pose, before any
        // start-pose noise of the first episode.
        env.g1.reset_pose(&env.model, &mut env.data, 0.0, 0.0, 0.0);
        env.foot_rest_z = env.g1.feet.iter().map(|&f| env.data.xpos(f)[2] as f32).fold(f32::INFINITY, f32::min);
        env.reset()?;
        Ok(env)
    }

    /// Starts a new episode: a fresh layout (seeded by env index and
    /// episode count), the nominal pose at the spawn, new command.
    pub fn reset(&mut self) -> Result<(), EnvError> {
        let stride = 1_000_003u64; // distinct layout streams per env
        self.layout_seed = self.cfg.seed.wrapping_add(self.index as u64).wrapping_add(stride.wrapping_mul(self.episode));
        self.episode += 1;
        let (layout, route_length) = layouts::generate_reachable(&self.cfg.layouts, self.cfg.family, self.layout_seed, &self.cfg.teacher);
        self.start_episode(layout, route_length)
    }

    /// Starts an episode on a given layout (the evaluator's scenes) and
    /// takes the first ToF reading, so the planner sees the scene at t = 0.
    pub fn reset_onto(&mut self, layout: &LayoutSpec, route_length: Option<f32>) -> Result<(), EnvError> {
        self.episode += 1;
        self.layout_seed = layout.seed;
        self.start_episode(layout.clone(), route_length)?;
        let (model, data, state, caster) = (&self.model, &self.data, &self.state, &self.caster);
        let (boxes, geoms) = (&self.layout.obstacles, &self.pool.geoms);
        let (base_z, rot) = (state.base_pos[2] as f32, lpnav_nav::raygrid::rotation_from_row_major(&state.base_rot));
        self.sensor.observe_posed(0.0, &mut self.rng, base_z, &rot, |out| caster.cast(model, data, state.base_pos, &state.base_rot, boxes, geoms, out));
        self.update_command(None);
        Ok(())
    }

    /// Switches the command-side safety filter (the evaluation's "no safety
    /// filter" ablation) without rebuilding the env.
    pub fn set_safety_filter(&mut self, enabled: bool) -> Result<(), EnvError> {
        let cfg = lpnav_nav::safety::SafetyFilterConfig { enabled, ..self.cfg.nav.safety.clone() };
        self.filter = SafetyFilter::new(cfg.clone(), &self.cfg.nav.sensors.grid)?;
        self.cfg.nav.safety = cfg;
        Ok(())
    }

    /// Actuator indices of the DR planner's joints (`obs::DR_JOINTS` order).
    pub fn dr_joint_indices(&self) -> Vec<usize> {
        obs::DR_JOINTS.iter().filter_map(|name| self.g1.joint_names.iter().position(|j| j == name)).collect()
    }

    fn start_episode(&mut self, layout: LayoutSpec, route_length: Option<f32>) -> Result<(), EnvError> {
        self.layout = layout;
        self.route_length = route_length;
        let sp = self.layout.spawn;
        self.randomizer.randomize_model(&mut self.model, &mut self.rng);
        self.g1.reset_pose(&self.model, &mut self.data, sp.x as f64, sp.y as f64, sp.yaw as f64);
        // The obstacles stand before the start is perturbed: a settled start
        // stands among them.
        self.pool.apply(&mut self.model, &mut self.data, &self.layout)?;
        self.randomizer.randomize_start(&mut self.model, &mut self.data, &self.g1, &mut self.rng);
        self.data.forward(&self.model);
        RobotState::read(&self.model, &self.data, &self.g1, &mut self.state);
        self.last_action.fill(0.0);
        self.action.fill(0.0);
        self.steps = 0;
        self.time_s = 0.0;
        self.tracking_sum = 0.0;
        self.sums = RewardSums::new(&self.rewards);
        self.sensor.reset();
        self.brush.reset();
        let [lo, hi] = self.cfg.nav_speed_mps;
        self.nav_speed = if hi > lo { self.rng.random_range(lo..hi) } else { lo };
        self.command_source.reset(&mut self.rng, sp);
        if self.cfg.driver == Driver::Teacher {
            let ready = match &mut self.teacher {
                Some(t) => t.reset(&self.layout).is_ok(),
                None => lpnav_teacher::Teacher::new(self.cfg.teacher.clone(), &self.layout)
                    .map(|t| self.teacher = Some(t))
                    .is_ok(),
            };
            if !ready {
                self.teacher_failures += 1;
            }
        }
        let spec = EpisodeSpec {
            start: [sp.x, sp.y],
            goal: self.layout.goal,
            commanded_speed_mps: self.nav_speed,
            route_length_m: self.route_length,
        };
        self.metrics = EpisodeMetrics::new(&self.cfg.nav.metrics, spec)?;
        self.update_command(None);
        Ok(())
    }

    pub fn pose(&self) -> Pose2 {
        Pose2 { x: self.state.base_pos[0] as f32, y: self.state.base_pos[1] as f32, yaw: self.state.yaw as f32 }
    }
    pub fn layout(&self) -> &LayoutSpec {
        &self.layout
    }
    pub fn state(&self) -> &RobotState {
        &self.state
    }
    /// The 12 Hz-held normalised rays (front, left, right).
    pub fn rays(&self) -> &RayFrame {
        self.sensor.held()
    }
    /// The held rays without their ground returns: what the safety filter
    /// and the teacher's route gate read.
    pub fn obstacle_rays(&self) -> &RayFrame {
        self.sensor.held_obstacles()
    }
    /// Command before the safety filter, after it, and the filter's state.
    /// The ToF caster and pool geoms (for tests that compare casting paths).
    pub fn tof(&self) -> (&TofCaster, &[usize]) {
        (&self.caster, &self.pool.geoms)
    }
    pub fn command(&self) -> (Command, Command, FilterState) {
        (self.raw_cmd, self.cmd, self.filter_state)
    }
    pub fn nav_speed(&self) -> f32 {
        self.nav_speed
    }
    pub fn model(&self) -> &Model {
        &self.model
    }
    pub fn data(&self) -> &Data {
        &self.data
    }
    pub fn episode_time(&self) -> f32 {
        self.time_s
    }
    /// The nominal obstacle-aware route length L_obj of this episode (the
    /// teacher's A-star length; None where the straight line is the route).
    pub fn route_length(&self) -> Option<f32> {
        self.route_length
    }

    /// The command the backbone receives next: `raw` overrides the driver
    /// (teacher, planner); the safety filter always runs after it.
    pub fn update_command(&mut self, raw: Option<Command>) {
        let raw = raw.unwrap_or_else(|| match self.cfg.driver {
            Driver::TrainingCommand => self.command_source.update(self.pose(), 0.0, &mut self.rng),
            Driver::GoalSeeking => Command { dpsi: body_bearing(self.pose(), self.layout.goal), speed: self.nav_speed },
            Driver::Teacher => self.teacher_command(),
        });
        let (cmd, state) = self.filter.filter(raw, self.sensor.held_obstacles());
        self.raw_cmd = raw;
        self.cmd = cmd;
        self.filter_state = state;
    }

    /// The stage-2 teacher's heading (straight at the goal if it failed).
    fn teacher_command(&mut self) -> Command {
        let pose = self.pose();
        let straight = Command { dpsi: body_bearing(pose, self.layout.goal), speed: self.nav_speed };
        let Some(teacher) = &mut self.teacher else { return straight };
        let vx = Some(self.state.lin_vel_body[0] as f32);
        let step = lpnav_teacher::TeacherInput::from_stacked(pose, self.sensor.held_obstacles(), self.layout.goal, vx)
            .and_then(|input| teacher.step(&input));
        match step {
            Ok(out) => Command { dpsi: out.heading_command, speed: self.nav_speed },
            Err(_) => {
                self.teacher_failures += 1;
                straight
            }
        }
    }

    /// Who commands this env (its share of the mix, or the main driver).
    pub fn driver(&self) -> Driver {
        self.cfg.driver
    }

    /// Teacher resets and steps that failed (`Driver::Teacher`): each one
    /// fell back to heading straight at the goal.
    pub fn teacher_failures(&self) -> u64 {
        self.teacher_failures
    }

    /// Caps training-command speeds (the velocity curriculum's level).
    pub fn set_max_speed(&mut self, v_max: f32) {
        self.command_source.set_max_speed(v_max);
    }

    /// Takes the episode that ended in the last step, if one did.
    pub fn take_finished(&mut self) -> Option<FinishedEpisode> {
        self.finished.take()
    }

    /// One policy step with normalised action `action` (29 values).
    pub fn step(&mut self, action: &[f32]) -> Result<StepInfo, EnvError> {
        if action.len() != 29 {
            return Err(EnvError::ActionSize { env: self.index, found: action.len() });
        }
        let dt = self.cfg.policy_dt();
        // A NaN action would poison MuJoCo's state: hold the nominal pose instead.
        for (a, &x) in self.action.iter_mut().zip(action) {
            *a = if x.is_finite() { x.clamp(-1.0, 1.0) } else { 0.0 };
        }
        self.g1.targets(&self.action, &mut self.targets);
        self.data.ctrl_mut().copy_from_slice(&self.targets);
        self.randomizer.maybe_push(&mut self.data, &mut self.rng);
        for _ in 0..self.cfg.decimation {
            self.data.step(&self.model);
        }
        let diverged = self.data.diverged();
        if !diverged {
            RobotState::read(&self.model, &self.data, &self.g1, &mut self.state);
        }
        self.steps += 1;
        // From the step count, not a running sum: 250 x 0.02 must be exactly 5 s.
        self.time_s = self.steps as f32 * dt;
        let pose = self.pose();
        let goal_distance = distance([pose.x, pose.y], self.layout.goal);
        let nav_task = self.cfg.driver != Driver::TrainingCommand || self.cfg.nav.termination.end_on_goal;
        let end = if diverged {
            Some(EpisodeEnd::Fall)
        } else {
            self.termination.check(&TerminationInput {
                base_height_m: self.state.base_pos[2] as f32,
                projected_gravity_b: f32s(self.state.projected_gravity),
                max_obstacle_force_n: self.state.obstacle_force as f32,
                max_penetration_m: self.state.obstacle_penetration as f32,
                elapsed_s: self.time_s,
                goal_distance_m: nav_task.then_some(goal_distance),
            })
        };
        let failed = matches!(end, Some(EpisodeEnd::Fall | EpisodeEnd::HardCollision));
        for (i, (&q, &qd)) in self.state.joint_pos.iter().zip(&self.state.joint_vel).enumerate() {
            self.joint_pos_f32[i] = q as f32;
            self.joint_vel_f32[i] = qd as f32;
        }
        let (jp, jv) = (&self.joint_pos_f32, &self.joint_vel_f32);
        let rs = RewardState {
            base_lin_vel_b: f32s(self.state.lin_vel_body),
            yaw_rate: self.state.ang_vel_body[2] as f32,
            projected_gravity_b: f32s(self.state.projected_gravity),
            command: self.cmd,
            joint_pos: jp,
            joint_vel: jv,
            joint_limits: &self.joint_limits,
            last_action: &self.last_action,
            action: &self.action,
            foot_contact: self.state.foot_contact,
            foot_vel_w: self.state.foot_vel_w.map(f32s),
            foot_force_w: self.state.foot_force_w.map(f32s),
            body_obstacle_force_n: if self.state.body_obstacle_contact { self.state.obstacle_force as f32 } else { 0.0 },
            terminated: failed,
            dt,
            joint_pos_nominal: &self.joint_pos_nominal_f32,
            posture_sigma: &self.posture_sigma,
            gait_phase: (self.time_s / self.cfg.gait_period_s).rem_euclid(1.0),
            foot_height_m: self.g1.feet.map(|f| self.data.xpos(f)[2] as f32 - self.foot_rest_z),
        };
        if diverged {
            self.reward_out.terms.fill(0.0);
            self.reward_out.total = 0.0;
        } else {
            self.reward_out.total = self.rewards.compute_into(&rs, &mut self.reward_out.terms)?;
        }
        let reward = self.reward_out.total;
        self.sums.add(&self.reward_out);
        self.tracking_sum += RewardTerm::TrackGoalVelocity.raw(&rs, &self.rewards.config().params);
        let braking = self.brush.update(self.filter_state.braking);
        self.metrics.step(&EpisodeStep {
            time_s: self.time_s,
            pos: [pose.x, pose.y],
            goal_distance_m: goal_distance,
            braking,
            contact_brush: self.state.body_obstacle_contact || self.state.foot_obstacle_contact,
            hard_collision: end == Some(EpisodeEnd::HardCollision),
            reached: goal_distance < self.cfg.nav.termination.goal_radius_m,
        });
        self.last_action.copy_from_slice(&self.action);
        let info = StepInfo { reward, done: end.is_some(), timeout: end.is_some_and(is_truncation) };
        match end {
            Some(end) => {
                if info.timeout {
                    let mut buf = std::mem::take(&mut self.terminal_critic_obs);
                    self.write_critic_obs(&mut buf);
                    self.terminal_critic_obs = buf;
                }
                self.finished = Some(FinishedEpisode {
                    summary: EpisodeSummary {
                        length_steps: self.steps,
                        total_reward: self.sums.total(),
                        end,
                        reward_terms: self.sums.take(),
                        // Mean goal-velocity tracking kernel over the
                        // episode, in [0, 1] (drives the velocity curriculum).
                        tracking_score: self.tracking_sum / self.steps.max(1) as f32,
                        family: self.cfg.family,
                    },
                    metrics: self.metrics.finish(),
                    layout_seed: self.layout_seed,
                });
                self.reset()?;
            }
            None => {
                let (model, data, state, caster) = (&self.model, &self.data, &self.state, &self.caster);
                let (boxes, geoms) = (&self.layout.obstacles, &self.pool.geoms);
                let (base_z, rot) = (state.base_pos[2] as f32, lpnav_nav::raygrid::rotation_from_row_major(&state.base_rot));
                self.sensor.observe_posed(dt, &mut self.rng, base_z, &rot, |out| caster.cast(model, data, state.base_pos, &state.base_rot, boxes, geoms, out));
                self.update_command(None);
            }
        }
        Ok(info)
    }

    fn write_common(&self, out: &mut [f32]) -> usize {
        let s = &self.state;
        let inputs = obs::BackboneInputs {
            ang_vel_body: s.ang_vel_body,
            projected_gravity: s.projected_gravity,
            command: self.cmd,
            joint_pos: &s.joint_pos,
            q0: &self.g1.q0,
            joint_vel: &s.joint_vel,
            last_action: &self.last_action,
            gait_phase: 2.0 * std::f32::consts::PI * self.time_s / self.cfg.gait_period_s,
            rays: self.sensor.held(),
        };
        obs::write_backbone_actor(&inputs, out)
    }

    /// o_ll into `out` (len = `obs::backbone_actor().dim()`).
    pub fn write_actor_obs(&self, out: &mut [f32]) {
        self.write_common(out);
    }

    /// The critic's observation into `out` (len = `obs::backbone_critic().dim()`).
    pub fn write_critic_obs(&self, out: &mut [f32]) {
        let mut k = self.write_common(out);
        // Yaw-aligned height scan: base height above the ground under each
        // grid point. Obstacles are boxes on a plane, so the ground height is
        // analytic (what a downward mj_ray would return, at a fraction of the cost).
        let (sy, cy) = (self.state.yaw as f32).sin_cos();
        let (nx, ny) = HEIGHT_SCAN;
        let h = self.cfg.height_scan_spacing_m;
        let bz = self.state.base_pos[2] as f32;
        // Only boxes whose footprint comes within the scan's half-diagonal
        // can lie under a scan point.
        let reach = h * (((nx * nx + ny * ny) as f32).sqrt() / 2.0) + 0.01;
        let base_xy = [self.state.base_pos[0] as f32, self.state.base_pos[1] as f32];
        let near: Vec<&lpnav_proto::layout::BoxObstacle> =
            self.layout.obstacles.iter().filter(|o| o.signed_distance(base_xy) <= reach).collect();
        for i in 0..nx {
            for j in 0..ny {
                let lx = (i as f32 - (nx - 1) as f32 / 2.0) * h;
                let ly = (j as f32 - (ny - 1) as f32 / 2.0) * h;
                let p = [
                    self.state.base_pos[0] as f32 + cy * lx - sy * ly,
                    self.state.base_pos[1] as f32 + sy * lx + cy * ly,
                ];
                let ground = near
                    .iter()
                    .filter(|o| o.signed_distance(p) <= 0.0)
                    .map(|o| o.height)
                    .fold(0.0f32, f32::max);
                out[k] = bz - ground;
                k += 1;
            }
        }
        for v in self.state.lin_vel_body {
            out[k] = v as f32;
            k += 1;
        }
        for c in self.state.foot_contact {
            out[k] = c as u8 as f32;
            k += 1;
        }
    }
}

/// N envs stepped in one call, with flat observation buffers.
pub struct VecEnv {
    pub envs: Vec<G1Env>,
    pub obs_dim: usize,
    pub critic_dim: usize,
    /// [N, obs_dim] after the last step.
    pub obs: Vec<f32>,
    /// [N, critic_dim] after the last step.
    pub critic_obs: Vec<f32>,
    pub rewards: Vec<f32>,
    pub dones: Vec<bool>,
    pub timeouts: Vec<bool>,
    /// Episodes finished during the last step, with their env index.
    pub finished: Vec<(usize, FinishedEpisode)>,
    pub curriculum: VelocityCurriculum,
    /// Promote the curriculum from this batch's own episodes (standalone
    /// use). Off when a learner owns the curriculum and sends its state
    /// ([`adopt_curriculum`](Self::adopt_curriculum)).
    pub local_curriculum: bool,
}

impl VecEnv {
    pub fn new(base: &Model, cfg: &EnvConfig, n: usize) -> Result<Self, EnvError> {
        cfg.validate_mix().map_err(EnvError::Setting)?;
        let envs = (0..n).map(|i| G1Env::new(base, &cfg.for_env(i, n), i)).collect::<Result<Vec<_>, _>>()?;
        let (obs_dim, critic_dim) = (obs::backbone_actor().dim(), obs::backbone_critic().dim());
        let mut v = VecEnv {
            envs,
            obs_dim,
            critic_dim,
            obs: vec![0.0; n * obs_dim],
            critic_obs: vec![0.0; n * critic_dim],
            rewards: vec![0.0; n],
            dones: vec![false; n],
            timeouts: vec![false; n],
            finished: vec![],
            curriculum: VelocityCurriculum::new(cfg.nav.command.curriculum.clone())?,
            local_curriculum: true,
        };
        v.apply_speed_cap();
        v.write_obs();
        Ok(v)
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Steps every env with its row of `actions` ([N, 29]) and refreshes
    /// the observation buffers. Callers that override commands call
    /// [`G1Env::update_command`] and then [`write_obs`](Self::write_obs).
    pub fn step(&mut self, actions: &[f32]) -> Result<(), EnvError> {
        let n = self.envs.len();
        if actions.len() != 29 * n {
            return Err(EnvError::ActionSize { env: 0, found: actions.len() / n.max(1) });
        }
        self.finished.clear();
        let mut promoted = false;
        for (i, env) in self.envs.iter_mut().enumerate() {
            let info = env.step(&actions[29 * i..29 * i + 29])?;
            self.rewards[i] = info.reward;
            self.dones[i] = info.done;
            self.timeouts[i] = info.timeout;
            if let Some(f) = env.take_finished() {
                if self.local_curriculum {
                    promoted |= self.curriculum.record_episode(f.summary.tracking_score);
                }
                self.finished.push((i, f));
            }
        }
        if promoted {
            self.apply_speed_cap();
        }
        self.write_obs();
        Ok(())
    }

    /// Takes a curriculum state decided elsewhere (the learner's, or a
    /// checkpoint's) and stops promoting locally. A state whose level the
    /// configured levels lack is refused and nothing changes.
    pub fn adopt_curriculum(&mut self, state: lpnav_nav::command::VelocityCurriculumState) -> Result<(), EnvError> {
        self.curriculum = VelocityCurriculum::from_state(self.curriculum.config().clone(), state)?;
        self.local_curriculum = false;
        self.apply_speed_cap();
        Ok(())
    }

    /// The curriculum's speed cap for every env, from its next command
    /// sample on.
    fn apply_speed_cap(&mut self) {
        let v = self.curriculum.v_max();
        self.envs.iter_mut().for_each(|e| e.set_max_speed(v));
    }

    pub fn write_obs(&mut self) {
        let (o, c) = (self.obs_dim, self.critic_dim);
        for (i, env) in self.envs.iter().enumerate() {
            env.write_actor_obs(&mut self.obs[i * o..(i + 1) * o]);
            env.write_critic_obs(&mut self.critic_obs[i * c..(i + 1) * c]);
        }
    }
}

impl G1Env {
    /// One telemetry record of this env's current step (the same message a
    /// deployed robot publishes).
    pub fn telemetry(&self, step: u64, backbone_version: u64, planner_version: u64, compute_us: f32) -> lpnav_proto::messages::Telemetry {
        let s = &self.state;
        let pose = self.pose();
        let goal_body = lpnav_nav::angles::world_to_body(pose, self.layout.goal);
        let (raw, _, _) = self.command();
        lpnav_proto::messages::Telemetry {
            time_s: self.time_s as f64,
            step,
            base_pos: f32s(s.base_pos),
            base_quat: s.base_quat.map(|v| v as f32),
            base_lin_vel: f32s(s.lin_vel_body),
            base_ang_vel: f32s(s.ang_vel_body),
            yaw: pose.yaw,
            cmd_goal: raw,
            cmd_planner: raw,
            cmd_filtered: self.cmd,
            filter: self.filter_state,
            rays: self.sensor.held().to_vec(),
            goal_body,
            goal_world: self.layout.goal,
            contact_brush: s.body_obstacle_contact || s.foot_obstacle_contact,
            hard_collision: s.obstacle_force as f32 > self.cfg.nav.termination.hard_collision_force_n,
            foot_contacts: s.foot_contact,
            backbone_version,
            planner_version,
            loop_compute_us: compute_us,
            loop_period_us: self.cfg.policy_dt() * 1e6,
            mode: "train".into(),
        }
    }
}
