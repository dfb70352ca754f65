//! Training-time teachers: occupancy grid, A-star, waypoint teacher, route-shaping gate.
//!
//! `lpnav-teacher` owns the instruments that steer the robot during the
//! A-star-guided curriculum stage and label data for distillation (paper
//! II-B/II-C); nothing here runs at deployment. It rasterises a
//! [`LayoutSpec`](lpnav_proto::layout::LayoutSpec) into an inflated,
//! cost-aware [`OccupancyGrid`], plans with [`Planner`] (8-connected A-star,
//! line-of-sight shortcuts, waypoints; its route length is the metric's
//! L_obj), follows and replans the route with [`RoutePlanner`], and blends
//! waypoint and key-goal bearings with the [`RouteShapingGate`] (eq. 5-6).
//! [`Teacher`] ties these together into the per-step API the actor calls;
//! [`run_plan_command`] backs `lpnav plan`.
//!
//! ```
//! use lpnav_proto::layout::{BoxObstacle, LayoutFamily, LayoutSpec, Pose2};
//! use lpnav_teacher::{Teacher, TeacherConfig, TeacherInput};
//!
//! let layout = LayoutSpec {
//!     family: LayoutFamily::OpenWall,
//!     seed: 0,
//!     bounds: [-2.0, -6.0, 10.0, 6.0],
//!     obstacles: vec![BoxObstacle::aabb([4.0, 0.0], [0.1, 2.0], 1.0)],
//!     spawn: Pose2 { x: 0.0, y: 0.0, yaw: 0.0 },
//!     goal: [8.0, 0.0],
//! };
//! let mut teacher = Teacher::new(TeacherConfig::default(), &layout).expect("a route exists");
//! assert!(teacher.route_length() > 8.0, "the wall forces a detour");
//!
//! // The wall 1 m ahead fills the front rays: the gate hands the heading to
//! // the bypass waypoint, which lies off to one side.
//! let near = [0.25f32; 64];
//! let open = [1.0f32; 64];
//! let input = TeacherInput {
//!     pose: Pose2 { x: 3.0, y: 0.0, yaw: 0.0 },
//!     front: &near,
//!     left: &open,
//!     right: &open,
//!     key_goal: layout.goal,
//!     measured_vx: None,
//! };
//! let out = teacher.step(&input).expect("valid input");
//! assert!(out.alpha < 0.2);
//! assert!(out.heading_command.abs() > 0.3, "steers around the wall");
//! ```

mod angle;
mod astar;
mod config;
mod error;
mod gate;
mod grid;
mod layout_io;
mod plan_command;
mod route;
mod teacher;

pub use angle::{body_bearing, wrap_angle};
pub use astar::{polyline_length, resample, route_from_cells, segment_cost, segment_is_clear, shortcut, GoalField, GridPath, Planner, RoutePlan};
pub use config::{GateConfig, GridConfig, RouteConfig, TeacherConfig, TeacherMode};
pub use error::{Endpoint, GridError, PlanError, TeacherError};
pub use gate::{blend_bearings, sigmoid, GateReading, RouteShapingGate};
pub use grid::{euclidean_distance_transform, Cell, OccupancyGrid, MAX_CELLS};
pub use layout_io::{load_layout, parse_layout, LayoutFormat};
pub use plan_command::{run_plan_command, PlanCommandOptions, PlanPicture, PlanReport, MAX_MAP_PIXELS};
pub use route::{RoutePlanner, RouteUpdate};
pub use teacher::{Teacher, TeacherInput, TeacherOutput, RAYS_PER_GROUP};

/// The nominal obstacle-aware route length L_obj of a layout (spawn to
/// goal), m: the shortcut A-star route on the inflated, cost-aware grid.
pub fn route_length(layout: &lpnav_proto::layout::LayoutSpec, cfg: &TeacherConfig) -> Result<f32, TeacherError> {
    cfg.validate()?;
    let grid = OccupancyGrid::from_layout(layout, &cfg.grid)?;
    let plan = Planner::new().plan_route(&grid, [layout.spawn.x, layout.spawn.y], layout.goal, &cfg.route)?;
    Ok(plan.route_length())
}
