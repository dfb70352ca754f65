//! Property tests of the planner on random grids: A-star is optimal (its
//! cost equals a plain Dijkstra's under the same move rules), so is the
//! goal-rooted field used for replanning, paths use only free cells and
//! never cut corners, smoothing keeps routes clear, and every "no path"
//! case comes back as the matching typed error.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use lpnav_teacher::{segment_cost, Cell, GridConfig, OccupancyGrid, PlanError, Planner, RouteConfig};
use proptest::prelude::*;

/// A random grid: size, occupancy, inflation and clearance cost, plus a
/// start and goal cell.
#[derive(Debug, Clone)]
struct Scenario {
    width: usize,
    height: usize,
    occupied: Vec<bool>,
    cfg: GridConfig,
    resolution: f32,
    start: Cell,
    goal: Cell,
}

impl Scenario {
    fn grid(&self) -> OccupancyGrid {
        OccupancyGrid::from_occupancy([-1.5, 2.0], self.resolution, self.width, self.height, self.occupied.clone(), &self.cfg)
            .expect("scenario grids are valid")
    }
}

fn scenario() -> impl Strategy<Value = Scenario> {
    (2usize..=22, 2usize..=22, 0.0f64..0.3, prop::sample::select(vec![0.05f32, 0.1, 0.5, 1.0]))
        .prop_flat_map(|(width, height, density, resolution)| {
            (
                Just(width),
                Just(height),
                prop::collection::vec(prop::bool::weighted(density), width * height),
                // Inflation in cells: none (twice as likely, so more cases
                // have a route), one cell, or a cell and a half.
                prop::sample::select(vec![0.0f32, 0.0, 1.0, 1.5]),
                0.0f32..6.0,
                0.5f32..4.0,
                Just(resolution),
                (0..width, 0..height, 0..width, 0..height),
            )
        })
        .prop_map(|(width, height, occupied, inflation_cells, weight, range_cells, resolution, (sx, sy, gx, gy))| Scenario {
            width,
            height,
            occupied,
            cfg: GridConfig {
                resolution,
                robot_radius: inflation_cells * resolution,
                safety_margin: 0.0,
                clearance_cost_weight: weight,
                clearance_cost_range: range_cells * resolution,
                bounds_are_walls: false,
            },
            resolution,
            start: Cell::new(sx, sy),
            goal: Cell::new(gx, gy),
        })
}

/// Reference Dijkstra, written independently of the planner: 8-connected,
/// a diagonal move needs both flanking cells free, and a move costs its
/// length times the mean of the two cells' clearance costs.
fn dijkstra(grid: &OccupancyGrid, start: Cell, goal: Cell) -> Option<f64> {
    let (w, h) = (grid.width() as i64, grid.height() as i64);
    let free = |x: i64, y: i64| x >= 0 && y >= 0 && x < w && y < h && grid.cell_cost(Cell::new(x as usize, y as usize)).is_some();
    if !free(start.x as i64, start.y as i64) || !free(goal.x as i64, goal.y as i64) {
        return None;
    }
    let cost_of = |x: i64, y: i64| grid.cell_cost(Cell::new(x as usize, y as usize)).map(f64::from).unwrap_or(f64::INFINITY);
    let mut best = vec![f64::INFINITY; (w * h) as usize];
    let mut heap = BinaryHeap::new();
    let key = |c: f64| Reverse((c * 1e12) as u64);
    best[start.y * grid.width() + start.x] = 0.0;
    heap.push((key(0.0), start.x as i64, start.y as i64));
    while let Some((_, x, y)) = heap.pop() {
        let here = best[(y * w + x) as usize];
        if (x, y) == (goal.x as i64, goal.y as i64) {
            return Some(here);
        }
        for dy in -1..=1 {
            for dx in -1..=1 {
                if dx == 0 && dy == 0 {
                    continue;
                }
                let (nx, ny) = (x + dx, y + dy);
                if !free(nx, ny) {
                    continue;
                }
                if dx != 0 && dy != 0 && !(free(x + dx, y) && free(x, y + dy)) {
                    continue;
                }
                let length = if dx != 0 && dy != 0 { std::f64::consts::SQRT_2 } else { 1.0 } * grid.resolution() as f64;
                let next = here + length * 0.5 * (cost_of(x, y) + cost_of(nx, ny));
                let slot = &mut best[(ny * w + nx) as usize];
                if next < *slot {
                    *slot = next;
                    heap.push((key(next), nx, ny));
                }
            }
        }
    }
    None
}

