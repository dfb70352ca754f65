//! The local planner at deployment (NoPP): overwrites the heading only.
use crate::robot::RobotReading;
use crate::runtime::DeployError;
use lpnav_proto::layout::Pose2;

/// The GRU planner with its recurrent state and goal bookkeeping.
pub struct PlannerDriver {
    version: u64,
}

impl PlannerDriver {
    pub fn version(&self) -> u64 {
        self.version
    }
    pub fn heading(&mut self, _s: &RobotReading, _rays: &[f32], _pose: Pose2, _goal: [f32; 2], _dt: f32) -> Result<f32, DeployError> {
        Err(DeployError::Inference("planner pending".into()))
    }
}
