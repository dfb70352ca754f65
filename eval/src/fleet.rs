//! A batch of bodies steered by `(dpsi, v*)` commands: the proxy body now,
//! the MuJoCo G1 with a frozen backbone later. The rollout engine only sees
//! this trait, so every condition runs identically on either body.
//!
//! Contract: [`NavFleet::reset`] places one env onto a layout and returns
//! its observation at time zero (a fresh ray reading, at rest);
//! [`NavFleet::step`] applies one command per env for one policy step
//! (the safety filter, when on, runs inside the body against the held
//! rays, as on the robot) and returns what the step produced. Envs whose
//! `active` flag is off may be stepped or not; their output is ignored.
//!
//! A `G1Fleet` would wrap `lpnav_sim::env::VecEnv` plus a frozen backbone:
//! `reset` needs an env reset onto a given layout, `step` sets each env's
//! command with `G1Env::update_command(Some(cmd))`, runs the backbone on the
//! batch of actor observations and steps the physics; the DR joint
//! velocities are the `DR_JOINTS` entries of the robot state. Building a G1
//! env costs ~0.1 s, hence [`NavFleet::set_safety_filter`] instead of a new
//! fleet per condition.
use crate::error::EvalError;
use lpnav_nav::proxy::{GaitConfig, ProxyBody, ProxyStep, GAIT_JOINTS};
use lpnav_nav::raygrid::RayFrame;
use lpnav_nav::NavConfig;
use lpnav_proto::layout::{LayoutSpec, Pose2};
use lpnav_proto::messages::{Command, FilterState};

/// What one env reports after a reset or a step.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyStep {
    /// Planar pose (world); `yaw` is what the IMU reports.
    pub pose: Pose2,
    /// Planar body-frame velocity [vx, vy], m/s (odometry).
    pub v_body: [f32; 2],
    /// Yaw rate, rad/s.
    pub yaw_rate: f32,
    /// The held normalised ToF frame (front, left, right).
    pub rays: RayFrame,
    /// `rays` without the ground returns: what the teacher's route gate reads.
    pub obstacle_rays: RayFrame,
    /// `rays` is a new sensor reading.
    pub fresh_rays: bool,
    /// The command after the safety filter (what the body tracked).
    pub filtered: Command,
    /// The safety filter's state this step.
    pub filter: FilterState,
    /// Hip-pitch and knee velocities (left hip, left knee, right hip, right knee), rad/s.
    pub joint_vel: [f32; GAIT_JOINTS],
    /// Body or foot touched an obstacle below hard-collision level.
    pub contact_brush: bool,
    /// Termination-level collision.
    pub hard_collision: bool,
    /// The body fell (G1 only; the proxy cannot fall).
    pub fell: bool,
}

impl Default for BodyStep {
    fn default() -> Self {
        Self {
            pose: Pose2::default(),
            v_body: [0.0; 2],
            yaw_rate: 0.0,
            rays: [1.0; 192],
            obstacle_rays: [1.0; 192],
            fresh_rays: false,
            filtered: Command::default(),
            filter: FilterState::default(),
            joint_vel: [0.0; GAIT_JOINTS],
            contact_brush: false,
            hard_collision: false,
            fell: false,
        }
    }
}

impl From<&ProxyStep> for BodyStep {
    fn from(s: &ProxyStep) -> Self {
        Self {
            pose: s.pose,
            v_body: s.v_body,
            yaw_rate: s.yaw_rate,
            rays: s.rays,
            obstacle_rays: s.obstacle_rays,
            fresh_rays: s.fresh_rays,
            filtered: s.filtered,
            filter: s.filter,
            joint_vel: s.joint_vel,
            contact_brush: s.contact_brush,
            hard_collision: s.hard_collision,
            fell: false,
        }
    }
}

