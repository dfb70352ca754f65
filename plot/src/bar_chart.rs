//! Grouped bar charts (categories x series, optional error bars) for
//! evaluation tables such as success rate per policy condition.

use std::path::Path;

use crate::axes::{self, Axis, FrameText, LegendEntry, LegendPlacement};
use crate::canvas::{Canvas, HAlign, PixelRect, TextStyle, VAlign};
use crate::color::{palette, Rgba};
use crate::error::PlotError;
use crate::font;

/// One series: a value (and optionally a symmetric error) per category.
#[derive(Debug, Clone, PartialEq)]
pub struct BarSeries {
    pub name: String,
    /// One value per category; NaN leaves a gap.
    pub values: Vec<f64>,
    /// Half-length of each error bar, one per category.
    pub errors: Option<Vec<f64>>,
    pub color: Option<Rgba>,
}

/// A grouped bar chart.
#[derive(Debug, Clone, Default)]
pub struct BarChart {
    pub title: String,
    pub y_label: String,
    pub categories: Vec<String>,
    pub series: Vec<BarSeries>,
    /// Fixed y range; None spans zero and the data (with error bars).
    pub y_range: Option<(f64, f64)>,
    /// Print each bar's value above it.
    pub value_labels: bool,
    /// Font scale; None picks 2 for pictures at least 600 px wide, else 1.
    pub text_scale: Option<u32>,
    /// Defaults to a row above the bars, which never hides a bar.
    pub legend: Option<LegendPlacement>,
}

impl BarChart {
    pub fn new(title: impl Into<String>) -> Self {
        Self { title: title.into(), ..Self::default() }
    }
    pub fn y_label(mut self, label: impl Into<String>) -> Self {
        self.y_label = label.into();
        self
    }
    pub fn categories<S: Into<String>>(mut self, categories: impl IntoIterator<Item = S>) -> Self {
        self.categories = categories.into_iter().map(Into::into).collect();
        self
    }
    pub fn series(mut self, name: impl Into<String>, values: Vec<f64>) -> Self {
        self.series.push(BarSeries { name: name.into(), values, errors: None, color: None });
        self
    }
    pub fn series_with_errors(mut self, name: impl Into<String>, values: Vec<f64>, errors: Vec<f64>) -> Self {
        self.series.push(BarSeries { name: name.into(), values, errors: Some(errors), color: None });
        self
    }
    pub fn with_series(mut self, series: BarSeries) -> Self {
        self.series.push(series);
        self
    }
    pub fn y_range(mut self, lo: f64, hi: f64) -> Self {
        self.y_range = Some((lo, hi));
        self
    }
    pub fn value_labels(mut self, show: bool) -> Self {
        self.value_labels = show;
        self
    }
    pub fn text_scale(mut self, scale: u32) -> Self {
        self.text_scale = Some(scale.max(1));
        self
    }
    pub fn legend(mut self, placement: LegendPlacement) -> Self {
        self.legend = Some(placement);
        self
    }

    fn validate(&self) -> Result<(), PlotError> {
        let expected = self.categories.len();
        for s in &self.series {
            if s.values.len() != expected {
                return Err(PlotError::SeriesLength { series: s.name.clone(), expected, found: s.values.len() });
            }
            if let Some(e) = &s.errors {
                if e.len() != expected {
                    return Err(PlotError::ErrorBarLength { series: s.name.clone(), expected, found: e.len() });
                }
            }
        }
        Ok(())
    }

    fn value_extent(&self) -> (f64, f64) {
        let (mut lo, mut hi) = (0.0f64, 0.0f64);
        for s in &self.series {
            for (i, &v) in s.values.iter().enumerate() {
                if !v.is_finite() {
                    continue;
                }
                let e = s.errors.as_ref().map_or(0.0, |e| e[i].abs()).max(0.0);
                let e = if e.is_finite() { e } else { 0.0 };
                lo = lo.min(v - e);
                hi = hi.max(v + e);
            }
        }
        (lo, hi)
    }

