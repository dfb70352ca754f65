//! Line charts of named (x, y) series: training curves, ablation sweeps.

use std::path::Path;

use crate::axes::{self, Axis, FrameText, LegendEntry, LegendPlacement};
use crate::canvas::{Canvas, HAlign, PixelRect, TextStyle, VAlign};
use crate::color::{palette, Rgba};
use crate::error::PlotError;
use crate::font;

/// How a series' line is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LineStyle {
    #[default]
    Solid,
    Dashed,
    /// Markers only, no connecting line (scatter).
    None,
}

/// One named curve.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    /// Data points; non-finite points break the line.
    pub points: Vec<[f64; 2]>,
    /// None: the next palette colour.
    pub color: Option<Rgba>,
    /// Stroke width at text scale 1, in pixels.
    pub width: f32,
    pub style: LineStyle,
    /// Draw a dot at each point.
    pub markers: bool,
}

impl Series {
    pub fn new(name: impl Into<String>, points: impl IntoIterator<Item = [f64; 2]>) -> Self {
        Self { name: name.into(), points: points.into_iter().collect(), color: None, width: 1.5, style: LineStyle::Solid, markers: false }
    }
    pub fn color(mut self, color: Rgba) -> Self {
        self.color = Some(color);
        self
    }
    pub fn width(mut self, width: f32) -> Self {
        self.width = width;
        self
    }
    pub fn style(mut self, style: LineStyle) -> Self {
        self.style = style;
        self
    }
    pub fn markers(mut self, markers: bool) -> Self {
        self.markers = markers;
        self
    }
}

/// A line chart with axes, ticks, title and legend; ranges default to the
/// data rounded out to nice ticks.
#[derive(Debug, Clone, Default)]
pub struct LinePlot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Fixed x range; None fits the data.
    pub x_range: Option<(f64, f64)>,
    /// Fixed y range; None fits the data.
    pub y_range: Option<(f64, f64)>,
    /// Font scale; None picks 2 for pictures at least 600 px wide, else 1.
    pub text_scale: Option<u32>,
    pub legend: LegendPlacement,
}

impl LinePlot {
    pub fn new(title: impl Into<String>) -> Self {
        Self { title: title.into(), ..Self::default() }
    }
    pub fn x_label(mut self, label: impl Into<String>) -> Self {
        self.x_label = label.into();
        self
    }
    pub fn y_label(mut self, label: impl Into<String>) -> Self {
        self.y_label = label.into();
        self
    }
    pub fn x_range(mut self, lo: f64, hi: f64) -> Self {
        self.x_range = Some((lo, hi));
        self
    }
    pub fn y_range(mut self, lo: f64, hi: f64) -> Self {
        self.y_range = Some((lo, hi));
        self
    }
    pub fn text_scale(mut self, scale: u32) -> Self {
        self.text_scale = Some(scale.max(1));
        self
    }
    pub fn legend(mut self, placement: LegendPlacement) -> Self {
        self.legend = placement;
        self
    }
    /// Adds a solid series in the next palette colour.
    pub fn series(mut self, name: impl Into<String>, points: impl IntoIterator<Item = [f64; 2]>) -> Self {
        self.series.push(Series::new(name, points));
        self
    }
    /// Adds a fully specified series.
    pub fn with_series(mut self, series: Series) -> Self {
        self.series.push(series);
        self
    }
    /// Adds a series in place (for loops).
    pub fn push(&mut self, series: Series) {
        self.series.push(series);
    }

    fn data_extent(&self, axis: usize) -> (f64, f64) {
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for p in self.series.iter().flat_map(|s| &s.points) {
            if p[0].is_finite() && p[1].is_finite() {
                lo = lo.min(p[axis]);
                hi = hi.max(p[axis]);
            }
        }
        (lo, hi)
    }

