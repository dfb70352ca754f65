//! The per-step teacher the actor calls: route following plus the gate,
//! producing the heading command for the frozen backbone and the label for
//! distillation. One code path serves curriculum stage 2 (A-star-guided
//! training), T1 evaluation and demonstration collection.

use lpnav_proto::layout::{LayoutSpec, Pose2};

use crate::angle::body_bearing;
use crate::config::{TeacherConfig, TeacherMode};
use crate::error::{PlanError, TeacherError};
use crate::gate::{blend_bearings, RouteShapingGate};
use crate::grid::OccupancyGrid;
use crate::route::RoutePlanner;

/// Cells per ray group: an 8 x 8 ToF grid.
pub const RAYS_PER_GROUP: usize = 64;

/// What the robot knows at one policy step.
#[derive(Debug, Clone, Copy)]
pub struct TeacherInput<'a> {
    /// Planar pose, world frame.
    pub pose: Pose2,
    /// Normalised front, left and right ray grids (64 each, row-major 8 x 8,
    /// 1 = no return within d_max).
    pub front: &'a [f32],
    pub left: &'a [f32],
    pub right: &'a [f32],
    /// The sparse key goal, world frame, m.
    pub key_goal: [f32; 2],
    /// Measured forward body velocity, m/s (needed for velocity labels).
    pub measured_vx: Option<f32>,
}

impl<'a> TeacherInput<'a> {
    /// Splits the stacked 3 x 64 ray array used on the wire (front, left,
    /// right) into the three groups.
    pub fn from_stacked(pose: Pose2, rays: &'a [f32], key_goal: [f32; 2], measured_vx: Option<f32>) -> Result<Self, TeacherError> {
        if rays.len() != 3 * RAYS_PER_GROUP {
            return Err(TeacherError::StackedRayLength { found: rays.len() });
        }
        let (front, rest) = rays.split_at(RAYS_PER_GROUP);
        let (left, right) = rest.split_at(RAYS_PER_GROUP);
        Ok(Self { pose, front, left, right, key_goal, measured_vx })
    }

    fn validate(&self) -> Result<(), TeacherError> {
        for (group, rays) in [("front", self.front), ("left", self.left), ("right", self.right)] {
            if rays.len() != RAYS_PER_GROUP {
                return Err(TeacherError::RayGridLength { group, found: rays.len() });
            }
        }
        let finite = |field: &'static str, v: f32| if v.is_finite() { Ok(()) } else { Err(TeacherError::NonFiniteInput { field }) };
        finite("pose.x", self.pose.x)?;
        finite("pose.y", self.pose.y)?;
        finite("pose.yaw", self.pose.yaw)?;
        finite("key_goal.x", self.key_goal[0])?;
        finite("key_goal.y", self.key_goal[1])?;
        if let Some(vx) = self.measured_vx {
            finite("measured_vx", vx)?;
        }
        Ok(())
    }
}

/// The teacher's decision at one step.
#[derive(Debug, Clone, PartialEq)]
pub struct TeacherOutput {
    /// Heading command dpsi for the backbone, rad: the label under teacher
    /// forcing, the key-goal bearing otherwise.
    pub heading_command: f32,
    /// Supervised heading label dpsi* (eq. 6), rad, in [-pi, pi).
    pub label: f32,
    /// Blend weight used for the label: the gate's value in dynamic mode,
    /// 0 for waypoint-only, 1 for key-goal-only.
    pub alpha: f32,
    /// The gate's unsmoothed value this step (computed in every mode).
    pub alpha_raw: f32,
    /// Signed body-frame bearing of the key goal, rad.
    pub key_bearing: f32,
    /// Signed body-frame bearing of the active waypoint, rad.
    pub waypoint_bearing: f32,
    pub active_waypoint: [f32; 2],
    pub waypoint_index: usize,
    /// The route was replanned this step.
    pub replanned: bool,
    /// A needed replan failed; the previous route was kept.
    pub replan_error: Option<PlanError>,
    /// Front clearance d_f, m.
    pub d_front: f32,
    /// Key-goal-side clearance d_gs, m.
    pub d_goal_side: f32,
    /// Forward-velocity label v_x for the dead-reckoning head, when enabled.
    pub velocity_label: Option<f32>,
}

