//! The `lpnav plan` command: plan a layout's spawn -> goal route and draw
//! grid, inflation, clearance cost, A-star cells, route and waypoints.

use std::fmt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use lpnav_plot::{Canvas, HAlign, Painter, PixelRect, Rgba, TextStyle, VAlign, View};
use lpnav_proto::layout::LayoutSpec;

use crate::astar::{Planner, RoutePlan};
use crate::config::TeacherConfig;
use crate::error::TeacherError;
use crate::grid::OccupancyGrid;
use crate::layout_io::load_layout;

/// Options of the plan command.
#[derive(Debug, Clone)]
pub struct PlanCommandOptions {
    pub config: TeacherConfig,
    /// Picture scale; lowered automatically so the map stays within
    /// [`MAX_MAP_PIXELS`] on its longer side.
    pub pixels_per_metre: f32,
    /// Plan from here instead of the layout's spawn.
    pub start: Option<[f32; 2]>,
    /// Plan to here instead of the layout's goal.
    pub goal: Option<[f32; 2]>,
}

impl Default for PlanCommandOptions {
    fn default() -> Self {
        Self { config: TeacherConfig::default(), pixels_per_metre: 40.0, start: None, goal: None }
    }
}

/// Longest side of the map area, px: big enough to see 5 cm cells of a
/// 20 m room, small enough to open anywhere.
pub const MAX_MAP_PIXELS: f32 = 1600.0;

/// What the plan command found.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanReport {
    pub layout_path: PathBuf,
    pub png_path: PathBuf,
    pub start: [f32; 2],
    pub goal: [f32; 2],
    /// Shortcut route length L_obj, m.
    pub route_length: f32,
    /// Length of the raw 8-connected cell path, m.
    pub grid_path_length: f32,
    pub straight_line_distance: f32,
    pub polyline: Vec<[f32; 2]>,
    pub waypoints: Vec<[f32; 2]>,
    pub expanded_cells: usize,
    /// Grid size in cells (width, height).
    pub grid_cells: (usize, usize),
    pub resolution: f32,
    pub grid_build_time: Duration,
    /// A-star plus shortcutting and waypoint extraction.
    pub plan_time: Duration,
}

impl fmt::Display for PlanReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "layout      {}", self.layout_path.display())?;
        writeln!(f, "picture     {}", self.png_path.display())?;
        writeln!(f, "start/goal  ({:.2}, {:.2}) -> ({:.2}, {:.2})", self.start[0], self.start[1], self.goal[0], self.goal[1])?;
        writeln!(
            f,
            "route       {:.2} m (cell path {:.2} m, straight line {:.2} m)",
            self.route_length, self.grid_path_length, self.straight_line_distance
        )?;
        writeln!(f, "waypoints   {} (corners {})", self.waypoints.len(), self.polyline.len().saturating_sub(2))?;
        writeln!(
            f,
            "grid        {} x {} cells at {:.3} m, built in {:.2} ms",
            self.grid_cells.0,
            self.grid_cells.1,
            self.resolution,
            self.grid_build_time.as_secs_f64() * 1e3
        )?;
        write!(f, "plan        {:.2} ms, {} cells expanded", self.plan_time.as_secs_f64() * 1e3, self.expanded_cells)
    }
}

/// Reads a layout (TOML or JSON by extension), plans its spawn -> goal
/// route and writes a picture to `png_out`. When no route exists the
/// picture is still written (showing why) and the planning error returned.
pub fn run_plan_command(layout_path: &Path, png_out: &Path, opts: &PlanCommandOptions) -> Result<PlanReport, TeacherError> {
    opts.config.validate()?;
    let layout = load_layout(layout_path)?;
    let start = opts.start.unwrap_or([layout.spawn.x, layout.spawn.y]);
    let goal = opts.goal.unwrap_or(layout.goal);

    let t0 = Instant::now();
    let grid = OccupancyGrid::from_layout(&layout, &opts.config.grid)?;
    let grid_build_time = t0.elapsed();
    let t1 = Instant::now();
    let planned = Planner::new().plan_route(&grid, start, goal, &opts.config.route);
    let plan_time = t1.elapsed();

    let name = layout_path.file_name().map_or_else(|| layout_path.display().to_string(), |n| n.to_string_lossy().into_owned());
    let header = format!("{name}: {:?} layout, seed {}", layout.family, layout.seed);
    let (summary, plan) = match &planned {
        Ok(plan) => (
            format!(
                "route {:.2} m  (cells {:.2} m, straight {:.2} m)  {} waypoints  plan {:.1} ms",
                plan.route_length(),
                plan.grid_path.length(&grid),
                crate::astar::dist(start, goal),
                plan.waypoints.len(),
                plan_time.as_secs_f64() * 1e3
            ),
            Some(plan),
        ),
        Err(e) => (format!("NO PATH: {e}"), None),
    };
    let picture = PlanPicture { layout: &layout, grid: &grid, plan, start, goal, config: &opts.config };
    let canvas = picture.render(&[header, summary], opts.pixels_per_metre);
    canvas.save_png(png_out).map_err(|source| TeacherError::Picture { path: png_out.to_path_buf(), source })?;

    let plan = planned?;
    Ok(PlanReport {
        layout_path: layout_path.to_path_buf(),
        png_path: png_out.to_path_buf(),
        start,
        goal,
        route_length: plan.route_length(),
        grid_path_length: plan.grid_path.length(&grid),
        straight_line_distance: crate::astar::dist(start, goal),
        polyline: plan.polyline.clone(),
        waypoints: plan.waypoints.clone(),
        expanded_cells: plan.grid_path.expanded,
        grid_cells: (grid.width(), grid.height()),
        resolution: grid.resolution(),
        grid_build_time,
        plan_time,
    })
}

