//! The report's PNGs: representative trajectories per task (the same
//! episodes under R1, T1 (PP) and the planner-free planners, as in the
//! paper's diagnostics figure), an aggregate bar chart per task, and the
//! open-wall ablation chart. All text is ASCII: the plot font has no "±".
//!
//! ```
//! use lpnav_report::figures::{aggregate_figure, FigureOptions};
//! use lpnav_report::summary::Summaries;
//! use lpnav_report::synthetic::{self, SyntheticConfig};
//! use lpnav_report::Task;
//!
//! let records = synthetic::evaluation(&SyntheticConfig { episodes: 10, ..Default::default() });
//! let s = Summaries::compute(&records, 0.98).unwrap();
//! let canvas = aggregate_figure(&s, Task::Indoor, &FigureOptions::default()).unwrap().expect("conditions present");
//! assert_eq!(canvas.width(), FigureOptions::default().width);
//! ```
use std::collections::{BTreeMap, BTreeSet};

use lpnav_plot::{
    font, BarChart, BarSeries, Canvas, HAlign, Painter, PixelRect, PlotError, Rgba, TextStyle, VAlign, View,
};
use lpnav_proto::layout::LayoutSpec;

use crate::calibration::Calibration;
use crate::record::{Condition, EpisodeRecord, PlannerMode, Task, Variant};
use crate::summary::Summaries;
use crate::tables::TABLE3_TASK;

/// Figure sizes and which episodes the trajectory figures show.
#[derive(Debug, Clone, PartialEq)]
pub struct FigureOptions {
    /// Width of every PNG, px. Heights follow from it.
    pub width: u32,
    /// Episodes (panels) per trajectory figure.
    pub trajectory_episodes: usize,
    /// The seed whose episodes are drawn; None: the lowest seed.
    pub trajectory_seed: Option<u64>,
}

impl Default for FigureOptions {
    fn default() -> Self {
        Self { width: 1200, trajectory_episodes: 3, trajectory_seed: None }
    }
}

/// A condition as the figures draw it.
#[derive(Debug, Clone, Copy)]
pub struct Style {
    pub condition: Condition,
    /// Short label for per-panel status lines.
    pub short: &'static str,
    pub color: Rgba,
    /// PP rollouts are dashed, NoPP solid, as in the paper's figures.
    pub dashed: bool,
}

/// The conditions of the trajectory and aggregate figures, in drawing
/// order, with colours that stay distinct in print.
pub const FIGURE_CONDITIONS: [Style; 4] = [
    Style { condition: Condition::R1, short: "R1", color: Rgba::rgb(205, 45, 40), dashed: false },
    Style { condition: Condition::T1, short: "T1 (PP)", color: Rgba::rgb(35, 35, 35), dashed: true },
    Style {
        condition: Condition::Planner { mode: PlannerMode::Dr, variant: Variant::Full },
        short: "DR",
        color: Rgba::rgb(31, 100, 200),
        dashed: false,
    },
    Style {
        condition: Condition::Planner { mode: PlannerMode::Odom, variant: Variant::Full },
        short: "Odom",
        color: Rgba::rgb(30, 150, 70),
        dashed: false,
    },
];

const OBSTACLE: Rgba = Rgba::rgb(120, 120, 120);
const MAP_BACKGROUND: Rgba = Rgba::rgb(250, 250, 248);
const GRID: Rgba = Rgba::rgb(228, 228, 228);
const START: Rgba = Rgba::rgb(90, 90, 90);
const GOAL: Rgba = Rgba::rgb(235, 130, 20);

/// Draws `points` (pixels) dashed, carrying the dash phase across vertices:
/// paths are sampled at 10 Hz, so per-segment dashing would restart the
/// pattern every few pixels and look solid.
fn dashed_polyline(canvas: &mut Canvas, points: &[[f32; 2]], width: f32, dash: f32, gap: f32, color: Rgba) {
    let mut on = true;
    let mut left = dash;
    for w in points.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        if !len.is_finite() || len <= 0.0 {
            continue;
        }
        let dir = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        let mut pos = 0.0;
        while pos < len {
            let step = left.min(len - pos);
            if on {
                let p = [a[0] + dir[0] * pos, a[1] + dir[1] * pos];
                let q = [a[0] + dir[0] * (pos + step), a[1] + dir[1] * (pos + step)];
                canvas.line(p, q, width, color);
            }
            pos += step;
            left -= step;
            if left <= 1e-3 {
                on = !on;
                left = if on { dash } else { gap };
            }
        }
    }
}

