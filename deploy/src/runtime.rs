//! The 50 Hz control loop of the paper's inference interface (Fig. 1):
//!
//! ```text
//! state + rays + goal ─▶ goal controller (R1: heading at the goal)
//!                     ─▶ local planner (overwrites the heading only; optional)
//!                     ─▶ safety filter (always on)
//!                     ─▶ frozen backbone ─▶ joint targets + PD gains ─▶ robot
//! ```
//!
//! Around it: the damping mode on a fall or tilt (latched: kp = 0, damping
//! only), a stop when the streamed goal goes stale, weights that may be
//! swapped live (refused when their observation layout differs), and one
//! telemetry message per step on `lpnav/<source>/telemetry/<stream>`.
//!
//! It fails safe: a state reading of the wrong shape or with NaN is refused
//! (an error naming the field), an invalid or stale ray frame stops the
//! robot through the safety filter, and every way out of the loop (an
//! error, Ctrl-C or a signal, the end of a run, dropping the runtime)
//! commands the robot's safe-stop (damping).
use crate::config::DeployConfig;
use crate::goal::{GoalLimits, GoalRefusal, GoalSource, GoalState, GoalTracker};
use crate::planner::PlannerDriver;
use crate::robot::{JointCommand, Robot, RobotError, RobotReading};
use crate::timing::{LoopStats, TimingSummary};
use crate::weights::{check_layout, WeightsError};
use lpnav_bus::{Publisher, Subscriber, SubscriberStats};
use lpnav_model::{ActorCritic, BackboneActorCritic, NamedState};
use lpnav_nav::angles::{body_bearing, distance, world_to_body};
use lpnav_nav::safety::SafetyFilter;
use lpnav_proto::layout::Pose2;
use lpnav_proto::messages::{Command, FilterState, NavGoal, Telemetry, WeightsUpdate};
use lpnav_sim::obs::{self, BackboneInputs};
use lpnav_sim::robot::G1;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tch::{Device, Kind, Tensor};

/// The G1's joint table as the loop needs it (actuator order).
#[derive(Debug, Clone, PartialEq)]
pub struct JointTable {
    pub q0: Vec<f64>,
    pub action_scale: Vec<f64>,
    pub kp: Vec<f64>,
    pub kd: Vec<f64>,
}

impl JointTable {
    /// The table of the configured G1 model: the same numbers for the sim
    /// robot and the real one (the menagerie's joint order is Unitree's
    /// motor order, see [`crate::unitree`]).
    pub fn from_g1(g1: &G1) -> Self {
        Self { q0: g1.q0.clone(), action_scale: g1.action_scale.clone(), kp: g1.kp.clone(), kd: g1.kd.clone() }
    }
    pub fn len(&self) -> usize {
        self.q0.len()
    }
    pub fn is_empty(&self) -> bool {
        self.q0.is_empty()
    }
}

/// What the loop is doing.
#[derive(Debug, Clone, PartialEq)]
pub enum Mode {
    /// Moving to the nominal pose on stiff servos before the backbone
    /// engages (`[stand_up]`); this much robot time is left.
    StandingUp { left_s: f64 },
    /// Following the goal.
    Walk,
    /// At the goal: standing.
    Arrived,
    /// No goal yet: standing.
    NoGoal,
    /// The streamed goal is older than the timeout: standing.
    Stale { age_s: f64 },
    /// Fall or tilt: joints limp with damping only, until restart.
    Damping { reason: String },
}

impl Mode {
    /// The telemetry `mode` string.
    pub fn label(&self) -> String {
        match self {
            Mode::StandingUp { left_s } => format!("standing up ({left_s:.1} s left)"),
            Mode::Walk => "walk".into(),
            Mode::Arrived => "arrived".into(),
            Mode::NoGoal => "stopped (no goal)".into(),
            Mode::Stale { age_s } => format!("stopped (stale command, {age_s:.2} s old)"),
            Mode::Damping { reason } => format!("damping ({reason})"),
        }
    }
}