    /// Renders the chart; fails when a series does not have one value (and
    /// error) per category.
    pub fn render(&self, width: u32, height: u32) -> Result<Canvas, PlotError> {
        self.validate()?;
        let scale = self.text_scale.unwrap_or(if width >= 600 { 2 } else { 1 });
        let y_axis = match self.y_range {
            Some((lo, hi)) => Axis::fixed(lo, hi, 5),
            None => {
                let (lo, hi) = self.value_extent();
                let pad = (hi - lo) * if self.value_labels { 0.12 } else { 0.04 };
                Axis::nice(if lo < 0.0 { lo - pad } else { lo }, if hi > 0.0 { hi + pad } else { hi }, 5)
            }
        };
        let named = self.series.iter().any(|s| !s.name.is_empty());
        let placement = match self.legend.unwrap_or(LegendPlacement::Above) {
            // Bars fill the bottom of the chart, so "auto" means the row above.
            LegendPlacement::Auto => LegendPlacement::Above,
            other => other,
        };
        let legend_row = named && placement == LegendPlacement::Above;
        let text = FrameText { title: &self.title, x_label: "", y_label: &self.y_label, text_scale: scale, legend_row };
        let plot = axes::layout_frame(width, height, &text, axes::y_tick_label_width(&y_axis, scale), 1);
        let mut canvas = Canvas::new(width, height, Rgba::WHITE);
        axes::draw_frame(&mut canvas, plot, &text, &y_axis);

        let y_px = |v: f64| plot.bottom() - (y_axis.fraction(v) as f32) * plot.height;
        let groups = self.categories.len().max(1) as f32;
        let slot = plot.width / groups;
        let group_width = slot * 0.8;
        let bar_width = group_width / self.series.len().max(1) as f32;
        let label_style = TextStyle::new(scale, axes::AXIS_COLOR).align(HAlign::Center, VAlign::Top);
        for (c, name) in self.categories.iter().enumerate() {
            let center = plot.x + slot * (c as f32 + 0.5);
            let label = fit_label(name, slot, scale);
            canvas.draw_text([center, plot.bottom() + 6.0 * scale as f32], &label, &label_style);
        }
        canvas.set_clip(Some(plot));
        let zero = y_px(0.0_f64.clamp(y_axis.min, y_axis.max));
        let mut legend: Vec<LegendEntry> = Vec::new();
        for (s, series) in self.series.iter().enumerate() {
            let color = series.color.unwrap_or_else(|| palette(s));
            legend.push((series.name.clone(), color, true));
            for (c, &v) in series.values.iter().enumerate() {
                if !v.is_finite() {
                    continue;
                }
                let x0 = plot.x + slot * c as f32 + (slot - group_width) / 2.0 + bar_width * s as f32;
                let top = y_px(v);
                let (y0, y1) = if top < zero { (top, zero) } else { (zero, top) };
                // A 1 px gap between neighbouring bars keeps them distinct.
                canvas.fill_rect(PixelRect::new(x0 + 0.5, y0, (bar_width - 1.0).max(1.0), y1 - y0), color);
                let bar_center = x0 + bar_width / 2.0;
                let error = series.errors.as_ref().map(|e| e[c].abs()).filter(|e| e.is_finite() && *e > 0.0);
                if let Some(e) = error {
                    let (lo, hi) = (y_px(v - e), y_px(v + e));
                    let cap = (bar_width * 0.25).max(2.0);
                    let ink = Rgba::rgb(30, 30, 30);
                    canvas.line([bar_center, lo], [bar_center, hi], scale as f32, ink);
                    canvas.line([bar_center - cap, lo], [bar_center + cap, lo], scale as f32, ink);
                    canvas.line([bar_center - cap, hi], [bar_center + cap, hi], scale as f32, ink);
                }
                if self.value_labels {
                    let above = y_px(v + error.unwrap_or(0.0)).min(top) - 3.0 * scale as f32;
                    let style = TextStyle::new(scale, Rgba::BLACK).align(HAlign::Center, VAlign::Bottom);
                    canvas.draw_text([bar_center, above], &value_label(v), &style);
                }
            }
        }
        canvas.set_clip(None);
        canvas.line([plot.x, zero], [plot.right(), zero], 1.0, axes::AXIS_COLOR);
        canvas.stroke_rect(plot, 1.0, axes::AXIS_COLOR);
        if named {
            if placement == LegendPlacement::Above {
                axes::draw_legend_row(&mut canvas, plot, scale, &legend);
            } else if let Some(rect) = axes::legend_corner_rect(plot, scale, &legend, placement) {
                axes::draw_legend_box(&mut canvas, rect, scale, &legend);
            }
        }
        Ok(canvas)
    }