/// One legend item: a swatch drawn by kind, and its name.
#[derive(Debug, Clone, Copy)]
enum Swatch {
    Line(Rgba, bool),
    Dot(Rgba),
    Ring(Rgba),
    Block(Rgba),
}

/// Draws legend items centred in rows no wider than `max_width`, starting
/// at `y`; returns the y below the last row.
fn legend_rows(canvas: &mut Canvas, items: &[(Swatch, String)], y: f32, max_width: f32, scale: u32) -> f32 {
    let s = scale as f32;
    let swatch_w = 22.0 * s;
    let gap = 16.0 * s;
    let row_h = (font::LINE_HEIGHT * scale) as f32 + 6.0 * s;
    let widths: Vec<f32> = items.iter().map(|(_, n)| swatch_w + 5.0 * s + font::text_size(n, scale).0 as f32).collect();
    let mut rows: Vec<Vec<usize>> = vec![Vec::new()];
    let mut used = 0.0;
    for (i, w) in widths.iter().enumerate() {
        let extra = if rows.last().is_some_and(|r| r.is_empty()) { *w } else { gap + w };
        if used + extra > max_width && rows.last().is_some_and(|r| !r.is_empty()) {
            rows.push(Vec::new());
            used = *w;
        } else {
            used += extra;
        }
        if let Some(row) = rows.last_mut() {
            row.push(i);
        }
    }
    let style = TextStyle::new(scale, Rgba::BLACK).align(HAlign::Left, VAlign::Middle);
    let mut cy = y + row_h / 2.0;
    for row in &rows {
        let total: f32 = row.iter().map(|&i| widths[i]).sum::<f32>() + gap * row.len().saturating_sub(1) as f32;
        let mut x = ((canvas.width() as f32 - total) / 2.0).max(0.0).round();
        for &i in row {
            let (swatch, name) = &items[i];
            let mid = [x + swatch_w / 2.0, cy];
            match *swatch {
                Swatch::Line(c, false) => canvas.line([x, cy], [x + swatch_w, cy], 3.0, c),
                Swatch::Line(c, true) => dashed_polyline(canvas, &[[x, cy], [x + swatch_w, cy]], 3.0, 6.0, 4.0, c),
                Swatch::Dot(c) => canvas.fill_circle(mid, 4.0 * s, c),
                Swatch::Ring(c) => canvas.stroke_circle(mid, 5.0 * s, 2.0 * s, c),
                Swatch::Block(c) => {
                    canvas.fill_rect(PixelRect::new(x + 4.0 * s, cy - 5.0 * s, swatch_w - 8.0 * s, 10.0 * s), c)
                }
            }
            canvas.draw_text([x + swatch_w + 5.0 * s, cy], name, &style);
            x += widths[i] + gap;
        }
        cy += row_h;
    }
    y + row_h * rows.len() as f32
}

/// Height [`legend_rows`] will take, so the canvas can be sized first.
fn legend_height(items: &[(Swatch, String)], width: f32, scale: u32) -> f32 {
    let mut scratch = Canvas::new(width.max(1.0) as u32, 1, Rgba::WHITE);
    legend_rows(&mut scratch, items, 0.0, width, scale)
}

/// What happened in an episode, in a few words for a panel's status line.
fn outcome(r: &EpisodeRecord, budget_m: Option<f32>) -> String {
    let e = &r.result;
    let what = if e.hard_collision {
        "hard collision".to_string()
    } else if !e.reached {
        "no arrival".to_string()
    } else if !e.reached_first_approach {
        format!("2nd appr. {:+.1}s", e.overhead_s)
    } else {
        let late = budget_m.is_some_and(|b| !e.on_time(b));
        format!("{} {:+.1}s", if late { "late" } else { "on time" }, e.overhead_s)
    };
    if e.any_brush {
        format!("{what}, brush")
    } else {
        what
    }
}