/// Errors that end a run.
#[derive(Debug, thiserror::Error)]
pub enum DeployError {
    #[error(transparent)]
    Robot(#[from] RobotError),
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error("the backbone has {found} actions, the robot {expected} joints")]
    ActionSize { expected: usize, found: usize },
    #[error("inference: {0}")]
    Inference(String),
    #[error("the robot reports no odometry: the goal-following controllers need a pose estimate")]
    NoOdometry,
}

/// The Zenoh side of the loop (each part optional: a bench runs without).
#[derive(Default)]
pub struct RuntimeIo {
    pub telemetry: Option<Publisher<Telemetry>>,
    pub goals: Option<Subscriber<NavGoal>>,
    pub weights: Option<Subscriber<WeightsUpdate>>,
}

/// Counters of a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RuntimeCounters {
    pub steps: u64,
    pub goals_received: u64,
    pub weights_applied: u64,
    pub weights_refused: u64,
    pub telemetry_sent: u64,
    pub telemetry_errors: u64,
    /// Steps spent standing because the goal was stale.
    pub stale_steps: u64,
    /// Bus goals refused (out of order, stamped in the future, not finite).
    pub goals_refused: u64,
    /// Steps the safety filter stopped the robot for an invalid or stale ray frame.
    pub ray_fault_steps: u64,
    /// The last ray-frame fault, as the filter names it.
    pub last_ray_fault: Option<String>,
    /// Why the robot was safe-stopped (damping), once it was.
    pub safe_stop: Option<String>,
    /// The reason of the last refused weights update.
    pub last_refusal: Option<String>,
}

/// How a run ends.
#[derive(Debug, Clone)]
pub struct RunSummary {
    pub counters: RuntimeCounters,
    pub timing: TimingSummary,
    pub final_mode: Mode,
    pub robot_time_s: f64,
    pub distance_to_goal_m: Option<f32>,
    /// What the goal subscriber dropped before the runtime saw it
    /// (undecodable, another run, lost), when goals come from the bus.
    pub goal_stream: Option<SubscriberStats>,
    /// The same for the followed weights.
    pub weights_stream: Option<SubscriberStats>,
}

/// One line naming what a subscriber dropped, `None` if it dropped nothing.
fn stream_drops(what: &str, s: &SubscriberStats) -> Option<String> {
    let mut parts: Vec<String> = s.decode_errors.iter().map(|(class, n)| format!("{n} {class}")).collect();
    if s.foreign_run > 0 {
        parts.push(format!("{} of another run", s.foreign_run));
    }
    if s.missing > 0 {
        parts.push(format!("{} lost in transit", s.missing));
    }
    if s.restarts > 0 {
        parts.push(format!("{} sequence restarts", s.restarts));
    }
    (!parts.is_empty()).then(|| format!("  {what} stream: {} delivered; dropped {}", s.delivered, parts.join(", ")))
}

impl std::fmt::Display for RunSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let c = &self.counters;
        writeln!(f, "deploy: {} steps, {:.1} s robot time, final mode `{}`", c.steps, self.robot_time_s, self.final_mode.label())?;
        if let Some(d) = self.distance_to_goal_m {
            writeln!(f, "  distance to goal: {d:.2} m")?;
        }
        writeln!(
            f,
            "  telemetry sent {} (errors {}), goals received {} / refused {}, weights applied {} / refused {}, stale steps {}",
            c.telemetry_sent, c.telemetry_errors, c.goals_received, c.goals_refused, c.weights_applied, c.weights_refused, c.stale_steps
        )?;
        for (what, stats) in [("goal", &self.goal_stream), ("weights", &self.weights_stream)] {
            if let Some(line) = stats.as_ref().and_then(|s| stream_drops(what, s)) {
                writeln!(f, "{line}")?;
            }
        }
        if c.ray_fault_steps > 0 {
            writeln!(f, "  ray-frame faults stopped the robot for {} steps (last: {})", c.ray_fault_steps, c.last_ray_fault.as_deref().unwrap_or("-"))?;
        }
        if let Some(why) = &c.safe_stop {
            writeln!(f, "  safe stop: damping commanded ({why})")?;
        }
        write!(f, "{}", self.timing)
    }
}

