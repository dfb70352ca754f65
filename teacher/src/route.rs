//! Route following: the current plan, the active waypoint, and replanning
//! when the robot leaves the corridor around the route. The episode's first
//! route comes from A-star; the first replan builds the goal's cost-to-go
//! field (one Dijkstra rooted at the goal), so every later replan is a walk
//! along it rather than a new search. Both give lowest-cost routes.

use crate::astar::{dist, resample, route_from_cells, GoalField, Planner, RoutePlan};
use crate::config::RouteConfig;
use crate::error::{Endpoint, PlanError};
use crate::grid::OccupancyGrid;

/// Route segments ahead of the active waypoint that count for the corridor
/// check and for skipping waypoints: 4 segments is about 2 m at the default
/// spacing, far enough to notice a shortcut the robot took, near enough that
/// a route folding back on itself is not mistaken for progress.
const LOOKAHEAD_SEGMENTS: usize = 4;

/// What one [`RoutePlanner::update`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct RouteUpdate {
    /// Waypoint the robot should head for now.
    pub active_waypoint: [f32; 2],
    pub active_index: usize,
    /// The route was replaced this step.
    pub replanned: bool,
    /// A replan was needed but failed; the previous route is kept.
    pub replan_error: Option<PlanError>,
    /// Distance from the robot to the route near the active waypoint, m
    /// (before any replan this step).
    pub deviation: f32,
}

/// Holds the grid and the current route for one episode.
#[derive(Debug, Clone)]
pub struct RoutePlanner {
    grid: OccupancyGrid,
    planner: Planner,
    cfg: RouteConfig,
    plan: RoutePlan,
    goal: [f32; 2],
    /// Where the current route starts (the tail of the route behind the
    /// first waypoint).
    route_start: [f32; 2],
    active: usize,
    replans: usize,
    retry_wait: u32,
    /// A key goal that could not be planned to, with the reason, so a bad
    /// goal costs one search rather than one per step.
    rejected_goal: Option<([f32; 2], PlanError)>,
    /// Cost-to-go field of the current goal, built at the first replan of
    /// an episode; later replans just walk it.
    field: Option<GoalField>,
}

impl RoutePlanner {
    /// Plans `start` -> `goal` on `grid`. Fails if no route exists; the
    /// start must be free (this is the episode's spawn).
    pub fn new(grid: OccupancyGrid, start: [f32; 2], goal: [f32; 2], cfg: RouteConfig) -> Result<Self, PlanError> {
        let mut planner = Planner::new();
        let plan = planner.plan_route(&grid, start, goal, &cfg)?;
        Ok(Self { grid, planner, cfg, plan, goal, route_start: start, active: 0, replans: 0, retry_wait: 0, rejected_goal: None, field: None })
    }

    /// Starts a new episode on `grid`, reusing the search buffers. On
    /// failure the previous episode's state is left untouched.
    pub fn reset(&mut self, grid: OccupancyGrid, start: [f32; 2], goal: [f32; 2]) -> Result<(), PlanError> {
        let plan = self.planner.plan_route(&grid, start, goal, &self.cfg)?;
        self.grid = grid;
        self.plan = plan;
        self.goal = goal;
        self.route_start = start;
        self.active = 0;
        self.replans = 0;
        self.retry_wait = 0;
        self.rejected_goal = None;
        self.field = None;
        Ok(())
    }

    pub fn grid(&self) -> &OccupancyGrid {
        &self.grid
    }
    pub fn plan(&self) -> &RoutePlan {
        &self.plan
    }
    pub fn goal(&self) -> [f32; 2] {
        self.goal
    }
    pub fn waypoints(&self) -> &[[f32; 2]] {
        &self.plan.waypoints
    }
    pub fn active_index(&self) -> usize {
        self.active
    }
    pub fn active_waypoint(&self) -> [f32; 2] {
        self.plan.waypoints[self.active.min(self.plan.waypoints.len() - 1)]
    }
    /// Replans since the episode started.
    pub fn replan_count(&self) -> usize {
        self.replans
    }
    /// Length of the current route, m.
    pub fn route_length(&self) -> f32 {
        self.plan.route_length()
    }

    /// Start of the route segment leading to waypoint `i`.
    fn segment_start(&self, i: usize) -> [f32; 2] {
        if i == 0 {
            self.route_start
        } else {
            self.plan.waypoints[i - 1]
        }
    }

    /// Nearest route segment to `p` among the active one and a few ahead:
    /// (distance, index of the waypoint the segment leads to).
    fn nearest_segment(&self, p: [f32; 2]) -> (f32, usize) {
        let last = self.plan.waypoints.len() - 1;
        let end = (self.active + LOOKAHEAD_SEGMENTS).min(last);
        (self.active..=end)
            .map(|i| (distance_to_segment(p, self.segment_start(i), self.plan.waypoints[i]), i))
            .fold((f32::INFINITY, self.active), |best, cand| if cand.0 < best.0 { cand } else { best })
    }