/// The world rectangle a panel shows: what is drawn (obstacles, spawn,
/// goal, paths) plus a metre of margin. Layout bounds are generous (the
/// open wall's are 12 m tall around a 4 m wall), so fitting them would
/// shrink the part that matters to a strip.
fn panel_world(layout: &LayoutSpec, paths: &[&[[f32; 2]]]) -> [f32; 4] {
    let mut w = [f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY];
    let mut grow = |p: [f32; 2]| {
        if p[0].is_finite() && p[1].is_finite() {
            w = [w[0].min(p[0]), w[1].min(p[1]), w[2].max(p[0]), w[3].max(p[1])];
        }
    };
    layout.obstacles.iter().flat_map(|o| o.corners()).for_each(&mut grow);
    grow([layout.spawn.x, layout.spawn.y]);
    grow(layout.goal);
    paths.iter().flat_map(|p| p.iter()).for_each(|&p| grow(p));
    if !w.iter().all(|v| v.is_finite()) {
        return layout.bounds;
    }
    [w[0] - 1.0, w[1] - 1.0, w[2] + 1.0, w[3] + 1.0]
}

/// The largest text scale, at most `max`, at which `text` fits in `width`.
fn fitting_scale(text: &str, width: f32, max: u32) -> u32 {
    (1..=max.max(1)).rev().find(|&k| font::text_size(text, k).0 as f32 <= width).unwrap_or(1)
}

/// The records a trajectory figure draws: for `task` and the chosen seed,
/// up to `n` episode indices that every present figure condition ran, and
/// for each the records in [`FIGURE_CONDITIONS`] order.
pub fn pick_trajectory_episodes<'a>(
    records: &'a [EpisodeRecord],
    task: Task,
    seed: Option<u64>,
    n: usize,
) -> Option<(u64, Vec<(u32, Vec<(&'static Style, &'a EpisodeRecord)>)>)> {
    let in_figure = |r: &EpisodeRecord| FIGURE_CONDITIONS.iter().any(|s| s.condition == r.condition);
    let seed = match seed {
        Some(s) => s,
        None => records.iter().filter(|r| r.task == task && in_figure(r)).map(|r| r.seed).min()?,
    };
    let mut by: BTreeMap<(usize, u32), &EpisodeRecord> = BTreeMap::new();
    for r in records.iter().filter(|r| r.task == task && r.seed == seed) {
        if let Some(k) = FIGURE_CONDITIONS.iter().position(|s| s.condition == r.condition) {
            by.insert((k, r.episode), r);
        }
    }
    let present: BTreeSet<usize> = by.keys().map(|(k, _)| *k).collect();
    if present.is_empty() || n == 0 {
        return None;
    }
    let episodes: BTreeSet<u32> = by.keys().map(|(_, e)| *e).collect();
    let common: Vec<u32> =
        episodes.into_iter().filter(|e| present.iter().all(|k| by.contains_key(&(*k, *e)))).take(n).collect();
    if common.is_empty() {
        return None;
    }
    let picked = common
        .into_iter()
        .map(|e| (e, present.iter().map(|&k| (&FIGURE_CONDITIONS[k], by[&(k, e)])).collect()))
        .collect();
    Some((seed, picked))
}