/// One episode's teacher: grid, route, gate.
#[derive(Debug, Clone)]
pub struct Teacher {
    cfg: TeacherConfig,
    route: RoutePlanner,
    gate: RouteShapingGate,
    /// L_obj of this episode: the spawn-to-goal route length at reset, m.
    initial_route_length: f32,
}

impl Teacher {
    /// Builds the grid for `layout` and plans spawn -> goal.
    pub fn new(cfg: TeacherConfig, layout: &LayoutSpec) -> Result<Self, TeacherError> {
        cfg.validate()?;
        let grid = OccupancyGrid::from_layout(layout, &cfg.grid)?;
        let route = RoutePlanner::new(grid, [layout.spawn.x, layout.spawn.y], layout.goal, cfg.route.clone())?;
        let gate = RouteShapingGate::new(cfg.gate.clone());
        let initial_route_length = route.route_length();
        Ok(Self { cfg, route, gate, initial_route_length })
    }

    /// Starts a new episode on `layout` (its spawn and goal), reusing the
    /// planner's search buffers. On failure the teacher keeps its previous
    /// episode.
    pub fn reset(&mut self, layout: &LayoutSpec) -> Result<(), TeacherError> {
        self.reset_with(layout, [layout.spawn.x, layout.spawn.y], layout.goal)
    }

    /// Starts a new episode on `layout` from `start` to `goal` (e.g. a goal
    /// resampled by the curriculum).
    pub fn reset_with(&mut self, layout: &LayoutSpec, start: [f32; 2], goal: [f32; 2]) -> Result<(), TeacherError> {
        let grid = OccupancyGrid::from_layout(layout, &self.cfg.grid)?;
        self.route.reset(grid, start, goal)?;
        self.gate.reset();
        self.initial_route_length = self.route.route_length();
        Ok(())
    }

    pub fn config(&self) -> &TeacherConfig {
        &self.cfg
    }
    pub fn route(&self) -> &RoutePlanner {
        &self.route
    }
    pub fn gate(&self) -> &RouteShapingGate {
        &self.gate
    }

    /// The nominal obstacle-aware route length L_obj of this episode
    /// (spawn to goal, planned at reset), m.
    pub fn route_length(&self) -> f32 {
        self.initial_route_length
    }

    /// One policy step.
    pub fn step(&mut self, input: &TeacherInput) -> Result<TeacherOutput, TeacherError> {
        input.validate()?;
        let velocity_label = if self.cfg.velocity_label { Some(input.measured_vx.ok_or(TeacherError::MissingVelocity)?) } else { None };
        let Pose2 { x, y, yaw } = input.pose;
        let position = [x, y];
        let mut replanned = false;
        let mut replan_error = None;
        match self.route.set_goal(position, input.key_goal) {
            Ok(moved) => replanned |= moved,
            Err(e) => replan_error = Some(e),
        }
        let update = self.route.update(position);
        replanned |= update.replanned;
        replan_error = replan_error.or(update.replan_error);

        let key_bearing = body_bearing(x, y, yaw, input.key_goal);
        let waypoint_bearing = body_bearing(x, y, yaw, update.active_waypoint);
        let reading = self.gate.update(input.front, input.left, input.right, key_bearing);
        let alpha = match self.cfg.mode {
            TeacherMode::Dynamic => reading.alpha,
            TeacherMode::WaypointOnly => 0.0,
            TeacherMode::KeyGoalOnly => 1.0,
        };
        let label = blend_bearings(alpha, key_bearing, waypoint_bearing);
        let heading_command = if self.cfg.teacher_forcing { label } else { key_bearing };
        Ok(TeacherOutput {
            heading_command,
            label,
            alpha,
            alpha_raw: reading.alpha_raw,
            key_bearing,
            waypoint_bearing,
            active_waypoint: update.active_waypoint,
            waypoint_index: update.active_index,
            replanned,
            replan_error,
            d_front: reading.d_front,
            d_goal_side: reading.d_goal_side,
            velocity_label,
        })
    }
}
