//! Occupancy grid rasterised from a [`LayoutSpec`], with an exact Euclidean
//! distance transform that drives both obstacle inflation and the clearance
//! cost, so neither needs a per-obstacle loop at planning time.

use lpnav_proto::layout::{BoxObstacle, LayoutSpec};

use crate::config::GridConfig;
use crate::error::GridError;

/// Upper bound on grid cells: 25M cells (250 m x 250 m at 5 cm) keeps a
/// mistyped resolution from allocating gigabytes.
pub const MAX_CELLS: usize = 25_000_000;

/// A grid cell by column (`x`, east) and row (`y`, north).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Cell {
    pub x: usize,
    pub y: usize,
}

impl Cell {
    pub const fn new(x: usize, y: usize) -> Self {
        Self { x, y }
    }
}

/// Planning grid over a layout's bounds. Row 0 is the southern (min y) edge.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    origin: [f32; 2],
    resolution: f32,
    width: usize,
    height: usize,
    inflation_radius: f32,
    /// Obstacle footprints as rasterised.
    occupied: Vec<bool>,
    /// Distance from each cell centre to the nearest occupied cell centre
    /// (or bounds edge when bounds are walls), m; infinite if none.
    clearance: Vec<f32>,
    /// Occupied, or closer than the inflation radius to an occupied cell.
    blocked: Vec<bool>,
    /// Traversal cost multiplier (>= 1) of free cells, infinity when
    /// blocked: the search reads one array per neighbour instead of two.
    cost: Vec<f32>,
}

impl OccupancyGrid {
    /// Rasterises `layout`'s obstacles over its bounds. A cell is occupied
    /// when its centre is within half a cell of a box footprint, so walls
    /// thinner than a cell still form an unbroken line of cells.
    pub fn from_layout(layout: &LayoutSpec, cfg: &GridConfig) -> Result<Self, GridError> {
        let (origin, width, height) = grid_extent(layout.bounds, cfg.resolution)?;
        let mut occupied = vec![false; width * height];
        for (index, obstacle) in layout.obstacles.iter().enumerate() {
            if !obstacle_is_valid(obstacle) {
                return Err(GridError::BadObstacle { index });
            }
            rasterise_box(obstacle, origin, cfg.resolution, width, height, &mut occupied);
        }
        Ok(Self::build(origin, cfg.resolution, width, height, occupied, cfg))
    }

