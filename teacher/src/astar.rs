//! A-star on the occupancy grid: 8-connected, octile heuristic, no corner
//! cutting, deterministic tie-breaking; then line-of-sight shortcutting and
//! waypoint extraction. The shortcut route's length is the nominal
//! obstacle-aware route length L_obj used by the evaluation metrics.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::config::RouteConfig;
use crate::error::{Endpoint, PlanError};
use crate::grid::{Cell, OccupancyGrid};

const SQRT_2: f64 = std::f64::consts::SQRT_2;

/// The 8 neighbour offsets, orthogonal first. The order is part of the
/// deterministic tie-breaking.
const NEIGHBOURS: [(i64, i64); 8] = [(1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (-1, 1), (-1, -1), (1, -1)];

/// A cell path as A-star found it, start to goal inclusive.
#[derive(Debug, Clone, PartialEq)]
pub struct GridPath {
    pub cells: Vec<Cell>,
    /// Accumulated cost: metres weighted by the clearance cost.
    pub cost: f64,
    /// Cells expanded (closed) by the search.
    pub expanded: usize,
}

impl GridPath {
    /// Geometric length of the cell-centre polyline, m.
    pub fn length(&self, grid: &OccupancyGrid) -> f32 {
        polyline_length(&self.cells.iter().map(|&c| grid.cell_center(c)).collect::<Vec<_>>())
    }
}

/// A planned route: the A-star cells, the (shortcut) polyline from the exact
/// start to the exact goal, and waypoints along it.
#[derive(Debug, Clone, PartialEq)]
pub struct RoutePlan {
    pub grid_path: GridPath,
    /// Start, corners, goal (world, m).
    pub polyline: Vec<[f32; 2]>,
    /// Points along the polyline at most `waypoint_spacing` apart, corners
    /// kept, start excluded, goal last.
    pub waypoints: Vec<[f32; 2]>,
}

impl RoutePlan {
    /// Nominal obstacle-aware route length L_obj, m: the polyline length.
    pub fn route_length(&self) -> f32 {
        polyline_length(&self.polyline)
    }
}

/// Marks a cell the goal field cannot reach.
const UNREACHABLE: u32 = u32::MAX;

/// Lowest-cost next step towards one goal from every reachable cell.
/// Built once per goal, it turns every later replan into a walk along the
/// field: microseconds instead of a fresh search.
#[derive(Debug, Clone, PartialEq)]
pub struct GoalField {
    goal: Cell,
    width: usize,
    /// Row-major index of the next cell towards the goal.
    next: Vec<u32>,
    /// Cost to go, as the search accumulates it.
    cost: Vec<f64>,
    expanded: usize,
}

impl GoalField {
    pub fn goal(&self) -> Cell {
        self.goal
    }
    /// Cells the building search expanded.
    pub fn expanded(&self) -> usize {
        self.expanded
    }
    /// Cost from `cell` to the goal; None when unreachable or off the grid.
    pub fn cost_to_go(&self, cell: Cell) -> Option<f64> {
        self.cost.get(cell.y * self.width + cell.x).copied().filter(|c| c.is_finite())
    }
    /// The lowest-cost cell path from `start` to the goal.
    pub fn path_from(&self, start: Cell) -> Option<GridPath> {
        if start.x >= self.width {
            return None;
        }
        let cost = self.cost_to_go(start)?;
        let mut at = start.y * self.width + start.x;
        let goal = self.goal.y * self.width + self.goal.x;
        let mut cells = vec![start];
        // Each step strictly lowers the cost to go, so the walk ends; the
        // length bound only guards against a corrupted field.
        while at != goal {
            let next = *self.next.get(at)?;
            if next == UNREACHABLE || cells.len() > self.next.len() {
                return None;
            }
            at = next as usize;
            cells.push(Cell::new(at % self.width, at / self.width));
        }
        Some(GridPath { cells, cost, expanded: 0 })
    }
}

/// An open-list entry, 16 bytes. Keys are compared as integers: the bit
/// patterns of non-negative floats sort like the values. The tie-break word
/// holds h (as f32: it only orders equal-f entries) above the cell index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct OpenNode {
    f_bits: u64,
    tie: u64,
}