/// Options of [`Runtime::run`].
#[derive(Debug, Clone, Copy, Default)]
pub struct RunOptions {
    /// Stop after this much robot time, s (None: until `stop`).
    pub duration_s: Option<f64>,
    /// Pace steps to the wall clock (always for a real robot; for the sim
    /// robot when others watch or record it).
    pub realtime: bool,
}

/// The stand-up in progress.
#[derive(Debug, Clone)]
struct StandUp {
    /// Joint positions at its first step (empty until then).
    from: Vec<f64>,
    elapsed_s: f64,
}

impl StandUp {
    /// Joint targets `elapsed_s` into a stand-up of `seconds`: a smoothstep
    /// from `from` to `q0` over the first half, then `q0`.
    fn targets(&self, q0: &[f64], seconds: f64) -> Vec<f64> {
        let x = (self.elapsed_s / (0.5 * seconds).max(1e-9)).clamp(0.0, 1.0);
        let w = x * x * (3.0 - 2.0 * x);
        self.from.iter().zip(q0).map(|(&a, &b)| a + w * (b - a)).collect()
    }
}

/// The deploy runtime around one robot.
pub struct Runtime<R: Robot> {
    cfg: DeployConfig,
    robot: R,
    joints: JointTable,
    backbone: BackboneActorCritic,
    backbone_version: u64,
    planner: Option<PlannerDriver>,
    filter: SafetyFilter,
    goal: GoalTracker,
    io: RuntimeIo,
    obs: Vec<f32>,
    rays: Vec<f32>,
    /// `rays` without its ground returns (for the reading's attitude and
    /// base height): what the safety filter reads.
    obstacle_rays: [f32; 192],
    /// Ray directions of the configured mounts, for the ground ranges.
    ray_geometry: lpnav_nav::raygrid::RayGeometry,
    last_action: Vec<f32>,
    /// The backbone's gait clock, s: it runs whenever the backbone does
    /// (standing too), as the training env's runs from the episode start;
    /// a clock frozen while standing is a phase the backbone never saw.
    gait_clock_s: f32,
    mode: Mode,
    stats: LoopStats,
    last_start: Option<Instant>,
    counters: RuntimeCounters,
    last_goal_distance: Option<f32>,
    /// Robot time of the newest ray frame (None: none yet).
    last_ray_frame_s: Option<f64>,
    /// The safe-stop has been commanded since the last step.
    stopped: bool,
    /// Set until the robot has stood up (robots that need it, `[stand_up]`).
    stand_up: Option<StandUp>,
}