/// A batch of bodies steered by heading-speed commands.
pub trait NavFleet {
    /// Number of envs.
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// `"proxy"` or `"g1"` (stored in every episode record).
    fn body(&self) -> &'static str;
    /// Policy step, s.
    fn dt(&self) -> f32;
    /// Switches the command-side safety filter of every env (the "no
    /// safety filter" ablation) without rebuilding the bodies.
    fn set_safety_filter(&mut self, enabled: bool) -> Result<(), EvalError>;
    /// Puts env `env` at the layout's spawn, at rest, with `noise_seed`
    /// seeding its sensor (and gait) noise; returns the time-zero observation.
    fn reset(&mut self, env: usize, layout: &LayoutSpec, noise_seed: u64) -> Result<BodyStep, EvalError>;
    /// One policy step of every active env under `commands` (one per env).
    fn step(&mut self, commands: &[Command], active: &[bool], out: &mut [BodyStep]) -> Result<(), EvalError>;
}

/// N proxy bodies, each on its own layout.
#[derive(Debug, Clone)]
pub struct ProxyFleet {
    bodies: Vec<ProxyBody>,
    layouts: Vec<LayoutSpec>,
    dt: f32,
}

impl ProxyFleet {
    /// `n` proxies with the navigation config's sensors, filter and proxy
    /// dynamics, the given gait, stepping `dt` seconds per policy step.
    pub fn new(n: usize, nav: &NavConfig, gait: &GaitConfig, dt: f32) -> Result<Self, EvalError> {
        nav.validate()?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(EvalError::Config { field: "policy_dt_s".into(), reason: format!("{dt} must be positive") });
        }
        let mut bodies = Vec::with_capacity(n);
        for _ in 0..n {
            let mut b = ProxyBody::new(nav)?;
            b.set_gait(gait.clone())?;
            bodies.push(b);
        }
        let empty = LayoutSpec {
            family: lpnav_proto::layout::LayoutFamily::Flat,
            seed: 0,
            bounds: [-1.0, -1.0, 1.0, 1.0],
            obstacles: Vec::new(),
            spawn: Pose2::default(),
            goal: [0.0, 0.0],
        };
        Ok(Self { bodies, layouts: vec![empty; n], dt })
    }

    pub fn bodies(&self) -> &[ProxyBody] {
        &self.bodies
    }
}

impl NavFleet for ProxyFleet {
    fn len(&self) -> usize {
        self.bodies.len()
    }

    fn body(&self) -> &'static str {
        "proxy"
    }

    fn dt(&self) -> f32 {
        self.dt
    }

    fn set_safety_filter(&mut self, enabled: bool) -> Result<(), EvalError> {
        for b in &mut self.bodies {
            b.set_safety_filter(enabled)?;
        }
        Ok(())
    }

    fn reset(&mut self, env: usize, layout: &LayoutSpec, noise_seed: u64) -> Result<BodyStep, EvalError> {
        let n = self.bodies.len();
        let (Some(body), Some(slot)) = (self.bodies.get_mut(env), self.layouts.get_mut(env)) else {
            return Err(EvalError::Fleet { body: "proxy", reason: format!("env {env} out of range (fleet of {n})") });
        };
        slot.clone_from(layout);
        body.reseed(noise_seed);
        body.reset(layout.spawn);
        // A zero-length step takes time zero's reading without moving, so
        // the first command already sees the scene.
        let s = body.step(Command::default(), slot, 0.0);
        Ok(BodyStep::from(&s))
    }

    fn step(&mut self, commands: &[Command], active: &[bool], out: &mut [BodyStep]) -> Result<(), EvalError> {
        let n = self.bodies.len();
        if commands.len() != n || active.len() != n || out.len() != n {
            return Err(EvalError::Fleet {
                body: "proxy",
                reason: format!(
                    "batch of {n} envs got {} commands, {} active flags, {} outputs",
                    commands.len(),
                    active.len(),
                    out.len()
                ),
            });
        }
        for i in 0..n {
            if active[i] {
                let s = self.bodies[i].step(commands[i], &self.layouts[i], self.dt);
                out[i] = BodyStep::from(&s);
            }
        }
        Ok(())
    }
}