impl OpenNode {
    fn new(f: f64, h: f64, index: u32) -> Self {
        Self { f_bits: f.to_bits(), tie: ((h as f32).to_bits() as u64) << 32 | index as u64 }
    }
    fn index(&self) -> usize {
        (self.tie & 0xffff_ffff) as usize
    }
}

impl PartialOrd for OpenNode {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for OpenNode {
    /// BinaryHeap pops the greatest, so "greater" means "expand first":
    /// lowest f, then lowest h (deepest node, fewer re-expansions among
    /// equal-cost routes), then lowest cell index: fully deterministic.
    fn cmp(&self, other: &Self) -> Ordering {
        (other.f_bits, other.tie).cmp(&(self.f_bits, self.tie))
    }
}

/// Per-cell search state, kept together so one cache line serves a visit.
#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    g: f64,
    parent: u32,
    /// `2 * generation` once g is valid this search, `2 * generation + 1`
    /// once the cell is closed; older values mean "untouched".
    stamp: u32,
}

/// Reusable A-star search state. Cells are stamped with a search
/// generation instead of cleared, so repeated plans on one grid cost only
/// the cells they touch.
#[derive(Debug, Default, Clone)]
pub struct Planner {
    slots: Vec<Slot>,
    generation: u32,
    open: BinaryHeap<OpenNode>,
    expanded_last: usize,
}

impl Planner {
    pub fn new() -> Self {
        Self::default()
    }

    /// Starts a search generation; returns the (seen, closed) stamps.
    fn prepare(&mut self, cells: usize) -> (u32, u32) {
        if self.slots.len() != cells {
            self.slots = vec![Slot::default(); cells];
            self.generation = 0;
        }
        self.generation += 1;
        if self.generation >= u32::MAX / 2 {
            // After two billion searches: reset the stamps once.
            self.slots.fill(Slot::default());
            self.generation = 1;
        }
        self.open.clear();
        (2 * self.generation, 2 * self.generation + 1)
    }

    /// Checks that a world point is inside the grid and not blocked.
    fn endpoint_cell(grid: &OccupancyGrid, p: [f32; 2], which: Endpoint) -> Result<Cell, PlanError> {
        let cell = grid.world_to_cell(p).ok_or(PlanError::OutOfBounds { which, x: p[0], y: p[1], bounds: grid.bounds() })?;
        if grid.is_blocked(cell) {
            let clearance = grid.clearance(cell);
            return Err(match which {
                Endpoint::Start => PlanError::StartInCollision { x: p[0], y: p[1], clearance },
                Endpoint::Goal => PlanError::GoalInCollision { x: p[0], y: p[1], clearance },
            });
        }
        Ok(cell)
    }

    /// Lowest-cost 8-connected cell path between the cells containing the
    /// world points `start` and `goal`.
    pub fn plan_cells(&mut self, grid: &OccupancyGrid, start: [f32; 2], goal: [f32; 2]) -> Result<GridPath, PlanError> {
        let start_cell = Self::endpoint_cell(grid, start, Endpoint::Start)?;
        let goal_cell = Self::endpoint_cell(grid, goal, Endpoint::Goal)?;
        self.search(grid, start_cell, goal_cell).ok_or_else(|| PlanError::Unreachable { start, goal, expanded: self.last_expanded() })
    }

    /// A-star between two free cells; None when the goal is unreachable.
    pub fn search(&mut self, grid: &OccupancyGrid, start: Cell, goal: Cell) -> Option<GridPath> {
        if grid.is_blocked(start) || grid.is_blocked(goal) {
            return None;
        }
        let start_index = grid.index(start);
        let goal_index = grid.index(goal);
        let expanded = self.run(grid, start, Some(goal));
        self.expanded_last = expanded;
        let reached = self.slots[goal_index].stamp == 2 * self.generation + 1;
        reached.then(|| self.reconstruct(grid, start_index, goal_index, expanded))
    }