    /// A grid from explicit occupancy (row-major, row 0 at `origin`'s y);
    /// used for synthetic tests and maps that do not come from a layout.
    pub fn from_occupancy(
        origin: [f32; 2],
        resolution: f32,
        width: usize,
        height: usize,
        occupied: Vec<bool>,
        cfg: &GridConfig,
    ) -> Result<Self, GridError> {
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(GridError::BadResolution(resolution));
        }
        let bounds = [origin[0], origin[1], origin[0] + width as f32 * resolution, origin[1] + height as f32 * resolution];
        if width == 0 || height == 0 || !bounds.iter().all(|v| v.is_finite()) {
            return Err(GridError::BadBounds(bounds));
        }
        if width.saturating_mul(height) > MAX_CELLS {
            return Err(GridError::TooLarge { width, height, limit: MAX_CELLS });
        }
        if occupied.len() != width * height {
            return Err(GridError::OccupancyLength { width, height, found: occupied.len() });
        }
        Ok(Self::build(origin, resolution, width, height, occupied, cfg))
    }

    fn build(origin: [f32; 2], resolution: f32, width: usize, height: usize, occupied: Vec<bool>, cfg: &GridConfig) -> Self {
        let mut clearance = euclidean_distance_transform(&occupied, width, height);
        for d in clearance.iter_mut() {
            *d *= resolution;
        }
        if cfg.bounds_are_walls {
            for y in 0..height {
                for x in 0..width {
                    // Distance from the cell centre to the nearest grid edge.
                    let edge = (x.min(width - 1 - x).min(y).min(height - 1 - y) as f32 + 0.5) * resolution;
                    let d = &mut clearance[y * width + x];
                    *d = d.min(edge);
                }
            }
        }
        let inflation_radius = cfg.inflation_radius();
        let blocked: Vec<bool> = occupied.iter().zip(&clearance).map(|(&occ, &d)| occ || d < inflation_radius).collect();
        let cost = clearance
            .iter()
            .zip(&blocked)
            .map(|(&d, &b)| if b { f32::INFINITY } else { clearance_cost(d, inflation_radius, cfg.clearance_cost_weight, cfg.clearance_cost_range) })
            .collect();
        Self { origin, resolution, width, height, inflation_radius, occupied, clearance, blocked, cost }
    }

    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    pub fn resolution(&self) -> f32 {
        self.resolution
    }
    pub fn inflation_radius(&self) -> f32 {
        self.inflation_radius
    }
    /// World coordinates of the grid's south-west corner.
    pub fn origin(&self) -> [f32; 2] {
        self.origin
    }
    /// World rectangle the grid covers, [min_x, min_y, max_x, max_y].
    pub fn bounds(&self) -> [f32; 4] {
        [
            self.origin[0],
            self.origin[1],
            self.origin[0] + self.width as f32 * self.resolution,
            self.origin[1] + self.height as f32 * self.resolution,
        ]
    }
    pub fn cell_count(&self) -> usize {
        self.width * self.height
    }

    /// Row-major index of `cell`.
    pub fn index(&self, cell: Cell) -> usize {
        cell.y * self.width + cell.x
    }
    /// The cell with row-major `index`.
    pub fn cell_at(&self, index: usize) -> Cell {
        Cell::new(index % self.width, index / self.width)
    }

    /// The cell containing world point `p`, or None outside the grid.
    pub fn world_to_cell(&self, p: [f32; 2]) -> Option<Cell> {
        let gx = (p[0] - self.origin[0]) / self.resolution;
        let gy = (p[1] - self.origin[1]) / self.resolution;
        if !(gx >= 0.0 && gy >= 0.0) {
            return None;
        }
        let (x, y) = (gx as usize, gy as usize);
        (x < self.width && y < self.height).then_some(Cell::new(x, y))
    }

    /// World coordinates of a cell centre.
    pub fn cell_center(&self, cell: Cell) -> [f32; 2] {
        [
            self.origin[0] + (cell.x as f32 + 0.5) * self.resolution,
            self.origin[1] + (cell.y as f32 + 0.5) * self.resolution,
        ]
    }

    /// Continuous grid coordinates (cells) of a world point.
    pub fn world_to_grid(&self, p: [f32; 2]) -> [f64; 2] {
        [
            (p[0] as f64 - self.origin[0] as f64) / self.resolution as f64,
            (p[1] as f64 - self.origin[1] as f64) / self.resolution as f64,
        ]
    }

    /// Part of an obstacle footprint.
    pub fn is_occupied(&self, cell: Cell) -> bool {
        self.occupied[self.index(cell)]
    }
    /// Not traversable: occupied or inside the inflation zone.
    pub fn is_blocked(&self, cell: Cell) -> bool {
        self.blocked[self.index(cell)]
    }
    /// Distance from the cell centre to the nearest occupied cell centre, m.
    pub fn clearance(&self, cell: Cell) -> f32 {
        self.clearance[self.index(cell)]
    }

    /// Traversal cost per metre through `cell` (>= 1), None when blocked.
    /// A move between neighbours costs its length times the mean of the two
    /// cells' costs, so route costs do not depend on travel direction.
    pub fn cell_cost(&self, cell: Cell) -> Option<f32> {
        let i = self.index(cell);
        (!self.blocked[i]).then_some(self.cost[i])
    }
    /// Cost multiplier by row-major index; infinite when blocked.
    pub(crate) fn cost_index(&self, index: usize) -> f32 {
        self.cost[index]
    }

    /// The free cell nearest to `p` within `radius` metres (ties broken by
    /// row-major index), for starting a replan while brushing an obstacle.
    pub fn nearest_free_cell(&self, p: [f32; 2], radius: f32) -> Option<Cell> {
        let g = self.world_to_grid(p);
        if let Some(cell) = self.world_to_cell(p) {
            if !self.is_blocked(cell) {
                return Some(cell);
            }
        }
        let reach = (radius / self.resolution).ceil() as i64 + 1;
        let (cx, cy) = (g[0].floor() as i64, g[1].floor() as i64);
        let mut best: Option<(f64, Cell)> = None;
        for y in (cy - reach).max(0)..=(cy + reach).min(self.height as i64 - 1) {
            for x in (cx - reach).max(0)..=(cx + reach).min(self.width as i64 - 1) {
                let cell = Cell::new(x as usize, y as usize);
                if self.is_blocked(cell) {
                    continue;
                }
                let d = ((x as f64 + 0.5 - g[0]).powi(2) + (y as f64 + 0.5 - g[1]).powi(2)).sqrt() * self.resolution as f64;
                if d <= radius as f64 && best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, cell));
                }
            }
        }
        best.map(|(_, cell)| cell)
    }
}