fn is_free(grid: &OccupancyGrid, c: Cell) -> bool {
    grid.cell_cost(c).is_some()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    #[test]
    fn astar_cost_equals_dijkstra_and_errors_are_typed(s in scenario()) {
        let grid = s.grid();
        let (start, goal) = (grid.cell_center(s.start), grid.cell_center(s.goal));
        let reference = dijkstra(&grid, s.start, s.goal);
        let result = Planner::new().plan_cells(&grid, start, goal);
        match (reference, result) {
            (Some(expected), Ok(path)) => {
                prop_assert!((path.cost - expected).abs() <= 1e-9 * expected.max(1.0), "A* {} vs Dijkstra {}", path.cost, expected);
                prop_assert_eq!(path.cells.first().copied(), Some(s.start));
                prop_assert_eq!(path.cells.last().copied(), Some(s.goal));
            }
            (None, Err(PlanError::StartInCollision { .. })) => prop_assert!(!is_free(&grid, s.start)),
            (None, Err(PlanError::GoalInCollision { .. })) => prop_assert!(is_free(&grid, s.start) && !is_free(&grid, s.goal)),
            (None, Err(PlanError::Unreachable { .. })) => prop_assert!(is_free(&grid, s.start) && is_free(&grid, s.goal)),
            (expected, got) => prop_assert!(false, "Dijkstra {:?} but A* {:?}", expected, got),
        }
    }

    #[test]
    fn goal_field_routes_are_optimal_from_every_cell(s in scenario()) {
        let grid = s.grid();
        if grid.is_blocked(s.goal) {
            return Ok(());
        }
        let field = Planner::new().goal_field(&grid, s.goal);
        // Every cell, not just the sampled start: the field serves replans
        // from wherever the robot ends up.
        for y in 0..grid.height() {
            for x in 0..grid.width() {
                let start = Cell::new(x, y);
                let reference = dijkstra(&grid, start, s.goal);
                match (reference, field.path_from(start)) {
                    (Some(expected), Some(path)) => {
                        prop_assert!((path.cost - expected).abs() <= 1e-9 * expected.max(1.0), "field {} vs Dijkstra {}", path.cost, expected);
                        prop_assert_eq!(path.cells.first().copied(), Some(start));
                        prop_assert_eq!(path.cells.last().copied(), Some(s.goal));
                        for pair in path.cells.windows(2) {
                            let (a, b) = (pair[0], pair[1]);
                            prop_assert!(is_free(&grid, b));
                            if a.x != b.x && a.y != b.y {
                                prop_assert!(is_free(&grid, Cell::new(b.x, a.y)) && is_free(&grid, Cell::new(a.x, b.y)), "corner cut");
                            }
                        }
                    }
                    (None, None) => {}
                    (expected, got) => prop_assert!(false, "Dijkstra {:?} but field {:?}", expected, got),
                }
            }
        }
    }

    #[test]
    fn paths_use_free_cells_and_never_cut_corners(s in scenario()) {
        let grid = s.grid();
        let Ok(path) = Planner::new().plan_cells(&grid, grid.cell_center(s.start), grid.cell_center(s.goal)) else {
            return Ok(());
        };
        let mut recomputed = 0.0f64;
        for pair in path.cells.windows(2) {
            let (a, b) = (pair[0], pair[1]);
            prop_assert!(is_free(&grid, a) && is_free(&grid, b), "blocked cell on path: {:?} -> {:?}", a, b);
            prop_assert!(!grid.is_occupied(b) && !grid.is_blocked(b));
            let (dx, dy) = (b.x as i64 - a.x as i64, b.y as i64 - a.y as i64);
            prop_assert!(dx.abs() <= 1 && dy.abs() <= 1 && (dx, dy) != (0, 0), "not a neighbour step: {:?} -> {:?}", a, b);
            if dx != 0 && dy != 0 {
                prop_assert!(is_free(&grid, Cell::new(b.x, a.y)) && is_free(&grid, Cell::new(a.x, b.y)), "corner cut at {:?} -> {:?}", a, b);
            }
            let length = if dx != 0 && dy != 0 { std::f64::consts::SQRT_2 } else { 1.0 } * grid.resolution() as f64;
            let (ca, cb) = (grid.cell_cost(a).unwrap_or(f32::INFINITY) as f64, grid.cell_cost(b).unwrap_or(f32::INFINITY) as f64);
            recomputed += length * 0.5 * (ca + cb);
        }
        prop_assert!((recomputed - path.cost).abs() <= 1e-9 * path.cost.max(1.0));
    }

    #[test]
    fn smoothed_routes_stay_clear_and_no_costlier(s in scenario()) {
        let grid = s.grid();
        let cfg = RouteConfig { waypoint_spacing: 2.0 * s.resolution, ..RouteConfig::default() };
        let (start, goal) = (grid.cell_center(s.start), grid.cell_center(s.goal));
        let Ok(plan) = Planner::new().plan_route(&grid, start, goal, &cfg) else {
            return Ok(());
        };
        let mut smoothed_cost = 0.0f64;
        for seg in plan.polyline.windows(2) {
            // Dense sampling: every sample must land in a free cell.
            let samples = 200;
            for k in 0..=samples {
                let t = k as f32 / samples as f32;
                let p = [seg[0][0] + (seg[1][0] - seg[0][0]) * t, seg[0][1] + (seg[1][1] - seg[0][1]) * t];
                let cell = grid.world_to_cell(p);
                prop_assert!(cell.is_some_and(|c| is_free(&grid, c)), "route sample {:?} is not on a free cell", p);
            }
            let cost = segment_cost(&grid, seg[0], seg[1]);
            prop_assert!(cost.is_some());
            smoothed_cost += cost.unwrap_or(f64::INFINITY);
        }
        prop_assert!(smoothed_cost <= plan.grid_path.cost * (1.0 + 1e-4) + 1e-6, "smoothed {} > A* {}", smoothed_cost, plan.grid_path.cost);
        prop_assert!(plan.route_length() <= plan.grid_path.length(&grid) * (1.0 + 1e-5) + 1e-5);
        let mut previous = start;
        for w in &plan.waypoints {
            let gap = ((w[0] - previous[0]).powi(2) + (w[1] - previous[1]).powi(2)).sqrt();
            prop_assert!(gap <= cfg.waypoint_spacing * (1.0 + 1e-4) + 1e-6, "waypoint gap {}", gap);
            previous = *w;
        }
        prop_assert_eq!(plan.waypoints.last().copied(), Some(goal));
    }
}
