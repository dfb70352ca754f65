//! Shared chart machinery: "nice" tick selection, tick label formatting and
//! the frame (title, axis labels, grid) both chart types draw.

use crate::canvas::{Canvas, HAlign, PixelRect, TextStyle, VAlign};
use crate::color::Rgba;
use crate::font;

/// A numeric axis whose ends sit on tick marks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axis {
    pub min: f64,
    pub max: f64,
    pub step: f64,
}

impl Axis {
    /// Axis covering `[lo, hi]` with about `target_ticks` intervals of a
    /// 1/2/2.5/5 x 10^k step. Degenerate or non-finite ranges are widened so
    /// a chart of constant or missing data still renders.
    pub fn nice(lo: f64, hi: f64, target_ticks: usize) -> Axis {
        let (mut lo, mut hi) = if lo.is_finite() && hi.is_finite() { (lo.min(hi), lo.max(hi)) } else { (0.0, 1.0) };
        if hi - lo <= f64::EPSILON * lo.abs().max(1.0) {
            let pad = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
            lo -= pad;
            hi += pad;
        }
        let step = nice_step(hi - lo, target_ticks);
        Axis { min: (lo / step).floor() * step, max: (hi / step).ceil() * step, step }
    }

    /// An axis over exactly `[lo, hi]` (user-fixed range) with nice ticks inside.
    pub fn fixed(lo: f64, hi: f64, target_ticks: usize) -> Axis {
        let (lo, hi) = if hi > lo { (lo, hi) } else { (lo, lo + 1.0) };
        Axis { min: lo, max: hi, step: nice_step(hi - lo, target_ticks) }
    }

    /// Tick values inside the axis, computed by index so they don't drift.
    pub fn ticks(&self) -> Vec<f64> {
        let first = (self.min / self.step - 1e-9).ceil() as i64;
        let last = (self.max / self.step + 1e-9).floor() as i64;
        (first..=last).map(|k| k as f64 * self.step).collect()
    }

    /// Position of `v` along the axis in [0, 1].
    pub fn fraction(&self, v: f64) -> f64 {
        (v - self.min) / (self.max - self.min)
    }
}

fn nice_step(span: f64, target_ticks: usize) -> f64 {
    let raw = span / target_ticks.max(1) as f64;
    let magnitude = 10f64.powf(raw.log10().floor());
    let normalised = raw / magnitude;
    let nice = if normalised <= 1.0 {
        1.0
    } else if normalised <= 2.0 {
        2.0
    } else if normalised <= 2.5 {
        2.5
    } else if normalised <= 5.0 {
        5.0
    } else {
        10.0
    };
    nice * magnitude
}

/// Formats a tick value with just enough decimals for the tick `step`;
/// very large or small magnitudes switch to scientific notation.
pub fn format_tick(value: f64, step: f64) -> String {
    if value.abs() < step.abs() * 1e-9 {
        return "0".to_string();
    }
    let magnitude = value.abs().max(step.abs());
    if magnitude >= 1e6 || step.abs() < 1e-4 {
        return format!("{value:.1e}");
    }
    let decimals = (0..8).find(|&d| {
        let scaled = step * 10f64.powi(d);
        (scaled - scaled.round()).abs() < 1e-6 * scaled.abs().max(1.0)
    });
    format!("{value:.*}", decimals.unwrap_or(8) as usize)
}

/// The text around a chart's data area.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FrameText<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub text_scale: u32,
    /// Reserve a legend row between title and data.
    pub legend_row: bool,
}

/// Lays out title, axis labels and tick labels around the data area and
/// returns the rectangle left for the data.
pub(crate) fn layout_frame(width: u32, height: u32, text: &FrameText, y_tick_label_width: u32, x_tick_label_lines: u32) -> PixelRect {
    let s = text.text_scale.max(1) as f32;
    let line = font::GLYPH_ROWS as f32 * s;
    let pad = 6.0 * s;
    let title = if text.title.is_empty() { 0.0 } else { font::GLYPH_ROWS as f32 * (s + 1.0) + pad };
    let legend = if text.legend_row { legend_row_height(text.text_scale.max(1)) } else { 0.0 };
    let top = pad + title + legend;
    let y_label = if text.y_label.is_empty() { 0.0 } else { font::CAP_HEIGHT as f32 * s + pad };
    let left = pad + y_label + y_tick_label_width as f32 + pad;
    let x_label = if text.x_label.is_empty() { 0.0 } else { line + pad };
    let bottom = pad + x_tick_label_lines as f32 * line + pad + x_label;
    let right = pad * 3.0;
    PixelRect::new(left, top, (width as f32 - left - right).max(1.0), (height as f32 - top - bottom).max(1.0)).snap()
}