    /// Renders the chart into a new `width` x `height` canvas.
    pub fn render(&self, width: u32, height: u32) -> Canvas {
        let scale = self.text_scale.unwrap_or(if width >= 600 { 2 } else { 1 });
        let x_axis = match self.x_range {
            Some((lo, hi)) => Axis::fixed(lo, hi, 6),
            None => {
                let (lo, hi) = self.data_extent(0);
                Axis::nice(lo, hi, 6)
            }
        };
        let y_axis = match self.y_range {
            Some((lo, hi)) => Axis::fixed(lo, hi, 5),
            None => {
                let (lo, hi) = self.data_extent(1);
                // A little headroom so extreme points don't sit on the frame.
                // Padding never pushes the axis across zero: a curve that
                // starts at 0 should sit on the 0 line, not above a -2.5 tick.
                let pad = if hi > lo { (hi - lo) * 0.04 } else { 0.0 };
                let padded_lo = if lo >= 0.0 { (lo - pad).max(0.0) } else { lo - pad };
                let padded_hi = if hi <= 0.0 { (hi + pad).min(0.0) } else { hi + pad };
                Axis::nice(padded_lo, padded_hi, 5)
            }
        };
        let named = self.series.iter().filter(|s| !s.name.is_empty()).count();
        let legend_row = self.legend == LegendPlacement::Above && named > 0;
        let text = FrameText { title: &self.title, x_label: &self.x_label, y_label: &self.y_label, text_scale: scale, legend_row };
        let plot = axes::layout_frame(width, height, &text, axes::y_tick_label_width(&y_axis, scale), 1);
        let mut canvas = Canvas::new(width, height, Rgba::WHITE);
        axes::draw_frame(&mut canvas, plot, &text, &y_axis);
        draw_x_ticks(&mut canvas, plot, &x_axis, scale);

        let to_px = |p: [f64; 2]| -> [f32; 2] {
            [
                plot.x + (x_axis.fraction(p[0]) as f32) * plot.width,
                plot.bottom() - (y_axis.fraction(p[1]) as f32) * plot.height,
            ]
        };
        canvas.set_clip(Some(plot));
        let mut legend: Vec<LegendEntry> = Vec::new();
        let mut drawn_px: Vec<Vec<[f32; 2]>> = Vec::new();
        for (i, series) in self.series.iter().enumerate() {
            let color = series.color.unwrap_or_else(|| palette(i));
            let width = series.width * scale as f32;
            let px: Vec<[f32; 2]> = series
                .points
                .iter()
                .map(|&p| if p[0].is_finite() && p[1].is_finite() { to_px(p) } else { [f32::NAN, f32::NAN] })
                .collect();
            match series.style {
                LineStyle::Solid => canvas.polyline(&px, width, color),
                LineStyle::Dashed => {
                    for w in px.windows(2) {
                        canvas.dashed_line(w[0], w[1], width, 6.0 * scale as f32, 4.0 * scale as f32, color);
                    }
                }
                LineStyle::None => {}
            }
            let lone_point = series.points.len() == 1;
            if series.markers || series.style == LineStyle::None || lone_point {
                for &p in px.iter().filter(|p| p[0].is_finite()) {
                    canvas.fill_circle(p, 2.0 * scale as f32, color);
                }
            }
            if !series.name.is_empty() {
                legend.push((series.name.clone(), color, false));
            }
            drawn_px.push(px);
        }
        canvas.set_clip(None);
        canvas.stroke_rect(plot, 1.0, axes::AXIS_COLOR);
        if !legend.is_empty() {
            let placement = match self.legend {
                LegendPlacement::Auto => least_covered_corner(plot, scale, &legend, &drawn_px),
                other => other,
            };
            if placement == LegendPlacement::Above {
                axes::draw_legend_row(&mut canvas, plot, scale, &legend);
            } else if let Some(rect) = axes::legend_corner_rect(plot, scale, &legend, placement) {
                axes::draw_legend_box(&mut canvas, rect, scale, &legend);
            }
        }
        canvas
    }

    /// Renders and writes a PNG.
    pub fn save_png(&self, path: impl AsRef<Path>, width: u32, height: u32) -> Result<(), PlotError> {
        self.render(width, height).save_png(path)
    }
}

