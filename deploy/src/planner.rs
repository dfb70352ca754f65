//! The distilled local planner at deployment (planner-free inference,
//! NoPP): it overwrites the heading of the goal command only; the speed
//! stays the operator's and the safety filter still runs after it. The
//! observation comes from the shared `lpnav_nav::planner_obs` builder, so
//! the evaluator, the demo-collecting actor and this runtime feed the GRU
//! the same numbers. The dead-reckoning variant integrates the goal offset
//! from its own v_x head; the odometry variant reads it from odometry.
use crate::robot::RobotReading;
use crate::runtime::DeployError;
use crate::weights::WeightsError;
use lpnav_model::weights::WeightsFileInfo;
use lpnav_model::{NamedState, PlannerConfig, PlannerGru, PlannerVariant, TensorFile};
use lpnav_nav::angles::world_to_body;
use lpnav_nav::planner_obs::{GoalIntegrator, ObsVariant, PlannerObsBuilder};
use lpnav_proto::layout::Pose2;
use std::path::Path;
use tch::{Device, Kind, Tensor};

/// The observation variant of a planner variant.
pub fn obs_variant(v: PlannerVariant) -> ObsVariant {
    match v {
        PlannerVariant::DeadReckoning => ObsVariant::DeadReckoning,
        PlannerVariant::Odometry => ObsVariant::Odometry,
    }
}

/// The GRU planner with its recurrent state and goal bookkeeping.
pub struct PlannerDriver {
    planner: PlannerGru,
    version: u64,
    builder: PlannerObsBuilder,
    dr_joints: Vec<usize>,
    obs: Vec<f32>,
    hidden: Tensor,
    /// The world goal the recurrent state belongs to (a new goal resets it).
    goal_world: Option<[f32; 2]>,
    integrator: GoalIntegrator,
    /// The v_x the DR head predicted last step, integrated at the next read.
    last_vx: f32,
    first_step: bool,
}

impl PlannerDriver {
    /// Wraps a planner; `joint_names` (actuator order) locate the DR joints.
    pub fn new(planner: PlannerGru, version: u64, joint_names: &[String]) -> Result<Self, WeightsError> {
        let variant = obs_variant(planner.config().variant);
        let expected = variant.fingerprint();
        if planner.config().obs_layout != expected {
            return Err(WeightsError::LayoutMismatch {
                source_name: format!("planner v{version}"),
                detail: crate::weights::describe_mismatch(&expected, &planner.config().obs_layout),
                expected,
                found: planner.config().obs_layout.clone(),
            });
        }
        let dr_joints: Vec<usize> = lpnav_sim::obs::DR_JOINTS
            .iter()
            .filter_map(|name| joint_names.iter().position(|j| j == name))
            .collect();
        if variant == ObsVariant::DeadReckoning && dr_joints.len() != lpnav_sim::obs::DR_JOINTS.len() {
            return Err(WeightsError::File {
                path: "robot".into(),
                reason: format!("the robot lacks the DR joints {:?}", lpnav_sim::obs::DR_JOINTS),
            });
        }
        let builder = PlannerObsBuilder::new(variant);
        Ok(Self {
            hidden: planner.initial_state(1),
            obs: vec![0.0; builder.dim()],
            planner,
            version,
            builder,
            dr_joints,
            goal_world: None,
            integrator: GoalIntegrator::new(),
            last_vx: 0.0,
            first_step: true,
        })
    }

    /// Loads a planner weights file (written by the distiller), refusing one
    /// whose observation layout differs from what this runtime builds.
    pub fn load(path: &Path, joint_names: &[String]) -> Result<Self, WeightsError> {
        let model_err = |source| WeightsError::Model { path: path.into(), source };
        let file = TensorFile::read(path).map_err(model_err)?;
        let info = WeightsFileInfo::from_file(path, &file).map_err(model_err)?;
        let config: PlannerConfig = serde_json::from_str(&info.config_json)
            .map_err(|e| WeightsError::File { path: path.into(), reason: format!("planner config: {e}") })?;
        let expected = obs_variant(config.variant).fingerprint();
        if info.obs_layout != expected {
            return Err(WeightsError::LayoutMismatch {
                source_name: path.display().to_string(),
                detail: crate::weights::describe_mismatch(&expected, &info.obs_layout),
                expected,
                found: info.obs_layout,
            });
        }
        let mut planner = PlannerGru::new(config, Device::Cpu).map_err(model_err)?;
        planner.load_tensor_file(path, &file).map_err(model_err)?;
        Self::new(planner, info.version, joint_names)
    }

    pub fn version(&self) -> u64 {
        self.version
    }
    pub fn variant(&self) -> ObsVariant {
        self.builder.variant()
    }

    /// The heading for this step, rad, given the robot's reading, the held
    /// rays, its pose estimate and the world goal.
    pub fn heading(&mut self, s: &RobotReading, rays: &[f32], pose: Pose2, goal_world: [f32; 2], dt: f32) -> Result<f32, DeployError> {
        let yaw = s.yaw as f32;
        let new_goal = self.goal_world != Some(goal_world);
        if new_goal {
            // A new goal starts a new recurrent episode from the true offset.
            self.goal_world = Some(goal_world);
            self.integrator.reset(world_to_body(pose, goal_world), yaw);
            self.hidden = self.planner.initial_state(1);
            self.first_step = true;
        } else {
            self.integrator.step(self.last_vx, yaw, dt);
        }
        let (nu, goal_body): (Vec<f32>, [f32; 2]) = match self.builder.variant() {
            ObsVariant::DeadReckoning => {
                (self.dr_joints.iter().map(|&j| s.joint_vel[j] as f32).collect(), self.integrator.goal_body())
            }
            ObsVariant::Odometry => {
                let v = s.odometry.map(|o| o.lin_vel_body).ok_or(DeployError::NoOdometry)?;
                (vec![v[0] as f32, v[1] as f32, s.ang_vel_body[2] as f32], world_to_body(pose, goal_world))
            }
        };
        self.builder
            .write(yaw, &nu, rays, goal_body, &mut self.obs)
            .map_err(|e| DeployError::Inference(format!("planner observation: {e}")))?;
        let x = Tensor::from_slice(&self.obs).reshape([1, self.obs.len() as i64]).to_kind(Kind::Float);
        let starts = Tensor::from_slice(&[if self.first_step { 1.0f32 } else { 0.0 }]);
        let out = tch::no_grad(|| self.planner.step(&x, &self.hidden, &starts));
        self.first_step = false;
        self.hidden = out.hidden;
        let dpsi = out.dpsi.double_value(&[0]) as f32;
        self.last_vx = out.vx.as_ref().map_or(0.0, |v| v.double_value(&[0]) as f32);
        if !dpsi.is_finite() {
            return Err(DeployError::Inference("the planner produced a non-finite heading".into()));
        }
        Ok(dpsi)
    }
}