pub(crate) const AXIS_COLOR: Rgba = Rgba::rgb(60, 60, 60);
pub(crate) const GRID_COLOR: Rgba = Rgba::rgb(232, 232, 232);

/// Title, axis labels, y grid and y tick labels; the x axis is chart-specific.
pub(crate) fn draw_frame(canvas: &mut Canvas, plot: PixelRect, text: &FrameText, y_axis: &Axis) {
    let s = text.text_scale.max(1);
    let pad = 6.0 * s as f32;
    if !text.title.is_empty() {
        let style = TextStyle::new(s + 1, Rgba::BLACK).align(HAlign::Center, VAlign::Top);
        canvas.draw_text([plot.x + plot.width / 2.0, pad], text.title, &style);
    }
    if !text.x_label.is_empty() {
        let style = TextStyle::new(s, Rgba::BLACK).align(HAlign::Center, VAlign::Bottom);
        canvas.draw_text([plot.x + plot.width / 2.0, canvas.height() as f32 - pad], text.x_label, &style);
    }
    if !text.y_label.is_empty() {
        let x = pad + font::CAP_HEIGHT as f32 * s as f32 / 2.0;
        canvas.draw_text_vertical([x, plot.y + plot.height / 2.0], text.y_label, s, Rgba::BLACK);
    }
    let tick_style = TextStyle::new(s, AXIS_COLOR).align(HAlign::Right, VAlign::Middle);
    for v in y_axis.ticks() {
        // Centre 1-px lines on a pixel row so they stay crisp.
        let y = (plot.bottom() - y_axis.fraction(v) as f32 * plot.height).floor() + 0.5;
        canvas.line([plot.x, y], [plot.right(), y], 1.0, GRID_COLOR);
        canvas.line([plot.x - 4.0 * s as f32, y], [plot.x, y], 1.0, AXIS_COLOR);
        canvas.draw_text([plot.x - 6.0 * s as f32, y], &format_tick(v, y_axis.step), &tick_style);
    }
}

/// The widest y tick label, so the left margin fits it.
pub(crate) fn y_tick_label_width(axis: &Axis, text_scale: u32) -> u32 {
    axis.ticks().iter().map(|&v| font::text_size(&format_tick(v, axis.step), text_scale).0).max().unwrap_or(0)
}

/// Where a chart puts its legend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LegendPlacement {
    Hidden,
    /// The data-area corner its box covers the least data in.
    #[default]
    Auto,
    TopLeft,
    TopRight,
    BottomLeft,
    BottomRight,
    /// One row between the title and the data area; never covers data.
    Above,
}

/// A legend line: name, colour, and whether the swatch is a block (bars)
/// rather than a line stroke (curves).
pub(crate) type LegendEntry = (String, Rgba, bool);

fn legend_box_size(entries: &[LegendEntry], text_scale: u32) -> (f32, f32) {
    let s = text_scale as f32;
    let pad = 5.0 * s;
    let row_h = font::LINE_HEIGHT as f32 * s + 2.0 * s;
    let text_w = entries.iter().map(|(n, _, _)| font::text_size(n, text_scale).0).max().unwrap_or(0) as f32;
    (pad * 3.0 + 14.0 * s + text_w, pad * 2.0 + row_h * entries.len() as f32 - 2.0 * s)
}

/// The legend rectangle for a corner placement (None for Hidden/Above/Auto).
pub(crate) fn legend_corner_rect(plot: PixelRect, text_scale: u32, entries: &[LegendEntry], placement: LegendPlacement) -> Option<PixelRect> {
    let (w, h) = legend_box_size(entries, text_scale);
    let pad = 5.0 * text_scale as f32;
    let (left, top) = (plot.x + pad, plot.y + pad);
    let (right, bottom) = (plot.right() - w - pad, plot.bottom() - h - pad);
    let (x, y) = match placement {
        LegendPlacement::TopLeft => (left, top),
        LegendPlacement::TopRight => (right, top),
        LegendPlacement::BottomLeft => (left, bottom),
        LegendPlacement::BottomRight => (right, bottom),
        LegendPlacement::Hidden | LegendPlacement::Auto | LegendPlacement::Above => return None,
    };
    Some(PixelRect::new(x.round(), y.round(), w, h))
}