    /// Best-first search from `source`: A-star towards `target`, stopping
    /// when it is closed, or (no target) Dijkstra over every reachable cell.
    /// Returns the number of cells expanded; results stay in `slots`.
    fn run(&mut self, grid: &OccupancyGrid, source: Cell, target: Option<Cell>) -> usize {
        let (seen, closed) = self.prepare(grid.cell_count());
        let res = grid.resolution() as f64;
        let diagonal_step = res * SQRT_2;
        let (w, h) = (grid.width(), grid.height());
        let heuristic = |x: usize, y: usize| match target {
            // Octile distance times the minimum cost multiplier (1): admissible
            // and consistent because every step costs at least its length.
            Some(goal) => {
                let dx = (x as i64 - goal.x as i64).unsigned_abs() as f64;
                let dy = (y as i64 - goal.y as i64).unsigned_abs() as f64;
                res * (dx.max(dy) + (SQRT_2 - 1.0) * dx.min(dy))
            }
            None => 0.0,
        };
        let source_index = grid.index(source);
        let target_index = target.map(|t| grid.index(t));
        self.slots[source_index] = Slot { g: 0.0, parent: source_index as u32, stamp: seen };
        let h0 = heuristic(source.x, source.y);
        self.open.push(OpenNode::new(h0, h0, source_index as u32));
        let mut expanded = 0usize;
        while let Some(node) = self.open.pop() {
            let index = node.index();
            if self.slots[index].stamp == closed {
                continue;
            }
            self.slots[index].stamp = closed;
            expanded += 1;
            if Some(index) == target_index {
                break;
            }
            let (x, y) = (index % w, index / w);
            let g_here = self.slots[index].g;
            let cost_here = grid.cost_index(index) as f64;
            for (dx, dy) in NEIGHBOURS {
                let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                let (nx, ny) = (nx as usize, ny as usize);
                let next = ny * w + nx;
                let cost_next = grid.cost_index(next);
                // Blocked cells cost infinity.
                if !cost_next.is_finite() || self.slots[next].stamp == closed {
                    continue;
                }
                let diagonal = dx != 0 && dy != 0;
                // No corner cutting: both cells flanking a diagonal must be free.
                if diagonal && !(grid.cost_index(y * w + nx).is_finite() && grid.cost_index(ny * w + x).is_finite()) {
                    continue;
                }
                let step = if diagonal { diagonal_step } else { res };
                let g_next = g_here + step * 0.5 * (cost_here + cost_next as f64);
                let slot = &mut self.slots[next];
                if slot.stamp == seen && g_next >= slot.g {
                    continue;
                }
                *slot = Slot { g: g_next, parent: index as u32, stamp: seen };
                let h_next = heuristic(nx, ny);
                self.open.push(OpenNode::new(g_next + h_next, h_next, next as u32));
            }
        }
        self.open.clear();
        expanded
    }

    /// Builds the cost-to-go field of `goal` (which must be free): one
    /// Dijkstra rooted at the goal. Move costs are symmetric, so following
    /// the field from any cell gives a lowest-cost route, as A-star would.
    pub fn goal_field(&mut self, grid: &OccupancyGrid, goal: Cell) -> GoalField {
        let expanded = self.run(grid, goal, None);
        self.expanded_last = expanded;
        let closed = 2 * self.generation + 1;
        let mut next = vec![UNREACHABLE; grid.cell_count()];
        let mut cost = vec![f64::INFINITY; grid.cell_count()];
        for (i, slot) in self.slots.iter().enumerate() {
            if slot.stamp == closed {
                next[i] = slot.parent;
                cost[i] = slot.g;
            }
        }
        GoalField { goal, width: grid.width(), next, cost, expanded }
    }

    /// Cells the most recent search expanded.
    pub fn last_expanded(&self) -> usize {
        self.expanded_last
    }

    fn reconstruct(&self, grid: &OccupancyGrid, start: usize, goal: usize, expanded: usize) -> GridPath {
        let mut cells = vec![grid.cell_at(goal)];
        let mut at = goal;
        while at != start {
            at = self.slots[at].parent as usize;
            cells.push(grid.cell_at(at));
        }
        cells.reverse();
        GridPath { cells, cost: self.slots[goal].g, expanded }
    }

    /// Plans `start` -> `goal` and turns the cell path into a route:
    /// shortcut polyline (when enabled) and waypoints.
    pub fn plan_route(&mut self, grid: &OccupancyGrid, start: [f32; 2], goal: [f32; 2], cfg: &RouteConfig) -> Result<RoutePlan, PlanError> {
        let grid_path = self.plan_cells(grid, start, goal)?;
        Ok(route_from_cells(grid, grid_path, start, goal, cfg))
    }
}