impl<R: Robot> Runtime<R> {
    pub fn new(
        cfg: DeployConfig,
        robot: R,
        joints: JointTable,
        backbone: BackboneActorCritic,
        backbone_version: u64,
        goal: GoalSource,
        io: RuntimeIo,
    ) -> Result<Self, DeployError> {
        check_layout("in memory", &backbone.config().obs_layout)?;
        let actions = backbone.config().action_dim;
        if actions != joints.len() || robot.joint_names().len() != joints.len() {
            return Err(DeployError::ActionSize { expected: robot.joint_names().len(), found: actions });
        }
        let filter = SafetyFilter::new(cfg.nav.safety.clone(), &cfg.nav.sensors.grid)
            .map_err(|e| DeployError::Inference(format!("safety filter config: {e}")))?;
        if let Err(e) = lpnav_model::runtime::set_threads(cfg.torch_threads) {
            // libtorch fixes its inter-op pool on first use; inference still runs.
            eprintln!("lpnav deploy: torch threads not set to {}: {e}", cfg.torch_threads);
        }
        let stand_up =
            (robot.needs_stand_up() && cfg.stand_up.seconds > 0.0).then(|| StandUp { from: vec![], elapsed_s: 0.0 });
        Ok(Self {
            stand_up,
            goal: GoalTracker::new(
                goal,
                cfg.command_timeout_s,
                GoalLimits { max_speed_mps: cfg.max_goal_speed_mps, max_clock_skew_s: cfg.max_goal_clock_skew_s },
            ),
            stats: LoopStats::new(cfg.control_dt()),
            obs: vec![0.0; obs::backbone_actor().dim()],
            rays: vec![1.0; 3 * obs::RAY_ZONES],
            obstacle_rays: [1.0; 192],
            ray_geometry: lpnav_nav::raygrid::RayGeometry::new(&cfg.nav.sensors.grid, &cfg.nav.sensors.mounts),
            last_action: vec![0.0; joints.len()],
            cfg,
            robot,
            joints,
            backbone,
            backbone_version,
            planner: None,
            filter,
            io,
            gait_clock_s: 0.0,
            mode: Mode::NoGoal,
            last_start: None,
            counters: RuntimeCounters::default(),
            last_goal_distance: None,
            last_ray_frame_s: None,
            stopped: false,
        })
    }

    /// Puts the local planner between the goal controller and the filter.
    pub fn with_planner(mut self, planner: PlannerDriver) -> Self {
        self.planner = Some(planner);
        self
    }

    pub fn robot(&self) -> &R {
        &self.robot
    }
    pub fn mode(&self) -> &Mode {
        &self.mode
    }
    pub fn counters(&self) -> &RuntimeCounters {
        &self.counters
    }
    /// The goal subscriber's statistics (decode errors by class, other
    /// runs, losses), when goals come from the bus.
    pub fn goal_stream(&self) -> Option<SubscriberStats> {
        self.io.goals.as_ref().map(Subscriber::stats)
    }
    /// Refusals of bus goals by the goal tracker: (out of order, stamped in
    /// the future, non-finite, speed clamped).
    pub fn goal_refusals(&self) -> (u64, u64, u64, u64) {
        (self.goal.out_of_order, self.goal.from_the_future, self.goal.non_finite, self.goal.speed_clamped)
    }
    /// The gait clock the backbone sees, s (steps it ran x the control period).
    pub fn gait_clock_s(&self) -> f32 {
        self.gait_clock_s
    }
    pub fn backbone_version(&self) -> u64 {
        self.backbone_version
    }
    /// Lets one control period of robot time pass (what [`run`](Self::run)
    /// does between steps).
    pub fn advance(&mut self, dt: f64) -> Result<(), DeployError> {
        Ok(self.robot.advance(dt)?)
    }

    /// Applies a weights update, or refuses it (layout, shapes) and keeps
    /// the current weights: a running robot never loses its policy.
    pub fn offer_weights(&mut self, update: &WeightsUpdate) -> Result<u64, String> {
        let result = check_layout(&format!("update v{} of `{}`", update.version, update.policy), &update.obs_layout)
            .map_err(|e| e.to_string())
            .and_then(|()| self.backbone.load_weights_update(update).map_err(|e| e.to_string()));
        match result {
            Ok(v) => {
                self.backbone_version = v;
                self.counters.weights_applied += 1;
                Ok(v)
            }
            Err(e) => {
                self.counters.weights_refused += 1;
                self.counters.last_refusal = Some(e.clone());
                Err(e)
            }
        }
    }