/// The corner whose legend box would hide the fewest curve samples; curves
/// are sampled every few pixels so lines crossing the box count, not just
/// their vertices.
fn least_covered_corner(plot: PixelRect, scale: u32, legend: &[LegendEntry], curves: &[Vec<[f32; 2]>]) -> LegendPlacement {
    let corners = [LegendPlacement::TopRight, LegendPlacement::TopLeft, LegendPlacement::BottomRight, LegendPlacement::BottomLeft];
    let mut best = (usize::MAX, LegendPlacement::TopRight);
    for corner in corners {
        let Some(rect) = axes::legend_corner_rect(plot, scale, legend, corner) else { continue };
        let mut hidden = 0;
        for curve in curves {
            for w in curve.windows(2) {
                let (a, b) = (w[0], w[1]);
                if !(a[0].is_finite() && b[0].is_finite()) {
                    continue;
                }
                let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
                let samples = (len / 3.0).ceil().clamp(1.0, 10_000.0) as usize;
                hidden += (0..=samples)
                    .map(|k| k as f32 / samples as f32)
                    .filter(|t| rect.contains([a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]))
                    .count();
            }
            if curve.len() == 1 && rect.contains(curve[0]) {
                hidden += 1;
            }
        }
        // Strictly fewer, so ties keep the conventional top-right corner.
        if hidden < best.0 {
            best = (hidden, corner);
        }
    }
    best.1
}

fn draw_x_ticks(canvas: &mut Canvas, plot: PixelRect, axis: &Axis, scale: u32) {
    let style = TextStyle::new(scale, axes::AXIS_COLOR).align(HAlign::Center, VAlign::Top);
    let mut last_label_right = f32::MIN;
    for v in axis.ticks() {
        let x = (plot.x + axis.fraction(v) as f32 * plot.width).floor() + 0.5;
        canvas.line([x, plot.y], [x, plot.bottom()], 1.0, axes::GRID_COLOR);
        canvas.line([x, plot.bottom()], [x, plot.bottom() + 4.0 * scale as f32], 1.0, axes::AXIS_COLOR);
        let label = axes::format_tick(v, axis.step);
        let half = font::text_size(&label, scale).0 as f32 / 2.0;
        // Skip labels that would collide with the previous one.
        if x - half > last_label_right + 4.0 * scale as f32 {
            canvas.draw_text([x, plot.bottom() + 6.0 * scale as f32], &label, &style);
            last_label_right = x + half;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count_color(c: &Canvas, color: Rgba) -> usize {
        c.pixels().filter(|&p| p == color).count()
    }

    #[test]
    fn series_are_drawn_in_their_colours() {
        let plot = LinePlot::new("curves")
            .x_label("step")
            .y_label("value")
            .with_series(Series::new("a", (0..50).map(|i| [i as f64, (i as f64 * 0.2).sin()])).color(Rgba::RED).width(3.0))
            .with_series(Series::new("b", (0..50).map(|i| [i as f64, (i as f64 * 0.2).cos()])).color(Rgba::BLUE).width(3.0));
        let c = plot.render(640, 400);
        assert_eq!((c.width(), c.height()), (640, 400));
        assert!(count_color(&c, Rgba::RED) > 200);
        assert!(count_color(&c, Rgba::BLUE) > 200);
        // Title text is dark ink near the top centre.
        let title_ink = (0..30).flat_map(|y| (250..390).map(move |x| (x, y))).filter(|&(x, y)| c.pixel(x, y).is_some_and(|p| p.r < 80)).count();
        assert!(title_ink > 20, "title ink {title_ink}");
    }

    #[test]
    fn fixed_range_clips_outside_data() {
        let plot = LinePlot::new("").legend(LegendPlacement::Hidden).y_range(0.0, 1.0).with_series(Series::new("big", [[0.0, 0.5], [1.0, 5.0]]).color(Rgba::GREEN).width(2.0));
        let c = plot.render(300, 200);
        // Nothing green above the plot's top edge (title area is empty).
        let above = (0..5).flat_map(|y| (0..300).map(move |x| (x, y))).filter(|&(x, y)| c.pixel(x, y) == Some(Rgba::GREEN)).count();
        assert_eq!(above, 0);
        assert!(count_color(&c, Rgba::GREEN) > 10);
    }

    #[test]
    fn empty_and_nan_data_render_without_panicking() {
        let c = LinePlot::new("empty").render(200, 150);
        assert_eq!(c.width(), 200);
        let c = LinePlot::new("nan").series("x", [[0.0, f64::NAN], [1.0, 1.0], [2.0, f64::INFINITY]]).render(200, 150);
        assert_eq!(c.height(), 150);
    }
}