/// Builds the world route for a cell path whose first cell contains `start`
/// and last cell contains `goal`.
pub fn route_from_cells(grid: &OccupancyGrid, grid_path: GridPath, start: [f32; 2], goal: [f32; 2], cfg: &RouteConfig) -> RoutePlan {
    let polyline = if cfg.line_of_sight_shortcut {
        shortcut(grid, &grid_path.cells, start, goal)
    } else {
        let n = grid_path.cells.len();
        let mut pts = vec![start];
        pts.extend(grid_path.cells.iter().skip(1).take(n.saturating_sub(2)).map(|&c| grid.cell_center(c)));
        if n > 1 || start != goal {
            pts.push(goal);
        }
        pts
    };
    let waypoints = resample(&polyline, cfg.waypoint_spacing);
    RoutePlan { grid_path, polyline, waypoints }
}

/// Greedy line-of-sight shortcutting under the planner's own cost model: a
/// straight segment replaces a stretch of the cell path only if it crosses
/// no blocked cell and costs no more (length times clearance cost,
/// integrated cell by cell) than the stretch it replaces. Smoothing thus
/// removes the 8-connected staircase but never trades clearance for length
/// in a way A-star would not have.
pub fn shortcut(grid: &OccupancyGrid, cells: &[Cell], start: [f32; 2], goal: [f32; 2]) -> Vec<[f32; 2]> {
    let n = cells.len();
    if n <= 1 {
        return if start == goal { vec![start] } else { vec![start, goal] };
    }
    let point = |i: usize| if i == 0 { start } else if i == n - 1 { goal } else { grid.cell_center(cells[i]) };
    // Cost of following the cell path from vertex 0 to vertex i, with the
    // same per-step rule as the search.
    let mut prefix = vec![0.0f64; n];
    for i in 1..n {
        let (a, b) = (point(i - 1), point(i));
        let mean_cost = 0.5 * (grid.cell_cost(cells[i - 1]).unwrap_or(f32::INFINITY) + grid.cell_cost(cells[i]).unwrap_or(f32::INFINITY));
        prefix[i] = prefix[i - 1] + dist(a, b) as f64 * mean_cost as f64;
    }
    let mut out = vec![start];
    let mut anchor = 0;
    let mut j = 2;
    while j < n {
        let replaced = prefix[j] - prefix[anchor];
        let direct = segment_cost(grid, point(anchor), point(j));
        // Relative slack absorbs f32 rounding where the direct segment and
        // the cell path are equally long (a run of pure diagonal steps).
        if !direct.is_some_and(|c| c <= replaced * (1.0 + 1e-5) + 1e-9) {
            anchor = j - 1;
            out.push(point(anchor));
        }
        j += 1;
    }
    out.push(goal);
    out
}

/// Whether the straight segment `a`-`b` crosses only free cells.
pub fn segment_is_clear(grid: &OccupancyGrid, a: [f32; 2], b: [f32; 2]) -> bool {
    walk_segment(grid, a, b, |cell, _| grid.cell_cost(cell).is_some())
}

/// Cost of driving straight from `a` to `b`: the length inside each cell
/// times its clearance cost; None when the segment crosses a blocked cell.
pub fn segment_cost(grid: &OccupancyGrid, a: [f32; 2], b: [f32; 2]) -> Option<f64> {
    let mut total = 0.0f64;
    let clear = walk_segment(grid, a, b, |cell, length| match grid.cell_cost(cell) {
        Some(c) => {
            total += length * c as f64;
            true
        }
        None => false,
    });
    clear.then_some(total)
}

/// Visits every cell the segment `a`-`b` touches with the length (m) of the
/// segment inside it, stopping early when `visit` returns false; returns
/// whether all visits returned true and the segment stayed on the grid.
/// Where the segment passes exactly through a cell corner, both flanking
/// cells are visited (with length 0), so a segment cannot slip diagonally
/// between two blocked cells.
/// How close (in cells) a segment may pass to a cell corner before it counts
/// as touching all four cells there. World points arrive as f32, so a
/// segment meant to pass exactly through a corner misses it by ~1e-7 cells.
const CORNER_TOLERANCE_CELLS: f64 = 1e-4;