/// Top-down panels of a few episodes of `task`: obstacles, spawn, goal and
/// each figure condition's path (PP dashed, NoPP solid), with a status line
/// per condition and a legend. None when no figure condition ran on `task`.
pub fn trajectory_figure(
    records: &[EpisodeRecord],
    calibration: &BTreeMap<(Task, u64), Calibration>,
    task: Task,
    opts: &FigureOptions,
) -> Option<Canvas> {
    let (seed, episodes) = pick_trajectory_episodes(records, task, opts.trajectory_seed, opts.trajectory_episodes)?;
    let budget = calibration.get(&(task, seed)).map(|c| c.budget_m);
    let width = opts.width.max(300) as f32;
    let n = episodes.len() as f32;
    // Status lines need about 28 characters; below that width per panel the
    // larger font would truncate them.
    let scale: u32 = if (width - 20.0 * (n + 1.0)) / n >= 360.0 { 2 } else { 1 };
    let s = scale as f32;
    let margin = 10.0 * s;
    let title_h = (font::GLYPH_ROWS * (scale + 1)) as f32 + 12.0 * s;
    let sub_h = (font::LINE_HEIGHT * scale) as f32 + 6.0 * s;
    let status_line = (font::LINE_HEIGHT * scale) as f32 + 2.0 * s;
    let panel_w = ((width - margin * (n + 1.0)) / n).floor();
    let worlds: Vec<[f32; 4]> = episodes
        .iter()
        .map(|(_, recs)| {
            panel_world(&recs[0].1.layout, &recs.iter().map(|(_, r)| r.path.as_slice()).collect::<Vec<_>>())
        })
        .collect();
    // One map height for all panels (the tallest content), within limits
    // that keep a flat layout from becoming a strip.
    let aspect = worlds.iter().map(|w| (w[3] - w[1]) / (w[2] - w[0]).max(1e-3)).fold(0.5f32, f32::max).min(1.6);
    let map_h = (panel_w * aspect).round();
    let status_h = status_line * FIGURE_CONDITIONS.len() as f32 + 4.0 * s;
    let mut legend: Vec<(Swatch, String)> = FIGURE_CONDITIONS
        .iter()
        .filter(|st| episodes[0].1.iter().any(|(p, _)| p.condition == st.condition))
        .map(|st| (Swatch::Line(st.color, st.dashed), st.condition.display()))
        .collect();
    legend.push((Swatch::Dot(START), "start".into()));
    legend.push((Swatch::Ring(GOAL), "goal".into()));
    legend.push((Swatch::Block(OBSTACLE), "obstacle (grid 1 m)".into()));
    let legend_h = legend_height(&legend, width - 2.0 * margin, scale);
    let top = title_h + sub_h;
    let height = (top + map_h + status_h + legend_h + margin).ceil();
    let mut canvas = Canvas::new(width as u32, height as u32, Rgba::WHITE);
    let title = format!("{}: representative trajectories, seed {seed} (PP dashed, NoPP solid)", task.display());
    let title_scale = fitting_scale(&title, width - 2.0 * margin, scale + 1);
    canvas.draw_text(
        [width / 2.0, 8.0 * s],
        &title,
        &TextStyle::new(title_scale, Rgba::BLACK).align(HAlign::Center, VAlign::Top),
    );

    for (i, ((episode, recs), world)) in episodes.iter().zip(&worlds).enumerate() {
        let x0 = margin + i as f32 * (panel_w + margin);
        let map = PixelRect::new(x0, top, panel_w, map_h);
        canvas.draw_text(
            [x0 + panel_w / 2.0, title_h],
            &format!("episode {episode}"),
            &TextStyle::new(scale, Rgba::DARK_GREY).align(HAlign::Center, VAlign::Top),
        );
        canvas.fill_rect(map, MAP_BACKGROUND);
        let view = View::fit(*world, map.inset(2.0));
        canvas.set_clip(Some(map));
        let layout = &recs[0].1.layout;
        {
            let mut p = Painter::new(&mut canvas, view);
            for x in (world[0].ceil() as i64)..=(world[2].floor() as i64) {
                p.line([x as f32, world[1]], [x as f32, world[3]], 1.0, GRID);
            }
            for y in (world[1].ceil() as i64)..=(world[3].floor() as i64) {
                p.line([world[0], y as f32], [world[2], y as f32], 1.0, GRID);
            }
            for o in &layout.obstacles {
                p.fill_polygon(&o.corners(), OBSTACLE);
                p.stroke_polygon(&o.corners(), 1.0, Rgba::rgb(60, 60, 60));
            }
            let goal = layout.goal;
            p.stroke_circle(goal, 0.35, 2.5, GOAL);
            p.dot(goal, 3.0 * s, GOAL);
        }
        for (style, r) in recs {
            let px: Vec<[f32; 2]> = r.path.iter().map(|&q| view.to_px(q)).collect();
            if style.dashed {
                dashed_polyline(&mut canvas, &px, 2.5, 9.0, 6.0, style.color);
            } else {
                canvas.polyline(&px, 2.5, style.color);
            }
            if let Some(&end) = px.last() {
                if r.result.hard_collision {
                    let a = 6.0;
                    canvas.line([end[0] - a, end[1] - a], [end[0] + a, end[1] + a], 2.5, style.color);
                    canvas.line([end[0] - a, end[1] + a], [end[0] + a, end[1] - a], 2.5, style.color);
                } else if !r.result.reached {
                    canvas.stroke_rect(PixelRect::new(end[0] - 5.0, end[1] - 5.0, 10.0, 10.0), 2.0, style.color);
                } else {
                    canvas.fill_circle(end, 3.5, style.color);
                }
            }
        }
        {
            let mut p = Painter::new(&mut canvas, view);
            let spawn = [layout.spawn.x, layout.spawn.y];
            let (sy, cy) = layout.spawn.yaw.sin_cos();
            p.arrow(spawn, [spawn[0] + 0.8 * cy, spawn[1] + 0.8 * sy], 2.0, 9.0, START);
            p.dot(spawn, 4.5, START);
        }
        canvas.set_clip(None);
        canvas.stroke_rect(map, 1.0, Rgba::rgb(150, 150, 150));
        // Status lines: what each condition did in this episode.
        let max_chars = ((panel_w - 22.0 * s) / (font::ADVANCE * scale) as f32).floor().max(4.0) as usize;
        let line_style = TextStyle::new(scale, Rgba::BLACK).align(HAlign::Left, VAlign::Middle);
        for (k, (style, r)) in recs.iter().enumerate() {
            let cy = map.bottom() + 4.0 * s + status_line * (k as f32 + 0.5);
            canvas.line([x0, cy], [x0 + 14.0 * s, cy], 3.0, style.color);
            let mut text = format!("{}: {}", style.short, outcome(r, budget));
            if text.chars().count() > max_chars {
                text = text.chars().take(max_chars.saturating_sub(1)).collect::<String>() + "~";
            }
            canvas.draw_text([x0 + 18.0 * s, cy], &text, &line_style);
        }
    }
    legend_rows(&mut canvas, &legend, top + map_h + status_h, width - 2.0 * margin, scale);
    Some(canvas)
}