    /// Renders and writes a PNG.
    pub fn save_png(&self, path: impl AsRef<Path>, width: u32, height: u32) -> Result<(), PlotError> {
        self.render(width, height)?.save_png(path)
    }
}

/// A bar's value with up to three significant digits (what an evaluation
/// table needs) and no trailing zeros: 0.97, 12.3, 1500.
fn value_label(v: f64) -> String {
    let magnitude = v.abs().max(1e-12).log10().floor();
    let step = 10f64.powf(magnitude - 2.0).max(1e-3);
    let text = axes::format_tick(v, step);
    if text.contains('.') && !text.contains('e') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

/// Truncates a category label to the slot width, marking the cut with '~'.
fn fit_label(name: &str, slot: f32, scale: u32) -> String {
    let max_chars = ((slot / (font::ADVANCE * scale) as f32).floor() as usize).max(1);
    if name.chars().count() <= max_chars {
        name.to_string()
    } else {
        let mut cut: String = name.chars().take(max_chars.saturating_sub(1)).collect();
        cut.push('~');
        cut
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taller_value_gives_taller_bar() {
        let chart = BarChart::new("success")
            .categories(["R1", "T1"])
            .with_series(BarSeries { name: "s".into(), values: vec![0.25, 0.75], errors: None, color: Some(Rgba::RED) })
            .y_range(0.0, 1.0);
        let c = chart.render(400, 300).expect("lengths match");
        let column_height = |x: u32| (0..300).filter(|&y| c.pixel(x, y) == Some(Rgba::RED)).count();
        // Bars are centred in the left and right halves of the data area.
        let left = (0..200).map(column_height).max().unwrap_or(0);
        let right = (200..400).map(column_height).max().unwrap_or(0);
        assert!(left > 10);
        let ratio = right as f32 / left as f32;
        assert!((ratio - 3.0).abs() < 0.2, "bar heights {left} vs {right}");
    }

    #[test]
    fn error_bars_add_dark_ink_above_the_bar() {
        let base = BarChart::new("").categories(["a"]).series("s", vec![1.0]).y_range(0.0, 2.0);
        let with = BarChart::new("").categories(["a"]).series_with_errors("s", vec![1.0], vec![0.5]).y_range(0.0, 2.0);
        let dark = |c: &Canvas| c.pixels().filter(|p| p.r < 50 && p.g < 50 && p.b < 50).count();
        let (a, b) = (base.render(300, 200).expect("valid"), with.render(300, 200).expect("valid"));
        assert!(dark(&b) > dark(&a) + 20);
    }

    #[test]
    fn mismatched_lengths_are_typed_errors() {
        let chart = BarChart::new("").categories(["a", "b"]).series("short", vec![1.0]);
        match chart.render(200, 100) {
            Err(PlotError::SeriesLength { series, expected: 2, found: 1 }) => assert_eq!(series, "short"),
            other => panic!("expected SeriesLength, got {other:?}"),
        }
        let chart = BarChart::new("").categories(["a"]).series_with_errors("e", vec![1.0], vec![]);
        assert!(matches!(chart.render(200, 100), Err(PlotError::ErrorBarLength { .. })));
    }

    #[test]
    fn value_labels_drop_trailing_zeros() {
        assert_eq!(value_label(0.97), "0.97");
        assert_eq!(value_label(12.34), "12.3");
        assert_eq!(value_label(1500.0), "1500");
        assert_eq!(value_label(0.5), "0.5");
    }

    #[test]
    fn long_labels_are_truncated_to_their_slot() {
        assert_eq!(fit_label("abcdefghij", 6.0 * 4.0, 1), "abc~");
        assert_eq!(fit_label("ab", 100.0, 1), "ab");
    }
}