fn walk_segment(grid: &OccupancyGrid, a: [f32; 2], b: [f32; 2], mut visit: impl FnMut(Cell, f64) -> bool) -> bool {
    let (w, h) = (grid.width() as i64, grid.height() as i64);
    let mut visit_xy = |x: i64, y: i64, length: f64| x >= 0 && y >= 0 && x < w && y < h && visit(Cell::new(x as usize, y as usize), length);
    let [x0, y0] = grid.world_to_grid(a);
    let [x1, y1] = grid.world_to_grid(b);
    let total = dist(a, b) as f64;
    let (mut cx, mut cy) = (x0.floor() as i64, y0.floor() as i64);
    let (ex, ey) = (x1.floor() as i64, y1.floor() as i64);
    let (dx, dy) = (x1 - x0, y1 - y0);
    let step_x = if dx > 0.0 { 1 } else { -1 };
    let step_y = if dy > 0.0 { 1 } else { -1 };
    let t_delta_x = if dx != 0.0 { 1.0 / dx.abs() } else { f64::INFINITY };
    let t_delta_y = if dy != 0.0 { 1.0 / dy.abs() } else { f64::INFINITY };
    let first_boundary = |c: i64, p: f64, d: f64| {
        if d > 0.0 {
            (c as f64 + 1.0 - p) / d
        } else if d < 0.0 {
            (p - c as f64) / -d
        } else {
            f64::INFINITY
        }
    };
    let span_cells = dx.abs().max(dy.abs());
    let mut t_max_x = first_boundary(cx, x0, dx);
    let mut t_max_y = first_boundary(cy, y0, dy);
    // Manhattan distance in cells bounds the number of steps even if
    // rounding leaves the walk one cell short of (ex, ey).
    let budget = (ex - cx).abs() + (ey - cy).abs();
    let mut steps = 0;
    let mut t_entered = 0.0f64;
    while (cx, cy) != (ex, ey) && steps < budget {
        let t_exit = t_max_x.min(t_max_y).min(1.0);
        if !visit_xy(cx, cy, (t_exit - t_entered) * total) {
            return false;
        }
        t_entered = t_exit;
        if (t_max_x - t_max_y).abs() * span_cells < CORNER_TOLERANCE_CELLS {
            // Through (or within rounding of) a corner: both side cells count as touched.
            if !visit_xy(cx + step_x, cy, 0.0) || !visit_xy(cx, cy + step_y, 0.0) {
                return false;
            }
            cx += step_x;
            cy += step_y;
            t_max_x += t_delta_x;
            t_max_y += t_delta_y;
            steps += 2;
        } else if t_max_x < t_max_y {
            cx += step_x;
            t_max_x += t_delta_x;
            steps += 1;
        } else {
            cy += step_y;
            t_max_y += t_delta_y;
            steps += 1;
        }
    }
    visit_xy(cx, cy, (1.0 - t_entered).max(0.0) * total)
}

/// Points along `polyline` no more than `spacing` apart; every vertex is
/// kept (so consecutive waypoints never cut a corner), the first vertex is
/// dropped (the robot is there) and the last is the goal.
pub fn resample(polyline: &[[f32; 2]], spacing: f32) -> Vec<[f32; 2]> {
    let mut out = Vec::new();
    for w in polyline.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = dist(a, b);
        let pieces = (len / spacing.max(1e-3)).ceil().max(1.0) as usize;
        for k in 1..pieces {
            let t = k as f32 / pieces as f32;
            out.push([a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]);
        }
        // The vertex itself, not a+(b-a)*1, which can round off it.
        out.push(b);
    }
    if out.is_empty() {
        if let Some(&only) = polyline.first() {
            out.push(only);
        }
    }
    out
}