    /// Advances the active waypoint and replans when the robot is more than
    /// the corridor width away from the route. Never fails: a failed replan
    /// keeps the old route and is reported.
    pub fn update(&mut self, position: [f32; 2]) -> RouteUpdate {
        self.advance(position);
        let (deviation, _) = self.nearest_segment(position);
        let mut replanned = false;
        let mut replan_error = None;
        if deviation > self.cfg.corridor_width {
            if self.retry_wait > 0 {
                self.retry_wait -= 1;
            } else {
                match self.replan_from(position) {
                    Ok(()) => replanned = true,
                    Err(e) => {
                        self.retry_wait = self.cfg.replan_retry_steps;
                        replan_error = Some(e);
                    }
                }
            }
        }
        RouteUpdate { active_waypoint: self.active_waypoint(), active_index: self.active, replanned, replan_error, deviation }
    }

    /// Moves to a new key goal, replanning from `position` when it moved
    /// more than the tolerance.
    pub fn set_goal(&mut self, position: [f32; 2], goal: [f32; 2]) -> Result<bool, PlanError> {
        let tolerance = self.cfg.goal_moved_tolerance;
        if dist(goal, self.goal) <= tolerance {
            return Ok(false);
        }
        if let Some((rejected, error)) = &self.rejected_goal {
            if dist(goal, *rejected) <= tolerance {
                return Err(error.clone());
            }
        }
        let previous = self.goal;
        self.goal = goal;
        match self.replan_from(position) {
            Ok(()) => {
                self.rejected_goal = None;
                Ok(true)
            }
            Err(e) => {
                self.goal = previous;
                self.rejected_goal = Some((goal, e.clone()));
                Err(e)
            }
        }
    }

    fn advance(&mut self, position: [f32; 2]) {
        let last = self.plan.waypoints.len() - 1;
        while self.active < last && dist(position, self.plan.waypoints[self.active]) < self.cfg.reach_radius {
            self.active += 1;
        }
        // Skip waypoints the robot has already passed: the nearest segment
        // lies further along the route than the active one.
        let (_, nearest) = self.nearest_segment(position);
        if nearest > self.active {
            self.active = nearest;
        }
    }

    /// Replans from `position` along the goal's cost-to-go field (built on
    /// the first replan of an episode, so later replans cost no search).
    /// Inside the inflation zone (brushing an obstacle) the route starts
    /// from the nearest free cell, and its first leg leads there.
    pub fn replan_from(&mut self, position: [f32; 2]) -> Result<(), PlanError> {
        let start_cell = match self.grid.world_to_cell(position) {
            None => return Err(PlanError::OutOfBounds { which: Endpoint::Start, x: position[0], y: position[1], bounds: self.grid.bounds() }),
            Some(cell) if !self.grid.is_blocked(cell) => cell,
            Some(cell) => self.grid.nearest_free_cell(position, self.cfg.start_snap_radius).ok_or(PlanError::StartInCollision {
                x: position[0],
                y: position[1],
                clearance: self.grid.clearance(cell),
            })?,
        };
        let goal_cell = self.grid.world_to_cell(self.goal).ok_or(PlanError::OutOfBounds {
            which: Endpoint::Goal,
            x: self.goal[0],
            y: self.goal[1],
            bounds: self.grid.bounds(),
        })?;
        if self.grid.is_blocked(goal_cell) {
            return Err(PlanError::GoalInCollision { x: self.goal[0], y: self.goal[1], clearance: self.grid.clearance(goal_cell) });
        }
        if self.field.as_ref().map(GoalField::goal) != Some(goal_cell) {
            self.field = None;
        }
        let (planner, grid) = (&mut self.planner, &self.grid);
        let field = self.field.get_or_insert_with(|| planner.goal_field(grid, goal_cell));
        let Some(path) = field.path_from(start_cell) else {
            return Err(PlanError::Unreachable { start: position, goal: self.goal, expanded: field.expanded() });
        };
        let snapped = self.grid.world_to_cell(position) != Some(start_cell);
        let leg_start = if snapped { self.grid.cell_center(start_cell) } else { position };
        let mut plan = route_from_cells(&self.grid, path, leg_start, self.goal, &self.cfg);
        if snapped {
            // Lead out of the inflation zone to the free cell first.
            plan.polyline.insert(0, position);
            plan.waypoints = resample(&plan.polyline, self.cfg.waypoint_spacing);
        }
        self.plan = plan;
        self.route_start = position;
        self.active = 0;
        self.replans += 1;
        self.advance(position);
        Ok(())
    }
}