/// Cost multiplier of a free cell at clearance `d`: 1 far from obstacles,
/// rising quadratically to `1 + weight` at the inflation boundary.
fn clearance_cost(d: f32, inflation: f32, weight: f32, range: f32) -> f32 {
    let beyond = d - inflation;
    if range <= 0.0 || beyond.is_nan() || beyond >= range {
        return 1.0;
    }
    let closeness = (1.0 - beyond.max(0.0) / range).clamp(0.0, 1.0);
    1.0 + weight * closeness * closeness
}

fn grid_extent(bounds: [f32; 4], resolution: f32) -> Result<([f32; 2], usize, usize), GridError> {
    if !(resolution.is_finite() && resolution > 0.0) {
        return Err(GridError::BadResolution(resolution));
    }
    let [min_x, min_y, max_x, max_y] = bounds;
    if !bounds.iter().all(|v| v.is_finite()) || max_x <= min_x || max_y <= min_y {
        return Err(GridError::BadBounds(bounds));
    }
    let cols = ((max_x - min_x) / resolution).ceil();
    let rows = ((max_y - min_y) / resolution).ceil();
    if cols * rows > MAX_CELLS as f32 {
        return Err(GridError::TooLarge { width: cols as usize, height: rows as usize, limit: MAX_CELLS });
    }
    Ok(([min_x, min_y], cols as usize, rows as usize))
}

fn obstacle_is_valid(o: &BoxObstacle) -> bool {
    o.center.iter().chain(&o.half_extents).all(|v| v.is_finite()) && o.yaw.is_finite() && o.half_extents.iter().all(|&h| h >= 0.0)
}

fn rasterise_box(o: &BoxObstacle, origin: [f32; 2], res: f32, width: usize, height: usize, occupied: &mut [bool]) {
    let corners = o.corners();
    let lo_x = corners.iter().map(|c| c[0]).fold(f32::INFINITY, f32::min) - res;
    let hi_x = corners.iter().map(|c| c[0]).fold(f32::NEG_INFINITY, f32::max) + res;
    let lo_y = corners.iter().map(|c| c[1]).fold(f32::INFINITY, f32::min) - res;
    let hi_y = corners.iter().map(|c| c[1]).fold(f32::NEG_INFINITY, f32::max) + res;
    let to_col = |v: f32| ((v - origin[0]) / res).floor().clamp(0.0, width as f32) as usize;
    let to_row = |v: f32| ((v - origin[1]) / res).floor().clamp(0.0, height as f32) as usize;
    let (x0, x1) = (to_col(lo_x), (to_col(hi_x) + 1).min(width));
    let (y0, y1) = (to_row(lo_y), (to_row(hi_y) + 1).min(height));
    let half_cell = res * 0.5;
    for y in y0..y1 {
        let cy = origin[1] + (y as f32 + 0.5) * res;
        for x in x0..x1 {
            let cx = origin[0] + (x as f32 + 0.5) * res;
            if o.signed_distance([cx, cy]) < half_cell {
                occupied[y * width + x] = true;
            }
        }
    }
}