const OBSTACLE: Rgba = Rgba::rgb(55, 60, 72);
const INFLATED: Rgba = Rgba::rgb(246, 196, 196);
const COST_TINT: Rgba = Rgba::rgb(255, 226, 170);
const CELL_PATH: Rgba = Rgba::rgb(150, 150, 150);
const ROUTE: Rgba = Rgba::rgb(31, 100, 200);
const WAYPOINT: Rgba = Rgba::rgb(15, 55, 130);
const START: Rgba = Rgba::rgb(40, 155, 60);
const GOAL: Rgba = Rgba::rgb(205, 40, 45);
const METRE_GRID: Rgba = Rgba::rgb(0, 0, 0);

const LEGEND_ENTRIES: [(&str, Rgba, SwatchKind); 8] = [
    ("obstacle", OBSTACLE, SwatchKind::Block),
    ("inflated", INFLATED, SwatchKind::Block),
    ("clearance cost", COST_TINT, SwatchKind::Block),
    ("A* cells", CELL_PATH, SwatchKind::Line),
    ("route", ROUTE, SwatchKind::Line),
    ("waypoints", WAYPOINT, SwatchKind::Dot),
    ("start", START, SwatchKind::Dot),
    ("goal", GOAL, SwatchKind::Ring),
];
const LEGEND_NOTE: &str = "grid lines 1 m";
/// Swatch plus gap before an entry's name, and gap after it, px.
const SWATCH_ADVANCE: f32 = 19.0;
const ENTRY_GAP: f32 = 16.0;

#[derive(Debug, Clone, Copy)]
enum SwatchKind {
    Block,
    Line,
    Dot,
    Ring,
}

/// Width of the legend row at text scale 1, px.
fn legend_width() -> f32 {
    let text = |t: &str| lpnav_plot::font::text_size(t, 1).0 as f32;
    LEGEND_ENTRIES.iter().map(|(name, _, _)| SWATCH_ADVANCE + text(name) + ENTRY_GAP).sum::<f32>() + text(LEGEND_NOTE)
}

/// A top-down picture of a layout, its planning grid and (optionally) a route.
pub struct PlanPicture<'a> {
    pub layout: &'a LayoutSpec,
    pub grid: &'a OccupancyGrid,
    pub plan: Option<&'a RoutePlan>,
    pub start: [f32; 2],
    pub goal: [f32; 2],
    pub config: &'a TeacherConfig,
}