    fn poll_bus(&mut self, pose: [f32; 3], now: Instant) {
        if let Some(goals) = &self.io.goals {
            while let Ok(Some(env)) = goals.try_recv() {
                self.counters.goals_received += 1;
                let wall_ns = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
                if let Err(why) = self.goal.on_message(&env.message, pose, now, wall_ns) {
                    self.counters.goals_refused += 1;
                    // The first refusal, then every 100th: a misconfigured
                    // sender at 10 Hz must not flood the log.
                    let of_kind = match why {
                        GoalRefusal::OutOfOrder => self.goal.out_of_order,
                        GoalRefusal::FromTheFuture { .. } => self.goal.from_the_future,
                        GoalRefusal::NonFinite => self.goal.non_finite,
                    };
                    if of_kind == 1 || of_kind % 100 == 0 {
                        eprintln!("lpnav deploy: refused goal from `{}` ({of_kind} of this kind so far): {why}", env.header.sender_id);
                    }
                }
            }
        }
        let mut updates = Vec::new();
        if let Some(weights) = &self.io.weights {
            while let Ok(Some(env)) = weights.try_recv() {
                updates.push(env.message);
            }
        }
        // Only the newest matters; older ones would be overwritten at once.
        if let Some(update) = updates.into_iter().max_by_key(|u| u.version) {
            if update.version > self.backbone_version {
                if let Err(e) = self.offer_weights(&update) {
                    eprintln!("lpnav deploy: refused weights: {e}");
                }
            }
        }
    }