/// "seeds 0,1,2" (or "12 seeds" when a list would crowd the title).
fn seeds_text(s: &Summaries, task: Task) -> String {
    let seeds = s.seeds(task);
    if seeds.len() > 5 {
        format!("{} seeds", seeds.len())
    } else {
        format!(
            "seed{} {}",
            if seeds.len() == 1 { "" } else { "s" },
            seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(",")
        )
    }
}

/// Rounds to `decimals` so the chart's value labels print what the tables
/// print (the chart itself would show three significant digits, "0.333"
/// next to the table's "0.3", and wide labels collide over narrow bars).
/// Moves a bar by at most half the last displayed digit.
fn rounded(v: f64, decimals: i32) -> f64 {
    let k = 10f64.powi(decimals);
    (v * k).round() / k
}

/// Per task: T-rel. on-time, any brush, contact brush and hard collision of
/// each figure condition, mean with std whiskers over seeds, in percent.
/// None when no figure condition ran on `task`.
pub fn aggregate_figure(s: &Summaries, task: Task, opts: &FigureOptions) -> Result<Option<Canvas>, PlotError> {
    let metrics = ["T-rel. on-time", "Any brush", "Contact brush", "Hard coll."];
    let mut chart = BarChart::new(format!("{}: navigation quality ({})", task.display(), seeds_text(s, task)))
        .y_label("% of episodes (mean +- std)")
        .categories(metrics)
        .y_range(0.0, 110.0)
        .value_labels(true);
    for style in &FIGURE_CONDITIONS {
        let Some(agg) = s.aggregate(task, style.condition) else { continue };
        let a = &agg.aggregate;
        let cols = [a.on_time_share, a.any_brush_share, a.contact_brush_share, a.hard_collision_share];
        chart = chart.with_series(BarSeries {
            name: style.condition.display(),
            values: cols.iter().map(|m| rounded(f64::from(m.mean) * 100.0, 1)).collect(),
            errors: Some(cols.iter().map(|m| f64::from(m.std) * 100.0).collect()),
            color: Some(style.color),
        });
    }
    if chart.series.is_empty() {
        return Ok(None);
    }
    let w = opts.width.max(300);
    chart.render(w, (w as f32 * 0.55) as u32).map(Some)
}

/// Short variant names for chart categories (the table's names do not fit
/// under a bar group).
fn variant_short(v: Variant) -> &'static str {
    match v {
        Variant::Full => "Full",
        Variant::WaypointOnly => "Waypoint-only",
        Variant::KeyGoalOnly => "Key-goal-only",
        Variant::NoTeacherForcing => "No forcing",
        Variant::NoSafetyFilter => "No safety filter",
    }
}

/// Canvases of equal width one above the other.
fn stack(canvases: &[Canvas]) -> Canvas {
    let width = canvases.iter().map(Canvas::width).max().unwrap_or(1);
    let height: u32 = canvases.iter().map(Canvas::height).sum();
    let mut out = Canvas::new(width, height.max(1), Rgba::WHITE);
    let mut y0 = 0i64;
    for c in canvases {
        for y in 0..c.height() {
            for x in 0..c.width() {
                if let Some(p) = c.pixel(x, y) {
                    out.put_pixel(i64::from(x), y0 + i64::from(y), p);
                }
            }
        }
        y0 += i64::from(c.height());
    }
    out
}