impl PlanPicture<'_> {
    /// Renders with `header_lines` above the map.
    pub fn render(&self, header_lines: &[String], pixels_per_metre: f32) -> Canvas {
        let bounds = self.grid.bounds();
        let (ww, wh) = (bounds[2] - bounds[0], bounds[3] - bounds[1]);
        let ppm = pixels_per_metre.max(1.0).min(MAX_MAP_PIXELS / ww.max(wh));
        let margin = 28.0;
        let header_h = 14.0 + header_lines.len() as f32 * 22.0;
        let legend_h = 40.0;
        let map_w = (ww * ppm).round();
        let text_w = header_lines.iter().map(|l| lpnav_plot::font::text_size(l, 2).0).max().unwrap_or(0) as f32;
        let width = (map_w + 2.0 * margin).max(text_w + 2.0 * margin).max(legend_width() + 2.0 * margin).ceil();
        // Centre the map when the text is wider than it.
        let map = PixelRect::new(((width - map_w) / 2.0).round(), header_h, map_w, (wh * ppm).round());
        let height = (map.bottom() + legend_h + 10.0) as u32;
        let mut canvas = Canvas::new(width as u32, height, Rgba::WHITE);
        let view = View::with_scale(bounds, ppm, [map.x, map.y]);

        self.paint_grid(&mut canvas, map, &view);
        canvas.set_clip(Some(map));
        let mut painter = Painter::new(&mut canvas, view);
        self.paint_metre_grid(&mut painter, bounds);
        for obstacle in &self.layout.obstacles {
            painter.stroke_polygon(&obstacle.corners(), 1.5, Rgba::BLACK);
        }
        if let Some(plan) = self.plan {
            let cells: Vec<[f32; 2]> = plan.grid_path.cells.iter().map(|&c| self.grid.cell_center(c)).collect();
            painter.polyline(&cells, 1.5, CELL_PATH);
            painter.polyline(&plan.polyline, 3.0, ROUTE);
            for &w in &plan.waypoints {
                painter.dot(w, 3.5, Rgba::WHITE);
                painter.dot(w, 2.5, WAYPOINT);
            }
        }
        let robot_radius = self.config.grid.robot_radius;
        painter.fill_circle(self.start, robot_radius, START.with_alpha(160));
        painter.stroke_circle(self.start, robot_radius, 1.5, START);
        let yaw = if self.start == [self.layout.spawn.x, self.layout.spawn.y] { self.layout.spawn.yaw } else { 0.0 };
        let nose = [self.start[0] + yaw.cos() * robot_radius * 2.2, self.start[1] + yaw.sin() * robot_radius * 2.2];
        painter.arrow(self.start, nose, 2.0, 9.0, START);
        painter.stroke_circle(self.goal, self.config.route.reach_radius, 2.0, GOAL);
        let arm = self.config.route.reach_radius * 0.6;
        painter.line([self.goal[0] - arm, self.goal[1] - arm], [self.goal[0] + arm, self.goal[1] + arm], 2.0, GOAL);
        painter.line([self.goal[0] - arm, self.goal[1] + arm], [self.goal[0] + arm, self.goal[1] - arm], 2.0, GOAL);
        canvas.set_clip(None);
        canvas.stroke_rect(map, 1.0, Rgba::rgb(90, 90, 90));

        for (i, line) in header_lines.iter().enumerate() {
            let style = TextStyle::new(2, if i == 0 { Rgba::BLACK } else { Rgba::DARK_GREY });
            canvas.draw_text([margin, 10.0 + i as f32 * 22.0], line, &style);
        }
        self.paint_axes_labels(&mut canvas, map, &view, bounds);
        self.paint_legend(&mut canvas, map.bottom() + 16.0, ((width - legend_width()) / 2.0).round());
        canvas
    }

    /// Colours every map pixel by the grid cell under it.
    fn paint_grid(&self, canvas: &mut Canvas, map: PixelRect, view: &View) {
        let weight = self.config.grid.clearance_cost_weight.max(f32::MIN_POSITIVE);
        for py in map.y as i64..map.bottom() as i64 {
            for px in map.x as i64..map.right() as i64 {
                let world = view.to_world([px as f32 + 0.5, py as f32 + 0.5]);
                let Some(cell) = self.grid.world_to_cell(world) else { continue };
                let color = if self.grid.is_occupied(cell) {
                    OBSTACLE
                } else if let Some(cost) = self.grid.cell_cost(cell) {
                    Rgba::WHITE.lerp(COST_TINT, (cost - 1.0) / weight)
                } else {
                    INFLATED
                };
                canvas.put_pixel(px, py, color);
            }
        }
    }

    /// Faint lines every metre, so distances can be read off the picture.
    fn paint_metre_grid(&self, painter: &mut Painter, bounds: [f32; 4]) {
        let faint = METRE_GRID.with_alpha(22);
        for x in (bounds[0].ceil() as i64)..=(bounds[2].floor() as i64) {
            painter.line([x as f32, bounds[1]], [x as f32, bounds[3]], 1.0, faint);
        }
        for y in (bounds[1].ceil() as i64)..=(bounds[3].floor() as i64) {
            painter.line([bounds[0], y as f32], [bounds[2], y as f32], 1.0, faint);
        }
    }

    /// Metre labels along the bottom and left edges, every 2 m (or wider on
    /// big maps so labels never collide).
    fn paint_axes_labels(&self, canvas: &mut Canvas, map: PixelRect, view: &View, bounds: [f32; 4]) {
        let step = [1i64, 2, 5, 10, 20, 50].into_iter().find(|&s| s as f32 * view.scale() >= 44.0).unwrap_or(100);
        let style_x = TextStyle::new(1, Rgba::DARK_GREY).align(HAlign::Center, VAlign::Top);
        let style_y = TextStyle::new(1, Rgba::DARK_GREY).align(HAlign::Right, VAlign::Middle);
        for x in (bounds[0].ceil() as i64)..=(bounds[2].floor() as i64) {
            if x % step == 0 {
                let p = view.to_px([x as f32, bounds[1]]);
                canvas.line([p[0], map.bottom()], [p[0], map.bottom() + 3.0], 1.0, Rgba::DARK_GREY);
                canvas.draw_text([p[0], map.bottom() + 4.0], &x.to_string(), &style_x);
            }
        }
        for y in (bounds[1].ceil() as i64)..=(bounds[3].floor() as i64) {
            if y % step == 0 {
                let p = view.to_px([bounds[0], y as f32]);
                canvas.line([map.x - 3.0, p[1]], [map.x, p[1]], 1.0, Rgba::DARK_GREY);
                canvas.draw_text([map.x - 4.0, p[1]], &y.to_string(), &style_y);
            }
        }
    }

    fn paint_legend(&self, canvas: &mut Canvas, y: f32, x0: f32) {
        let style = TextStyle::new(1, Rgba::BLACK).align(HAlign::Left, VAlign::Middle);
        let mut x = x0;
        let cy = y + 10.0;
        for (name, color, kind) in LEGEND_ENTRIES {
            match kind {
                SwatchKind::Block => {
                    canvas.fill_rect(PixelRect::new(x, cy - 5.0, 14.0, 10.0), color);
                    canvas.stroke_rect(PixelRect::new(x, cy - 5.0, 14.0, 10.0), 1.0, Rgba::rgb(120, 120, 120));
                }
                SwatchKind::Line => canvas.line([x, cy], [x + 14.0, cy], 3.0, color),
                SwatchKind::Dot => canvas.fill_circle([x + 7.0, cy], 4.0, color),
                SwatchKind::Ring => canvas.stroke_circle([x + 7.0, cy], 5.0, 2.0, color),
            }
            let r = canvas.draw_text([x + SWATCH_ADVANCE, cy], name, &style);
            x = r.right() + ENTRY_GAP;
        }
        canvas.draw_text([x, cy], LEGEND_NOTE, &TextStyle::new(1, Rgba::DARK_GREY).align(HAlign::Left, VAlign::Middle));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/layouts").join(name)
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("lpnav-teacher-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir is writable");
        dir.join(name)
    }

    #[test]
    fn plans_and_draws_the_open_wall() {
        let png = scratch("open_wall.png");
        let report = run_plan_command(&shipped("open_wall.toml"), &png, &PlanCommandOptions::default()).expect("plans");
        assert!(report.route_length > report.straight_line_distance, "the wall forces a detour");
        assert!(report.route_length <= report.grid_path_length + 1e-3);
        assert_eq!(report.waypoints.last().copied(), Some(report.goal));
        let picture = Canvas::load_png(&png).expect("picture decodes");
        assert!(picture.width() >= 400 && picture.height() >= 300);
        assert!(picture.pixels().any(|p| p == ROUTE), "route drawn");
        assert!(picture.pixels().any(|p| p == OBSTACLE), "obstacle drawn");
        assert!(report.to_string().contains("route"));
    }

    #[test]
    fn unreachable_goal_still_draws_and_returns_the_error() {
        let png = scratch("blocked.png");
        let opts = PlanCommandOptions { goal: Some([4.0, 0.0]), ..PlanCommandOptions::default() };
        let err = run_plan_command(&shipped("open_wall.toml"), &png, &opts).expect_err("goal inside the wall");
        assert!(matches!(err, TeacherError::Plan(crate::error::PlanError::GoalInCollision { .. })), "{err}");
        assert!(Canvas::load_png(&png).is_ok());
    }

    #[test]
    fn unwritable_picture_names_the_path() {
        let png = Path::new("/nonexistent-dir/plan.png");
        let err = run_plan_command(&shipped("open_wall.toml"), png, &PlanCommandOptions::default()).expect_err("cannot write");
        assert!(matches!(err, TeacherError::Picture { .. }) && err.to_string().contains("plan.png"), "{err}");
    }
}