/// Exact Euclidean distance transform (Felzenszwalb & Huttenlocher's
/// separable lower-envelope method): for every cell, the distance in cells
/// to the nearest `true` cell; infinity when there is none. O(cells).
pub fn euclidean_distance_transform(occupied: &[bool], width: usize, height: usize) -> Vec<f32> {
    let mut squared = vec![f64::INFINITY; width * height];
    let longest = width.max(height);
    let mut line_in = vec![0.0f64; longest];
    let mut line_out = vec![0.0f64; longest];
    let mut sites = vec![0usize; longest];
    let mut bounds = vec![0.0f64; longest + 1];
    // Columns first: squared vertical distance to the nearest occupied cell.
    for x in 0..width {
        for y in 0..height {
            line_in[y] = if occupied[y * width + x] { 0.0 } else { f64::INFINITY };
        }
        lower_envelope(&line_in[..height], &mut line_out[..height], &mut sites, &mut bounds);
        for y in 0..height {
            squared[y * width + x] = line_out[y];
        }
    }
    // Then rows, combining with the horizontal offset.
    for y in 0..height {
        line_in[..width].copy_from_slice(&squared[y * width..(y + 1) * width]);
        lower_envelope(&line_in[..width], &mut line_out[..width], &mut sites, &mut bounds);
        squared[y * width..(y + 1) * width].copy_from_slice(&line_out[..width]);
    }
    squared.into_iter().map(|d| d.sqrt() as f32).collect()
}