pub(crate) fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Total length of a polyline, m.
pub fn polyline_length(points: &[[f32; 2]]) -> f32 {
    points.windows(2).map(|w| dist(w[0], w[1])).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::GridConfig;

    fn open_cfg() -> GridConfig {
        GridConfig { robot_radius: 0.0, safety_margin: 0.0, clearance_cost_weight: 0.0, ..GridConfig::default() }
    }

    fn grid_from_ascii(rows: &[&str]) -> OccupancyGrid {
        // Row 0 of the picture is the top (max y), as it reads.
        let height = rows.len();
        let width = rows[0].len();
        let mut occupied = vec![false; width * height];
        for (r, row) in rows.iter().enumerate() {
            for (x, ch) in row.chars().enumerate() {
                occupied[(height - 1 - r) * width + x] = ch == '#';
            }
        }
        OccupancyGrid::from_occupancy([0.0, 0.0], 1.0, width, height, occupied, &open_cfg()).expect("valid grid")
    }

    fn centre(x: usize, y: usize) -> [f32; 2] {
        [x as f32 + 0.5, y as f32 + 0.5]
    }

    #[test]
    fn straight_corridor_costs_its_length() {
        let grid = grid_from_ascii(&["......"]);
        let path = Planner::new().plan_cells(&grid, centre(0, 0), centre(5, 0)).expect("open");
        assert_eq!(path.cells.len(), 6);
        assert!((path.cost - 5.0).abs() < 1e-9);
    }

    #[test]
    fn diagonal_gap_between_two_blocks_is_not_cut() {
        // The only connection from bottom-left to top-right is the diagonal
        // between two blocked cells; A-star must not squeeze through it.
        let grid = grid_from_ascii(&[
            "#.", //
            ".#",
        ]);
        let err = Planner::new().plan_cells(&grid, centre(0, 0), centre(1, 1)).expect_err("corner cutting forbidden");
        assert!(matches!(err, PlanError::Unreachable { .. }));
        assert!(!segment_is_clear(&grid, centre(0, 0), centre(1, 1)));
    }

    #[test]
    fn typed_errors_for_each_no_path_case() {
        let grid = grid_from_ascii(&[
            "...#.", //
            "...#.", //
            "#..##",
        ]);
        let mut planner = Planner::new();
        assert!(matches!(planner.plan_cells(&grid, [-1.0, 0.5], centre(1, 1)), Err(PlanError::OutOfBounds { which: Endpoint::Start, .. })));
        assert!(matches!(planner.plan_cells(&grid, centre(1, 1), [2.0, 7.0]), Err(PlanError::OutOfBounds { which: Endpoint::Goal, .. })));
        assert!(matches!(planner.plan_cells(&grid, [f32::NAN, 0.5], centre(1, 1)), Err(PlanError::OutOfBounds { .. })));
        assert!(matches!(planner.plan_cells(&grid, centre(0, 0), centre(1, 1)), Err(PlanError::StartInCollision { .. })));
        assert!(matches!(planner.plan_cells(&grid, centre(1, 1), centre(3, 2)), Err(PlanError::GoalInCollision { .. })));
        assert!(matches!(planner.plan_cells(&grid, centre(1, 1), centre(4, 2)), Err(PlanError::Unreachable { .. })));
    }

    #[test]
    fn same_cell_plan_is_trivial() {
        let grid = grid_from_ascii(&["..."]);
        let plan = Planner::new().plan_route(&grid, [0.2, 0.5], [0.7, 0.5], &RouteConfig::default()).expect("same cell");
        assert_eq!(plan.grid_path.cells.len(), 1);
        assert_eq!(plan.grid_path.cost, 0.0);
        assert_eq!(plan.polyline, vec![[0.2, 0.5], [0.7, 0.5]]);
        assert_eq!(plan.waypoints.last(), Some(&[0.7, 0.5]));
    }

    #[test]
    fn shortcut_straightens_open_space_and_respects_obstacles() {
        let grid = grid_from_ascii(&[
            "..........", //
            "..........", //
            "....#.....", //
            "....#.....", //
            "....#.....",
        ]);
        let cfg = RouteConfig::default();
        let plan = Planner::new().plan_route(&grid, centre(0, 0), centre(9, 0), &cfg).expect("around the wall");
        assert!(plan.polyline.len() < plan.grid_path.cells.len());
        assert!(plan.route_length() <= plan.grid_path.length(&grid) + 1e-4);
        for w in plan.polyline.windows(2) {
            assert!(segment_is_clear(&grid, w[0], w[1]), "segment {w:?} crosses the wall");
        }
    }

    #[test]
    fn segment_cost_integrates_length_times_cost() {
        let grid = grid_from_ascii(&["......"]);
        let c = segment_cost(&grid, [0.25, 0.5], [5.75, 0.5]).expect("free");
        assert!((c - 5.5).abs() < 1e-6, "cost {c}");
        let diag = grid_from_ascii(&["....", "....", "....", "...."]);
        let c = segment_cost(&diag, [0.5, 0.5], [3.5, 3.5]).expect("free");
        assert!((c - 3.0 * SQRT_2).abs() < 1e-5, "diagonal cost {c}");
        let walled = grid_from_ascii(&["..#..."]);
        assert_eq!(segment_cost(&walled, [0.5, 0.5], [5.5, 0.5]), None);
    }

    #[test]
    fn shortcut_keeps_clearance_where_it_is_cheap() {
        // With a strong clearance cost, a route past a wall end should not
        // be smoothed into the high-cost band next to the wall.
        let cfg = GridConfig { resolution: 0.1, robot_radius: 0.2, safety_margin: 0.0, clearance_cost_weight: 5.0, clearance_cost_range: 1.0, bounds_are_walls: false };
        let (w, h) = (80, 60);
        let mut occupied = vec![false; w * h];
        for y in 0..40 {
            occupied[y * w + 40] = true;
        }
        let grid = OccupancyGrid::from_occupancy([0.0, 0.0], 0.1, w, h, occupied, &cfg).expect("valid");
        let plan = Planner::new().plan_route(&grid, [1.05, 1.05], [7.05, 1.05], &RouteConfig::default()).expect("around");
        let smoothed: f64 = plan.polyline.windows(2).map(|s| segment_cost(&grid, s[0], s[1]).expect("clear")).sum();
        assert!(smoothed <= plan.grid_path.cost + 1e-6, "smoothing raised the cost: {smoothed} > {}", plan.grid_path.cost);
    }

    #[test]
    fn waypoints_are_spaced_and_keep_corners() {
        let poly = [[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]];
        let wps = resample(&poly, 0.5);
        assert_eq!(wps.len(), 6);
        assert!(wps.contains(&[2.0, 0.0]));
        assert_eq!(wps.last(), Some(&[2.0, 1.0]));
        let mut prev = poly[0];
        for w in &wps {
            assert!(dist(prev, *w) <= 0.5 + 1e-5);
            prev = *w;
        }
    }

    #[test]
    fn goal_field_paths_cost_what_astar_finds() {
        let grid = grid_from_ascii(&[
            "..........", //
            "...####...", //
            ".....#....", //
            "...#.#.##.", //
            "...#......",
        ]);
        let goal = Cell::new(9, 2);
        let mut planner = Planner::new();
        let field = planner.goal_field(&grid, goal);
        for y in 0..grid.height() {
            for x in 0..grid.width() {
                let start = Cell::new(x, y);
                match (planner.search(&grid, start, goal), field.path_from(start)) {
                    (Some(a), Some(f)) => {
                        assert!((a.cost - f.cost).abs() < 1e-9, "{start:?}: A* {} field {}", a.cost, f.cost);
                        assert_eq!(f.cells.first(), Some(&start));
                        assert_eq!(f.cells.last(), Some(&goal));
                    }
                    (None, None) => {}
                    (a, f) => panic!("{start:?}: A* {a:?} but field {f:?}"),
                }
            }
        }
        assert_eq!(field.path_from(Cell::new(40, 0)), None, "off the grid");
    }

    #[test]
    fn planning_is_deterministic_across_reuse() {
        let grid = grid_from_ascii(&[
            "..........", //
            "...####...", //
            "..........", //
            "...####...", //
            "..........",
        ]);
        let mut planner = Planner::new();
        let first = planner.plan_cells(&grid, centre(0, 2), centre(9, 2)).expect("path");
        for _ in 0..3 {
            let _ = planner.plan_cells(&grid, centre(9, 4), centre(0, 0));
            assert_eq!(planner.plan_cells(&grid, centre(0, 2), centre(9, 2)).expect("path"), first);
        }
        assert_eq!(Planner::new().plan_cells(&grid, centre(0, 2), centre(9, 2)).expect("path"), first);
    }
}