/// A legend box of colour swatches and names.
pub(crate) fn draw_legend_box(canvas: &mut Canvas, rect: PixelRect, text_scale: u32, entries: &[LegendEntry]) {
    let s = text_scale as f32;
    let pad = 5.0 * s;
    let row_h = font::LINE_HEIGHT as f32 * s + 2.0 * s;
    canvas.fill_rect(rect, Rgba::WHITE.with_alpha(230));
    canvas.stroke_rect(rect, 1.0, Rgba::rgb(180, 180, 180));
    for (i, entry) in entries.iter().enumerate() {
        let cy = rect.y + pad + row_h * i as f32 + font::CAP_HEIGHT as f32 * s / 2.0;
        draw_legend_entry(canvas, [rect.x + pad, cy], text_scale, entry);
    }
}

/// Draws one swatch + name with the swatch's left edge at `at[0]` and the
/// text centred on `at[1]`; returns the x after the name.
fn draw_legend_entry(canvas: &mut Canvas, at: [f32; 2], text_scale: u32, (name, color, as_block): &LegendEntry) -> f32 {
    let s = text_scale as f32;
    let swatch = 14.0 * s;
    let [x, cy] = at;
    if *as_block {
        canvas.fill_rect(PixelRect::new(x, cy - 4.0 * s, swatch, 8.0 * s), *color);
    } else {
        canvas.line([x, cy], [x + swatch, cy], 2.0 * s, *color);
    }
    let style = TextStyle::new(text_scale, Rgba::BLACK).align(HAlign::Left, VAlign::Middle);
    let r = canvas.draw_text([x + swatch + 5.0 * s, cy], name, &style);
    r.right()
}

/// Height of the legend row reserved by [`LegendPlacement::Above`].
pub(crate) fn legend_row_height(text_scale: u32) -> f32 {
    (font::GLYPH_ROWS * text_scale) as f32 + 6.0 * text_scale as f32
}

/// A single centred legend row just above the data area.
pub(crate) fn draw_legend_row(canvas: &mut Canvas, plot: PixelRect, text_scale: u32, entries: &[LegendEntry]) {
    let s = text_scale as f32;
    let gap = 14.0 * s;
    let widths: Vec<f32> = entries.iter().map(|(n, _, _)| 14.0 * s + 5.0 * s + font::text_size(n, text_scale).0 as f32).collect();
    let total = widths.iter().sum::<f32>() + gap * (entries.len().saturating_sub(1)) as f32;
    let mut x = (plot.x + (plot.width - total) / 2.0).max(0.0).round();
    let cy = plot.y - legend_row_height(text_scale) / 2.0;
    for (entry, w) in entries.iter().zip(&widths) {
        draw_legend_entry(canvas, [x, cy], text_scale, entry);
        x += w + gap;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_axis_covers_data_with_round_steps() {
        let a = Axis::nice(0.13, 9.7, 5);
        assert_eq!(a.step, 2.0);
        assert_eq!((a.min, a.max), (0.0, 10.0));
        assert_eq!(a.ticks(), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
    }

    #[test]
    fn constant_data_gets_a_nonzero_span() {
        let a = Axis::nice(3.0, 3.0, 5);
        assert!(a.min < 3.0 && a.max > 3.0);
        let z = Axis::nice(0.0, 0.0, 5);
        assert!(z.min < 0.0 && z.max > 0.0);
        let bad = Axis::nice(f64::NAN, 1.0, 5);
        assert!(bad.max > bad.min);
    }

    #[test]
    fn tick_labels_use_step_precision() {
        assert_eq!(format_tick(2.5, 2.5), "2.5");
        assert_eq!(format_tick(4.0, 2.0), "4");
        assert_eq!(format_tick(0.30000000000000004, 0.1), "0.3");
        assert_eq!(format_tick(-1e-17, 0.1), "0");
        assert_eq!(format_tick(2.0e6, 1.0e6), "2.0e6");
    }

    #[test]
    fn ticks_do_not_accumulate_float_error() {
        let a = Axis::nice(0.0, 1.0, 10);
        let t = a.ticks();
        assert_eq!(t.len(), 11);
        assert!((t[3] - 0.3).abs() < 1e-12);
    }
}