    fn safety_mode(&self, s: &RobotReading) -> Option<Mode> {
        if let Mode::Damping { .. } = self.mode {
            return Some(self.mode.clone());
        }
        let g = s.projected_gravity;
        let tilt = (-g[2] / (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt().max(1e-9)).clamp(-1.0, 1.0).acos().to_degrees();
        if tilt > self.cfg.tilt_limit_deg {
            return Some(Mode::Damping { reason: format!("tilt {tilt:.0} deg > {:.0}", self.cfg.tilt_limit_deg) });
        }
        if let Some(o) = s.odometry {
            if o.base_pos[2] < self.cfg.min_base_height_m {
                return Some(Mode::Damping {
                    reason: format!("base height {:.2} m < {:.2}", o.base_pos[2], self.cfg.min_base_height_m),
                });
            }
        }
        None
    }

    fn infer(&mut self) -> Result<Vec<f32>, DeployError> {
        let x = Tensor::from_slice(&self.obs).reshape([1, self.obs.len() as i64]).to_kind(Kind::Float).to_device(Device::Cpu);
        let a = tch::no_grad(|| self.backbone.act_deterministic(&x));
        let a: Vec<f32> = lpnav_model::to_f32_vec(&a).map_err(|e| DeployError::Inference(e.to_string()))?;
        if a.len() != self.joints.len() {
            return Err(DeployError::ActionSize { expected: self.joints.len(), found: a.len() });
        }
        // A NaN action would command NaN targets: hold the nominal pose instead.
        Ok(a.into_iter().map(|v| if v.is_finite() { v.clamp(-1.0, 1.0) } else { 0.0 }).collect())
    }

    /// The newest frame with its ground returns removed, for the base's
    /// attitude now and its height (odometry's, else the nominal standing
    /// height: a real G1 reports no height; 5 cm of error moves the bottom
    /// row's ground line by 5%, inside the 10% tolerance).
    fn floor_free_rays(&self, s: &RobotReading) -> [f32; 192] {
        let mut frame = [1.0f32; 192];
        for (f, r) in frame.iter_mut().zip(&self.rays) {
            *f = *r;
        }
        let floor = &self.cfg.nav.sensors.floor;
        if !floor.returns {
            return frame;
        }
        let height = s.odometry.map(|o| o.base_pos[2]).filter(|z| z.is_finite() && *z > 0.0).unwrap_or(self.cfg.robot.base_height);
        let rot = lpnav_nav::raygrid::rotation_from_quat_wxyz(s.base_quat);
        let grid = &self.cfg.nav.sensors.grid;
        let floor_m = self.ray_geometry.floor_ranges(height as f32, &rot, grid.range_m);
        lpnav_nav::raygrid::obstacle_frame(&frame, &floor_m, grid, floor.tolerance_fraction)
    }

    /// One control step: read, decide, act, publish. Returns the step's
    /// telemetry (also published when a publisher is attached).
    pub fn step(&mut self) -> Result<Telemetry, DeployError> {
        let start = Instant::now();
        let period_us = self.last_start.map(|t| start.duration_since(t).as_secs_f32() * 1e6);
        self.last_start = Some(start);

        let s = self.robot.read_state()?;
        s.check(self.robot.name(), self.joints.len())?;
        if self.robot.read_rays(&mut self.rays)? {
            self.last_ray_frame_s = Some(s.time_s);
        }
        // Every step, for the attitude now (192 rays: a few microseconds).
        self.obstacle_rays = self.floor_free_rays(&s);
        // Robot time, so a sim run faster than real time ages frames as the robot does.
        let ray_age_s = self.last_ray_frame_s.map_or(f32::INFINITY, |t| (s.time_s - t) as f32);
        let odo = s.odometry.ok_or(DeployError::NoOdometry)?;
        let pose = Pose2 { x: odo.base_pos[0] as f32, y: odo.base_pos[1] as f32, yaw: s.yaw as f32 };
        let pose3 = [pose.x, pose.y, pose.yaw];
        self.poll_bus(pose3, start);

        let goal = self.goal.current(pose3, start);
        let (goal_world, goal_speed) = match goal {
            GoalState::Active { goal_world, speed } => (Some(goal_world), speed),
            _ => (None, 0.0),
        };
        self.last_goal_distance = goal_world.map(|g| distance([pose.x, pose.y], g));
        self.mode = match (self.safety_mode(&s), goal) {
            (Some(m), _) => m,
            (None, GoalState::None) => Mode::NoGoal,
            (None, GoalState::Stale { age_s }) => Mode::Stale { age_s },
            (None, GoalState::Active { goal_world, .. }) => {
                if distance([pose.x, pose.y], goal_world) < self.cfg.goal_radius_m {
                    Mode::Arrived
                } else {
                    Mode::Walk
                }
            }
        };
        if let Mode::Stale { .. } = self.mode {
            self.counters.stale_steps += 1;
        }
        let seconds = self.cfg.stand_up.seconds;
        if let (false, Some(up)) = (matches!(self.mode, Mode::Damping { .. }), &mut self.stand_up) {
            if up.from.is_empty() {
                up.from.clone_from(&s.joint_pos);
                eprintln!("lpnav deploy: standing up for {seconds} s before the backbone engages");
            }
            self.mode = Mode::StandingUp { left_s: (seconds - up.elapsed_s).max(0.0) };
        }

        // Goal controller (R1), then the planner's heading, then the filter.
        let cmd_goal = match (&self.mode, goal_world) {
            (Mode::Walk, Some(g)) => Command { dpsi: body_bearing(pose, g), speed: goal_speed },
            _ => Command { dpsi: 0.0, speed: 0.0 },
        };
        let cmd_planner = match (&mut self.planner, &self.mode, goal_world) {
            (Some(p), Mode::Walk, Some(g)) => {
                let dpsi = p.heading(&s, &self.rays, pose, g, self.cfg.control_dt() as f32)?;
                Command { dpsi, speed: cmd_goal.speed }
            }
            _ => cmd_goal,
        };
        let rays = &self.obstacle_rays;
        let (cmd_filtered, filter_state): (Command, FilterState) = self.filter.filter_aged(cmd_planner, rays, ray_age_s);
        if let Some(fault) = self.filter.frame_fault(rays, ray_age_s) {
            self.counters.ray_fault_steps += 1;
            let text = fault.to_string();
            if self.counters.ray_fault_steps == 1 || self.counters.ray_fault_steps % 500 == 0 {
                eprintln!("lpnav deploy: ray frame refused, speed 0 ({} steps so far): {text}", self.counters.ray_fault_steps);
            }
            self.counters.last_ray_fault = Some(text);
        }

        let command = if let Mode::Damping { .. } = self.mode {
            self.last_action.fill(0.0);
            JointCommand { q_target: s.joint_pos.clone(), kp: vec![0.0; self.joints.len()], kd: vec![self.cfg.damping_kd; self.joints.len()] }
        } else if let (Mode::StandingUp { .. }, Some(up)) = (&self.mode, &self.stand_up) {
            let [kp, kd] = self.cfg.stand_up.kp_kd;
            let n = self.joints.len();
            JointCommand { q_target: up.targets(&self.joints.q0, seconds), kp: vec![kp; n], kd: vec![kd; n] }
        } else {
            let inputs = BackboneInputs {
                ang_vel_body: s.ang_vel_body,
                projected_gravity: s.projected_gravity,
                command: cmd_filtered,
                joint_pos: &s.joint_pos,
                q0: &self.joints.q0,
                joint_vel: &s.joint_vel,
                last_action: &self.last_action,
                gait_phase: 2.0 * std::f32::consts::PI * self.gait_clock_s / self.cfg.gait_period_s,
                rays: &self.rays,
            };
            obs::check_backbone_inputs(&inputs, self.obs.len()).map_err(|e| DeployError::Inference(e.to_string()))?;
            obs::write_backbone_actor(&inputs, &mut self.obs);
            let action = self.infer()?;
            let q_target =
                (0..self.joints.len()).map(|i| self.joints.q0[i] + self.joints.action_scale[i] * action[i] as f64).collect();
            self.last_action.copy_from_slice(&action);
            JointCommand { q_target, kp: self.joints.kp.clone(), kd: self.joints.kd.clone() }
        };
        self.robot.send(&command)?;
        self.stopped = false;

        let compute_us = start.elapsed().as_secs_f32() * 1e6;
        let goal_w = goal_world.unwrap_or([pose.x, pose.y]);
        let q = s.base_quat;
        let telemetry = Telemetry {
            time_s: s.time_s,
            step: self.counters.steps,
            base_pos: odo.base_pos.map(|v| v as f32),
            base_quat: [q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32],
            base_lin_vel: odo.lin_vel_body.map(|v| v as f32),
            base_ang_vel: s.ang_vel_body.map(|v| v as f32),
            yaw: pose.yaw,
            cmd_goal,
            cmd_planner,
            cmd_filtered,
            filter: filter_state,
            rays: self.rays.clone(),
            goal_body: world_to_body(pose, goal_w),
            goal_world: goal_w,
            contact_brush: s.contact_brush,
            hard_collision: s.hard_collision,
            foot_contacts: s.foot_contacts,
            backbone_version: self.backbone_version,
            planner_version: self.planner.as_ref().map_or(0, |p| p.version()),
            loop_compute_us: compute_us,
            loop_period_us: period_us.unwrap_or((self.cfg.control_dt() * 1e6) as f32),
            mode: self.mode.label(),
        };
        if self.counters.steps % self.cfg.telemetry_every == 0 {
            if let Some(p) = &self.io.telemetry {
                match p.send(&telemetry) {
                    Ok(_) => self.counters.telemetry_sent += 1,
                    Err(e) => {
                        self.counters.telemetry_errors += 1;
                        eprintln!("lpnav deploy: telemetry not sent: {e}");
                    }
                }
            }
        }
        self.stats.record(start.elapsed().as_secs_f32() * 1e6, period_us);
        self.counters.steps += 1;
        match (&self.mode, &mut self.stand_up) {
            (Mode::Damping { .. }, _) => {}
            // The backbone's clock starts when it engages, as an episode's.
            (Mode::StandingUp { .. }, Some(up)) => {
                up.elapsed_s += self.cfg.control_dt();
                if up.elapsed_s >= seconds - 1e-9 {
                    self.stand_up = None;
                    eprintln!("lpnav deploy: stood up; the backbone takes over");
                }
            }
            _ => self.gait_clock_s += self.cfg.control_dt() as f32,
        }
        Ok(telemetry)
    }

    /// Commands the robot's safe-stop (damping) unless it is in force since
    /// the last step, and says so on stderr. The run loop calls it on every
    /// way out, and dropping the runtime does too.
    pub fn safe_stop(&mut self, why: &str) -> Result<(), DeployError> {
        if self.stopped {
            return Ok(());
        }
        self.robot.safe_stop(self.cfg.damping_kd)?;
        self.stopped = true;
        self.counters.safe_stop = Some(why.to_string());
        eprintln!("lpnav deploy: safe stop ({why}): robot `{}` in damping (kp 0, kd {})", self.robot.name(), self.cfg.damping_kd);
        Ok(())
    }

    /// Steps until the duration passes or `stop` is set, pacing to the wall
    /// clock when asked. However the loop ends (its end, `stop`, an error),
    /// the robot is safe-stopped before this returns.
    pub fn run(&mut self, opts: &RunOptions, stop: &AtomicBool, progress: Option<&indicatif::ProgressBar>) -> Result<RunSummary, DeployError> {
        let result = self.run_loop(opts, stop, progress);
        let why = match &result {
            Err(e) => format!("the loop ended on an error: {e}"),
            Ok(_) if stop.load(Ordering::Relaxed) => "stopped by a signal or Ctrl-C".to_string(),
            Ok(_) => "end of the run".to_string(),
        };
        let stopped = self.safe_stop(&why);
        match (result, stopped) {
            (Ok(mut summary), Ok(())) => {
                summary.counters.safe_stop = self.counters.safe_stop.clone();
                Ok(summary)
            }
            (Err(e), Err(stop_err)) => {
                eprintln!("lpnav deploy: the safe stop failed too: {stop_err}");
                Err(e)
            }
            (Err(e), Ok(())) => Err(e),
            (Ok(_), Err(stop_err)) => Err(stop_err),
        }
    }

    fn run_loop(&mut self, opts: &RunOptions, stop: &AtomicBool, progress: Option<&indicatif::ProgressBar>) -> Result<RunSummary, DeployError> {
        let dt = self.cfg.control_dt();
        let period = Duration::from_secs_f64(dt);
        let steps = opts.duration_s.map(|d| (d / dt).round() as u64);
        let mut next = Instant::now();
        let mut robot_time = 0.0;
        let mut k = 0u64;
        while !stop.load(Ordering::Relaxed) && steps.is_none_or(|n| k < n) {
            let t = self.step()?;
            self.advance(dt)?;
            robot_time = t.time_s + dt;
            k += 1;
            if let Some(pb) = progress {
                pb.set_position(k);
                if k % 10 == 0 {
                    let d = self.last_goal_distance.map_or("-".to_string(), |d| format!("{d:.2} m"));
                    pb.set_message(format!("{} | goal {d} | v {:.2} m/s | compute {:.0} us", self.mode.label(), t.base_lin_vel[0], t.loop_compute_us));
                }
            }
            if opts.realtime {
                next += period;
                let now = Instant::now();
                if next > now {
                    std::thread::sleep(next - now);
                } else if now - next > 5 * period {
                    // Far behind (a debugger, a stall): resynchronise rather than burst.
                    next = now;
                }
            }
        }
        Ok(RunSummary {
            counters: self.counters.clone(),
            timing: self.stats.summary(),
            final_mode: self.mode.clone(),
            robot_time_s: robot_time,
            distance_to_goal_m: self.last_goal_distance,
            goal_stream: self.goal_stream(),
            weights_stream: self.io.weights.as_ref().map(Subscriber::stats),
        })
    }
}

impl<R: Robot> Drop for Runtime<R> {
    fn drop(&mut self) {
        if let Err(e) = self.safe_stop("the runtime was dropped") {
            eprintln!("lpnav deploy: safe stop on drop failed: {e}");
        }
    }
}