use lpnav_nav::angles::distance_to_segment;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::GridConfig;
    use lpnav_proto::layout::{BoxObstacle, LayoutFamily, LayoutSpec, Pose2};

    fn wall() -> OccupancyGrid {
        let layout = LayoutSpec {
            family: LayoutFamily::OpenWall,
            seed: 0,
            bounds: [-2.0, -6.0, 10.0, 6.0],
            obstacles: vec![BoxObstacle::aabb([4.0, 0.0], [0.1, 2.0], 1.0)],
            spawn: Pose2::default(),
            goal: [8.0, 0.0],
        };
        OccupancyGrid::from_layout(&layout, &GridConfig::default()).expect("valid")
    }

    #[test]
    fn waypoints_advance_as_the_robot_walks_the_route() {
        let mut route = RoutePlanner::new(wall(), [0.0, 0.0], [8.0, 0.0], RouteConfig::default()).expect("route exists");
        let wps = route.waypoints().to_vec();
        let mut last_index = 0;
        for w in &wps {
            let update = route.update(*w);
            assert!(!update.replanned, "walking the route never leaves the corridor");
            assert!(update.active_index >= last_index);
            last_index = update.active_index;
        }
        assert_eq!(last_index, wps.len() - 1);
        assert_eq!(route.active_waypoint(), [8.0, 0.0]);
    }

    #[test]
    fn leaving_the_corridor_triggers_one_replan() {
        let mut route = RoutePlanner::new(wall(), [0.0, 0.0], [8.0, 0.0], RouteConfig::default()).expect("route exists");
        let side = route.waypoints()[0][1].signum();
        // Step far to the other side of the wall's axis.
        let off = [1.0, -side * 2.5];
        let update = route.update(off);
        assert!(update.deviation > 0.6);
        assert!(update.replanned);
        assert_eq!(route.replan_count(), 1);
        let again = route.update(off);
        assert!(!again.replanned, "the new route starts here");
        assert!(again.deviation < 0.1);
    }

    #[test]
    fn replanning_from_inside_the_inflation_zone_snaps_out() {
        let mut route = RoutePlanner::new(wall(), [0.0, 0.0], [8.0, 0.0], RouteConfig::default()).expect("route exists");
        let brushing = [3.7, -1.0];
        assert!(route.grid().is_blocked(route.grid().world_to_cell(brushing).expect("in")));
        route.replan_from(brushing).expect("snaps to a free cell");
        assert_eq!(route.plan().polyline[0], brushing);
        assert!(route.plan().polyline[1][0] < 3.61, "first leg moves away from the wall");
    }

    #[test]
    fn failed_replans_are_reported_and_rate_limited() {
        let mut route = RoutePlanner::new(wall(), [0.0, 0.0], [8.0, 0.0], RouteConfig::default()).expect("route exists");
        // Outside the grid: a replan cannot start there.
        let first = route.update([-5.0, 0.0]);
        assert!(matches!(first.replan_error, Some(PlanError::OutOfBounds { which: Endpoint::Start, .. })));
        let second = route.update([-5.0, 0.0]);
        assert!(second.replan_error.is_none() && !second.replanned, "waits before retrying");
        assert_eq!(route.waypoints().last(), Some(&[8.0, 0.0]), "old route kept");
    }

    #[test]
    fn moving_the_goal_replans() {
        let mut route = RoutePlanner::new(wall(), [0.0, 0.0], [8.0, 0.0], RouteConfig::default()).expect("route exists");
        assert_eq!(route.set_goal([0.0, 0.0], [8.1, 0.0]), Ok(false));
        assert_eq!(route.set_goal([0.0, 0.0], [8.0, 3.0]), Ok(true));
        assert_eq!(route.waypoints().last(), Some(&[8.0, 3.0]));
        assert!(matches!(route.set_goal([0.0, 0.0], [4.0, 0.0]), Err(PlanError::GoalInCollision { .. })));
        assert_eq!(route.goal(), [8.0, 3.0]);
        // The rejected goal is remembered: asking again returns the same error.
        assert!(matches!(route.set_goal([0.0, 0.0], [4.0, 0.05]), Err(PlanError::GoalInCollision { .. })));
    }

    #[test]
    fn reset_keeps_state_when_the_new_episode_cannot_be_planned() {
        let mut route = RoutePlanner::new(wall(), [0.0, 0.0], [8.0, 0.0], RouteConfig::default()).expect("route exists");
        let before = route.plan().clone();
        assert!(route.reset(wall(), [4.0, 0.0], [8.0, 0.0]).is_err());
        assert_eq!(route.plan(), &before);
        route.reset(wall(), [0.0, 1.0], [8.0, -1.0]).expect("new episode");
        assert_eq!(route.waypoints().last(), Some(&[8.0, -1.0]));
        assert_eq!(route.active_index(), 0);
    }
}
