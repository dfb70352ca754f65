//! The MuJoCo G1 behind [`NavFleet`]: N training-world envs, each placed on
//! the evaluator's layouts, walked by a frozen backbone. The heading-speed
//! command overrides the env's own driver (`G1Env::update_command`), the
//! env's safety filter runs after it, exactly as in training and deployment.
//! The env's own episode logic is neutralised (no goal termination, a time
//! limit far beyond any evaluation episode): the rollout engine decides
//! when an episode ends; falls and hard collisions are reported to it.
use crate::error::EvalError;
use crate::fleet::{BodyStep, NavFleet};
use lpnav_model::{ActorCritic, BackboneActorCritic};
use lpnav_nav::proxy::GAIT_JOINTS;
use lpnav_proto::messages::EpisodeEnd;
use lpnav_proto::layout::LayoutSpec;
use lpnav_proto::messages::Command;
use lpnav_sim::env::{Driver, EnvConfig, G1Env};
use std::path::Path;
use tch::{Device, Kind, Tensor};

/// The G1 env settings of an evaluation config: its sensors, filter,
/// metrics, layouts and teacher; training defaults for the robot.
pub fn env_config(cfg: &crate::config::PipelineConfig) -> EnvConfig {
    EnvConfig {
        nav: cfg.nav.clone(),
        layouts: cfg.layouts.clone(),
        teacher: cfg.teacher.clone(),
        nav_speed_mps: cfg.speed_range_mps,
        ..EnvConfig::default()
    }
}

/// N G1 envs and the frozen backbone that walks them.
pub struct G1Fleet {
    envs: Vec<G1Env>,
    backbone: BackboneActorCritic,
    dr_joints: Vec<usize>,
    obs_dim: usize,
    obs: Vec<f32>,
    hard_force_n: f64,
    dt: f32,
}

fn fleet_err(reason: impl std::fmt::Display) -> EvalError {
    EvalError::Fleet { body: "g1", reason: reason.to_string() }
}

impl G1Fleet {
    /// `n` envs on `env_cfg` (its navigation config decides sensors and
    /// filter) walked by the backbone in `backbone_path` (a weights file or
    /// a PPO checkpoint; refused when its observation layout differs).
    pub fn new(n: usize, env_cfg: &EnvConfig, backbone_path: &Path) -> Result<Self, EvalError> {
        let (backbone, _version) = lpnav_deploy::weights::load_backbone(backbone_path).map_err(fleet_err)?;
        let mut cfg = env_cfg.clone();
        cfg.driver = Driver::TrainingCommand;
        cfg.nav.termination.end_on_goal = false;
        // The evaluator's time limit governs; the env's must never fire first.
        cfg.nav.termination.time_limit_s = 1.0e6;
        let model = lpnav_sim::scene::load_training_model(cfg.obstacle_pool, &lpnav_sim::scene::default_cache_dir())
            .map_err(fleet_err)?;
        let envs = (0..n).map(|i| G1Env::new(&model, &cfg, i)).collect::<Result<Vec<_>, _>>().map_err(fleet_err)?;
        let dr_joints = envs.first().map(|e| e.dr_joint_indices()).unwrap_or_default();
        if !envs.is_empty() && dr_joints.len() != GAIT_JOINTS {
            return Err(fleet_err(format!("found {} of the {GAIT_JOINTS} DR joints in the model", dr_joints.len())));
        }
        let obs_dim = lpnav_sim::obs::backbone_actor().dim();
        Ok(Self {
            envs,
            backbone,
            dr_joints,
            obs_dim,
            obs: vec![0.0; n * obs_dim],
            hard_force_n: cfg.nav.termination.hard_collision_force_n as f64,
            dt: cfg.policy_dt(),
        })
    }

    fn observe(&self, env: usize) -> BodyStep {
        let e = &self.envs[env];
        let s = e.state();
        let (_, filtered, filter) = e.command();
        let mut joint_vel = [0.0f32; GAIT_JOINTS];
        for (k, &j) in self.dr_joints.iter().enumerate() {
            joint_vel[k] = s.joint_vel[j] as f32;
        }
        BodyStep {
            pose: e.pose(),
            v_body: [s.lin_vel_body[0] as f32, s.lin_vel_body[1] as f32],
            yaw_rate: s.ang_vel_body[2] as f32,
            rays: *e.rays(),
            obstacle_rays: *e.obstacle_rays(),
            fresh_rays: false,
            filtered,
            filter,
            joint_vel,
            contact_brush: s.body_obstacle_contact || s.foot_obstacle_contact,
            hard_collision: s.obstacle_force > self.hard_force_n,
            fell: false,
        }
    }
}

impl NavFleet for G1Fleet {
    fn len(&self) -> usize {
        self.envs.len()
    }
    fn body(&self) -> &'static str {
        "g1"
    }
    fn dt(&self) -> f32 {
        self.dt
    }
    fn set_safety_filter(&mut self, enabled: bool) -> Result<(), EvalError> {
        for e in &mut self.envs {
            e.set_safety_filter(enabled).map_err(fleet_err)?;
        }
        Ok(())
    }
    fn reset(&mut self, env: usize, layout: &LayoutSpec, _noise_seed: u64) -> Result<BodyStep, EvalError> {
        let e = self.envs.get_mut(env).ok_or_else(|| fleet_err(format!("no env {env}")))?;
        e.reset_onto(layout, None).map_err(fleet_err)?;
        let mut out = self.observe(env);
        out.fresh_rays = true;
        Ok(out)
    }
    fn step(&mut self, commands: &[Command], active: &[bool], out: &mut [BodyStep]) -> Result<(), EvalError> {
        let n = self.envs.len();
        if commands.len() != n || active.len() != n || out.len() != n {
            return Err(fleet_err(format!(
                "batch of {n} envs got {} commands, {} flags, {} outputs",
                commands.len(),
                active.len(),
                out.len()
            )));
        }
        let d = self.obs_dim;
        for (i, e) in self.envs.iter_mut().enumerate() {
            e.update_command(Some(commands[i]));
            e.write_actor_obs(&mut self.obs[i * d..(i + 1) * d]);
        }
        let x = Tensor::from_slice(&self.obs).reshape([n as i64, d as i64]).to_kind(Kind::Float).to_device(Device::Cpu);
        let actions = tch::no_grad(|| self.backbone.act_deterministic(&x));
        let actions = lpnav_model::to_f32_vec(&actions)?;
        let a = actions.len() / n.max(1);
        for i in 0..n {
            if !active[i] {
                continue;
            }
            let before = self.envs[i].rays().to_owned();
            self.envs[i].step(&actions[i * a..(i + 1) * a]).map_err(fleet_err)?;
            match self.envs[i].take_finished() {
                // The env reset itself; report the ending, not the new spawn.
                Some(f) => {
                    out[i].fell = f.summary.end == EpisodeEnd::Fall;
                    out[i].hard_collision |= f.summary.end == EpisodeEnd::HardCollision;
                }
                None => {
                    out[i] = self.observe(i);
                    out[i].fresh_rays = *self.envs[i].rays() != before;
                }
            }
        }
        Ok(())
    }
}