/// 1-D squared distance transform: `out[q] = min_p (q - p)^2 + f[p]`.
/// Only finite samples become parabola sites, which keeps the intersection
/// arithmetic free of infinity minus infinity.
fn lower_envelope(f: &[f64], out: &mut [f64], sites: &mut [usize], bounds: &mut [f64]) {
    let n = f.len();
    let mut k: usize = 0;
    let mut any = false;
    for q in 0..n {
        if !f[q].is_finite() {
            continue;
        }
        if !any {
            any = true;
            sites[0] = q;
            bounds[0] = f64::NEG_INFINITY;
            bounds[1] = f64::INFINITY;
            continue;
        }
        let qf = q as f64;
        loop {
            let p = sites[k];
            let pf = p as f64;
            let s = ((f[q] + qf * qf) - (f[p] + pf * pf)) / (2.0 * qf - 2.0 * pf);
            // bounds[0] is -inf, so popping always stops at the first site.
            if k > 0 && s <= bounds[k] {
                k -= 1;
                continue;
            }
            k += 1;
            sites[k] = q;
            bounds[k] = s;
            bounds[k + 1] = f64::INFINITY;
            break;
        }
    }
    if !any {
        out.fill(f64::INFINITY);
        return;
    }
    let mut k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        let qf = q as f64;
        while bounds[k + 1] < qf {
            k += 1;
        }
        let p = sites[k];
        *o = (qf - p as f64).powi(2) + f[p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lpnav_proto::layout::{LayoutFamily, Pose2};

    fn brute_force_edt(occupied: &[bool], width: usize, height: usize) -> Vec<f32> {
        (0..width * height)
            .map(|i| {
                let (x, y) = ((i % width) as f32, (i / width) as f32);
                (0..width * height)
                    .filter(|&j| occupied[j])
                    .map(|j| (((j % width) as f32 - x).powi(2) + ((j / width) as f32 - y).powi(2)).sqrt())
                    .fold(f32::INFINITY, f32::min)
            })
            .collect()
    }

    #[test]
    fn distance_transform_matches_brute_force() {
        // A fixed pseudo-random pattern (LCG) keeps the test deterministic.
        let (w, h) = (23, 17);
        let mut state = 12345u32;
        let occupied: Vec<bool> = (0..w * h)
            .map(|_| {
                state = state.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                // About one cell in eleven occupied.
                (state >> 16) % 100 < 9
            })
            .collect();
        let fast = euclidean_distance_transform(&occupied, w, h);
        let slow = brute_force_edt(&occupied, w, h);
        for (i, (a, b)) in fast.iter().zip(&slow).enumerate() {
            assert!((a - b).abs() < 1e-4, "cell {i}: {a} vs {b}");
        }
    }

    #[test]
    fn distance_transform_of_empty_grid_is_infinite() {
        let d = euclidean_distance_transform(&[false; 12], 4, 3);
        assert!(d.iter().all(|v| v.is_infinite()));
    }

    fn wall_layout() -> LayoutSpec {
        LayoutSpec {
            family: LayoutFamily::OpenWall,
            seed: 0,
            bounds: [-1.0, -3.0, 9.0, 3.0],
            obstacles: vec![BoxObstacle::aabb([4.0, 0.0], [0.1, 2.0], 1.0)],
            spawn: Pose2::default(),
            goal: [8.0, 0.0],
        }
    }

    #[test]
    fn wall_is_rasterised_and_inflated() {
        let cfg = GridConfig::default();
        let grid = OccupancyGrid::from_layout(&wall_layout(), &cfg).expect("valid layout");
        assert_eq!((grid.width(), grid.height()), (200, 120));
        let at = |x: f32, y: f32| grid.world_to_cell([x, y]).expect("inside");
        assert!(grid.is_occupied(at(4.0, 0.0)));
        assert!(!grid.is_occupied(at(4.3, 0.0)));
        assert!(grid.is_blocked(at(4.3, 0.0)), "within robot radius + margin");
        assert!(!grid.is_blocked(at(4.6, 0.0)));
        assert!(!grid.is_blocked(at(4.0, 2.6)), "past the wall end");
        let c = grid.clearance(at(5.0, 0.0));
        assert!((c - 0.9).abs() < 0.06, "clearance {c}");
        assert!(grid.cell_cost(at(4.6, 0.0)).expect("free") > grid.cell_cost(at(6.0, 0.0)).expect("free"));
        assert_eq!(grid.cell_cost(at(6.0, 0.0)), Some(1.0));
    }

    #[test]
    fn thin_rotated_wall_has_no_gaps() {
        let mut layout = wall_layout();
        layout.obstacles = vec![BoxObstacle { center: [4.0, 0.0], half_extents: [0.01, 2.0], yaw: 0.5, height: 1.0 }];
        let cfg = GridConfig { robot_radius: 0.0, safety_margin: 0.0, ..GridConfig::default() };
        let grid = OccupancyGrid::from_layout(&layout, &cfg).expect("valid");
        // Every row the wall spans holds at least one occupied cell.
        let (lo, hi) = (grid.world_to_cell([0.0, -1.7]).expect("in").y, grid.world_to_cell([0.0, 1.7]).expect("in").y);
        for y in lo..=hi {
            assert!((0..grid.width()).any(|x| grid.is_occupied(Cell::new(x, y))), "row {y} has a hole");
        }
    }

    #[test]
    fn bounds_as_walls_inflate_the_border() {
        let mut layout = wall_layout();
        layout.obstacles.clear();
        let open = OccupancyGrid::from_layout(&layout, &GridConfig::default()).expect("valid");
        let walled = OccupancyGrid::from_layout(&layout, &GridConfig { bounds_are_walls: true, ..GridConfig::default() }).expect("valid");
        let corner = Cell::new(0, 0);
        assert!(!open.is_blocked(corner));
        assert!(walled.is_blocked(corner));
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let mut layout = wall_layout();
        let cfg = GridConfig::default();
        layout.bounds = [1.0, 0.0, 0.0, 1.0];
        assert!(matches!(OccupancyGrid::from_layout(&layout, &cfg), Err(GridError::BadBounds(_))));
        layout = wall_layout();
        layout.obstacles[0].half_extents[0] = f32::NAN;
        assert!(matches!(OccupancyGrid::from_layout(&layout, &cfg), Err(GridError::BadObstacle { index: 0 })));
        let tiny = GridConfig { resolution: 1e-5, ..GridConfig::default() };
        assert!(matches!(OccupancyGrid::from_layout(&wall_layout(), &tiny), Err(GridError::TooLarge { .. })));
        let zero = GridConfig { resolution: 0.0, ..GridConfig::default() };
        assert!(matches!(OccupancyGrid::from_layout(&wall_layout(), &zero), Err(GridError::BadResolution(_))));
        assert!(matches!(
            OccupancyGrid::from_occupancy([0.0, 0.0], 1.0, 3, 3, vec![false; 8], &cfg),
            Err(GridError::OccupancyLength { found: 8, .. })
        ));
    }

    #[test]
    fn nearest_free_cell_escapes_the_inflation_zone() {
        let grid = OccupancyGrid::from_layout(&wall_layout(), &GridConfig::default()).expect("valid");
        let inside = [4.25, 0.0];
        assert!(grid.is_blocked(grid.world_to_cell(inside).expect("in")));
        let free = grid.nearest_free_cell(inside, 0.4).expect("free cell within 0.4 m");
        assert!(!grid.is_blocked(free));
        assert!(grid.cell_center(free)[0] > 4.4);
        assert!(grid.nearest_free_cell(inside, 0.05).is_none());
    }
}