/// Table III as bars: per mode (DR above Odom) the variants present, with
/// T-rel. on-time, T-rel. late, any brush, hard collision and PP-NoPP gap
/// (percent, std whiskers over seeds). None without open-wall planner runs.
pub fn ablation_figure(s: &Summaries, opts: &FigureOptions) -> Result<Option<Canvas>, PlotError> {
    let task = TABLE3_TASK;
    let w = opts.width.max(300);
    let mut panels = Vec::new();
    let colors = [
        Rgba::rgb(30, 150, 70),
        Rgba::rgb(235, 130, 20),
        Rgba::rgb(205, 45, 40),
        Rgba::rgb(35, 35, 35),
        Rgba::rgb(130, 90, 185),
    ];
    let names = ["T-rel. on-time", "T-rel. late", "Any brush", "Hard coll.", "PP-NoPP gap"];
    for mode in [PlannerMode::Dr, PlannerMode::Odom] {
        let variants: Vec<Variant> = Variant::ALL
            .into_iter()
            .filter(|&v| s.aggregate(task, Condition::Planner { mode, variant: v }).is_some())
            .collect();
        if variants.is_empty() {
            continue;
        }
        let mut values = vec![Vec::new(); names.len()];
        let mut errors = vec![Vec::new(); names.len()];
        for &variant in &variants {
            let condition = Condition::Planner { mode, variant };
            let Some(agg) = s.aggregate(task, condition) else { continue };
            let a = &agg.aggregate;
            let gap = s.gap(task, condition).and_then(|g| g.gap);
            let cols =
                [Some(a.on_time_share), a.late_share, Some(a.any_brush_share), Some(a.hard_collision_share), gap];
            for (k, m) in cols.iter().enumerate() {
                // A missing metric (no completions, no reference) leaves a gap.
                // Whole percent: 25 bars share the width, so one-decimal
                // labels would overlap their neighbours.
                values[k].push(m.map_or(f64::NAN, |m| rounded(f64::from(m.mean) * 100.0, 0)));
                errors[k].push(m.map_or(0.0, |m| f64::from(m.std) * 100.0));
            }
        }
        let lowest = values
            .iter()
            .zip(&errors)
            .flat_map(|(v, e)| v.iter().zip(e).map(|(v, e)| v - e))
            .filter(|v| v.is_finite())
            .fold(0.0f64, f64::min);
        let mut chart =
            BarChart::new(format!("{} ablation, {} planner ({})", task.display(), mode.display(), seeds_text(s, task)))
                .y_label("% (mean +- std, labels rounded)")
                .categories(variants.iter().map(|&v| variant_short(v)))
                .y_range((lowest / 10.0).floor() * 10.0, 110.0)
                .value_labels(true);
        for (k, name) in names.iter().enumerate() {
            chart = chart.with_series(BarSeries {
                name: (*name).into(),
                values: values[k].clone(),
                errors: Some(errors[k].clone()),
                color: Some(colors[k]),
            });
        }
        panels.push(chart.render(w, (w as f32 * 0.5) as u32)?);
    }
    if panels.is_empty() {
        return Ok(None);
    }
    Ok(Some(stack(&panels)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dashes_carry_their_phase_across_vertices() {
        // Many 2 px segments: per-segment dashing would paint all of them.
        let mut c = Canvas::new(200, 20, Rgba::WHITE);
        let pts: Vec<[f32; 2]> = (0..=95).map(|i| [5.0 + 2.0 * i as f32, 10.0]).collect();
        dashed_polyline(&mut c, &pts, 2.0, 10.0, 10.0, Rgba::BLACK);
        let inked: Vec<bool> = (5..195).map(|x| c.pixel(x, 10).is_some_and(|p| p.r < 128)).collect();
        let share = inked.iter().filter(|&&b| b).count() as f32 / inked.len() as f32;
        assert!((0.4..0.65).contains(&share), "dash share {share}");
    }

    #[test]
    fn stacking_keeps_both_pictures() {
        let a = Canvas::new(10, 4, Rgba::RED);
        let b = Canvas::new(10, 6, Rgba::BLUE);
        let s = stack(&[a, b]);
        assert_eq!((s.width(), s.height()), (10, 10));
        assert_eq!(s.pixel(3, 3), Some(Rgba::RED));
        assert_eq!(s.pixel(3, 4), Some(Rgba::BLUE));
    }
}
