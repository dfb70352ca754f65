//! The pixel canvas and its anti-aliased drawing primitives.
//!
//! Coordinates are continuous pixel units: pixel `(i, j)` covers the square
//! `[i, i+1) x [j, j+1)`, y grows downwards. Shapes compute per-pixel
//! coverage analytically (distance to the stroke or exact span overlap) and
//! composite with "source over", so thin lines and diagonal edges stay clean
//! without a general rasteriser.

use crate::color::Rgba;
use crate::font;

/// An axis-aligned rectangle in pixel units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelRect {
    pub x: f32,
    pub y: f32,
    pub width: f32,
    pub height: f32,
}

impl PixelRect {
    pub const fn new(x: f32, y: f32, width: f32, height: f32) -> Self {
        Self { x, y, width, height }
    }
    pub fn right(&self) -> f32 {
        self.x + self.width
    }
    pub fn bottom(&self) -> f32 {
        self.y + self.height
    }
    pub fn center(&self) -> [f32; 2] {
        [self.x + self.width / 2.0, self.y + self.height / 2.0]
    }
    pub fn contains(&self, p: [f32; 2]) -> bool {
        p[0] >= self.x && p[0] < self.right() && p[1] >= self.y && p[1] < self.bottom()
    }
    /// The rectangle with its edges rounded to whole pixels, so frames drawn
    /// along it are crisp.
    pub fn snap(&self) -> Self {
        let (x0, y0) = (self.x.round(), self.y.round());
        Self::new(x0, y0, self.right().round() - x0, self.bottom().round() - y0)
    }
    /// Shrinks (positive `by`) or grows (negative) the rectangle on all sides.
    pub fn inset(&self, by: f32) -> Self {
        Self::new(self.x + by, self.y + by, (self.width - 2.0 * by).max(0.0), (self.height - 2.0 * by).max(0.0))
    }
}

/// Horizontal text anchor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HAlign {
    #[default]
    Left,
    Center,
    Right,
}

/// Vertical text anchor, relative to the glyph box of the first line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum VAlign {
    /// Anchor at the top of the capitals.
    #[default]
    Top,
    /// Anchor at the middle of the capitals (centres digits on tick marks).
    Middle,
    /// Anchor on the baseline (bottom of capitals).
    Baseline,
    /// Anchor below the descenders of the last line.
    Bottom,
}

/// How to draw text: integer scale of the 5x7 font, colour and anchor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TextStyle {
    /// Each font pixel becomes a `scale x scale` block; 1 gives 9 px lines.
    pub scale: u32,
    pub color: Rgba,
    pub h_align: HAlign,
    pub v_align: VAlign,
}

impl Default for TextStyle {
    fn default() -> Self {
        Self { scale: 1, color: Rgba::BLACK, h_align: HAlign::Left, v_align: VAlign::Top }
    }
}

impl TextStyle {
    pub fn new(scale: u32, color: Rgba) -> Self {
        Self { scale: scale.max(1), color, ..Self::default() }
    }
    pub fn align(mut self, h_align: HAlign, v_align: VAlign) -> Self {
        self.h_align = h_align;
        self.v_align = v_align;
        self
    }
}

/// Integer pixel window `[x0, x1) x [y0, y1)` that drawing may touch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Window {
    x0: i64,
    y0: i64,
    x1: i64,
    y1: i64,
}

impl Window {
    fn is_empty(&self) -> bool {
        self.x0 >= self.x1 || self.y0 >= self.y1
    }
    /// The window restricted to the pixels a shape with float bounds can touch.
    fn restrict(&self, min_x: f32, min_y: f32, max_x: f32, max_y: f32) -> Window {
        let clamp = |v: f32| {
            if v.is_nan() {
                0
            } else {
                v.clamp(-1.0e9, 1.0e9) as i64
            }
        };
        Window {
            x0: self.x0.max(clamp(min_x.floor())),
            y0: self.y0.max(clamp(min_y.floor())),
            x1: self.x1.min(clamp(max_x.ceil())),
            y1: self.y1.min(clamp(max_y.ceil())),
        }
    }
}

/// An RGBA8 image with drawing operations.
#[derive(Debug, Clone, PartialEq)]
pub struct Canvas {
    width: u32,
    height: u32,
    data: Vec<u8>,
    clip: Option<Window>,
}

impl Canvas {
    /// A canvas filled with `background`.
    pub fn new(width: u32, height: u32, background: Rgba) -> Self {
        let mut data = Vec::with_capacity(width as usize * height as usize * 4);
        for _ in 0..(width as usize * height as usize) {
            data.extend_from_slice(&[background.r, background.g, background.b, background.a]);
        }
        Self { width, height, data, clip: None }
    }

    /// Wraps existing RGBA8 bytes; `None` when the length does not match.
    pub fn from_rgba(width: u32, height: u32, data: Vec<u8>) -> Option<Self> {
        (data.len() == width as usize * height as usize * 4).then_some(Self { width, height, data, clip: None })
    }

    pub fn width(&self) -> u32 {
        self.width
    }
    pub fn height(&self) -> u32 {
        self.height
    }
    /// The whole canvas as a rectangle.
    pub fn bounds(&self) -> PixelRect {
        PixelRect::new(0.0, 0.0, self.width as f32, self.height as f32)
    }
    /// Raw RGBA8 bytes, row-major, top row first.
    pub fn as_rgba(&self) -> &[u8] {
        &self.data
    }

    /// Restricts all later drawing to `rect` (None: the whole canvas). Plots
    /// use it so curves with a user-fixed range stay inside the axes.
    pub fn set_clip(&mut self, rect: Option<PixelRect>) {
        self.clip = rect.map(|r| Window {
            x0: r.x.floor() as i64,
            y0: r.y.floor() as i64,
            x1: r.right().ceil() as i64,
            y1: r.bottom().ceil() as i64,
        });
    }

    fn window(&self) -> Window {
        let full = Window { x0: 0, y0: 0, x1: self.width as i64, y1: self.height as i64 };
        match self.clip {
            None => full,
            Some(c) => Window { x0: full.x0.max(c.x0), y0: full.y0.max(c.y0), x1: full.x1.min(c.x1), y1: full.y1.min(c.y1) },
        }
    }

    fn index(&self, x: i64, y: i64) -> usize {
        (y as usize * self.width as usize + x as usize) * 4
    }

    /// The colour at (`x`, `y`), or None outside the canvas.
    pub fn pixel(&self, x: u32, y: u32) -> Option<Rgba> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = self.index(x as i64, y as i64);
        Some(Rgba::new(self.data[i], self.data[i + 1], self.data[i + 2], self.data[i + 3]))
    }

    /// Iterates every pixel, row-major.
    pub fn pixels(&self) -> impl Iterator<Item = Rgba> + '_ {
        self.data.chunks_exact(4).map(|p| Rgba::new(p[0], p[1], p[2], p[3]))
    }

    /// Overwrites one pixel (no blending); ignores pixels outside the clip.
    pub fn put_pixel(&mut self, x: i64, y: i64, color: Rgba) {
        let w = self.window();
        if x < w.x0 || x >= w.x1 || y < w.y0 || y >= w.y1 {
            return;
        }
        let i = self.index(x, y);
        self.data[i..i + 4].copy_from_slice(&[color.r, color.g, color.b, color.a]);
    }

    /// Composites `color` at `coverage` in [0, 1] onto one pixel.
    pub fn blend_pixel(&mut self, x: i64, y: i64, color: Rgba, coverage: f32) {
        let w = self.window();
        if x < w.x0 || x >= w.x1 || y < w.y0 || y >= w.y1 || coverage <= 0.0 {
            return;
        }
        self.blend_unchecked(x, y, color, coverage);
    }

    fn blend_unchecked(&mut self, x: i64, y: i64, color: Rgba, coverage: f32) {
        let i = self.index(x, y);
        let dst = Rgba::new(self.data[i], self.data[i + 1], self.data[i + 2], self.data[i + 3]);
        let out = color.over(dst, coverage);
        self.data[i..i + 4].copy_from_slice(&[out.r, out.g, out.b, out.a]);
    }

    /// Paints the whole canvas (ignoring the clip).
    pub fn clear(&mut self, color: Rgba) {
        for p in self.data.chunks_exact_mut(4) {
            p.copy_from_slice(&[color.r, color.g, color.b, color.a]);
        }
    }

    /// Fills an axis-aligned rectangle; fractional edges get partial coverage.
    pub fn fill_rect(&mut self, rect: PixelRect, color: Rgba) {
        if rect.width <= 0.0 || rect.height <= 0.0 {
            return;
        }
        let w = self.window().restrict(rect.x, rect.y, rect.right(), rect.bottom());
        for y in w.y0..w.y1 {
            let cover_y = overlap(y as f32, rect.y, rect.bottom());
            for x in w.x0..w.x1 {
                let cover = cover_y * overlap(x as f32, rect.x, rect.right());
                if cover > 0.0 {
                    self.blend_unchecked(x, y, color, cover);
                }
            }
        }
    }

    /// Outlines a rectangle with a band of `width` pixels centred on its edge.
    pub fn stroke_rect(&mut self, rect: PixelRect, width: f32, color: Rgba) {
        let h = width / 2.0;
        let (l, t, r, b) = (rect.x, rect.y, rect.right(), rect.bottom());
        self.fill_rect(PixelRect::new(l - h, t - h, r - l + width, width), color);
        self.fill_rect(PixelRect::new(l - h, b - h, r - l + width, width), color);
        self.fill_rect(PixelRect::new(l - h, t + h, width, (b - t - width).max(0.0)), color);
        self.fill_rect(PixelRect::new(r - h, t + h, width, (b - t - width).max(0.0)), color);
    }

    /// A straight line with round caps.
    pub fn line(&mut self, from: [f32; 2], to: [f32; 2], width: f32, color: Rgba) {
        self.stroke_path(&[from, to], false, width, color);
    }

    /// Connected line segments; non-finite points break the line.
    pub fn polyline(&mut self, points: &[[f32; 2]], width: f32, color: Rgba) {
        self.stroke_path(points, false, width, color);
    }

    /// A dashed line: `dash` pixels drawn, `gap` pixels skipped, repeating.
    pub fn dashed_line(&mut self, from: [f32; 2], to: [f32; 2], width: f32, dash: f32, gap: f32, color: Rgba) {
        let length = dist(from, to);
        if length <= 0.0 || dash <= 0.0 || !length.is_finite() {
            return;
        }
        let dir = [(to[0] - from[0]) / length, (to[1] - from[1]) / length];
        let mut s = 0.0;
        while s < length {
            let e = (s + dash).min(length);
            let a = [from[0] + dir[0] * s, from[1] + dir[1] * s];
            let b = [from[0] + dir[0] * e, from[1] + dir[1] * e];
            self.stroke_path(&[a, b], false, width, color);
            s = e + gap.max(0.0);
        }
    }

    /// Strokes a path of segments as one coverage mask, so overlapping
    /// segments of a translucent line do not darken at the joints.
    fn stroke_path(&mut self, points: &[[f32; 2]], closed: bool, width: f32, color: Rgba) {
        if width <= 0.0 || points.is_empty() {
            return;
        }
        let finite = |p: &[f32; 2]| p[0].is_finite() && p[1].is_finite();
        let mut segments: Vec<([f32; 2], [f32; 2])> = points
            .windows(2)
            .filter(|w| finite(&w[0]) && finite(&w[1]))
            .map(|w| (w[0], w[1]))
            .collect();
        if closed && points.len() > 2 {
            let (first, last) = (points[0], points[points.len() - 1]);
            if finite(&first) && finite(&last) {
                segments.push((last, first));
            }
        }
        if points.len() == 1 && finite(&points[0]) {
            segments.push((points[0], points[0]));
        }
        if segments.is_empty() {
            return;
        }
        let half = width / 2.0;
        let reach = half + 1.0;
        let (mut min_x, mut min_y, mut max_x, mut max_y) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
        for (a, b) in &segments {
            min_x = min_x.min(a[0].min(b[0]));
            min_y = min_y.min(a[1].min(b[1]));
            max_x = max_x.max(a[0].max(b[0]));
            max_y = max_y.max(a[1].max(b[1]));
        }
        let area = self.window().restrict(min_x - reach, min_y - reach, max_x + reach, max_y + reach);
        if area.is_empty() {
            return;
        }
        let mask_w = (area.x1 - area.x0) as usize;
        let mut mask = vec![0.0f32; mask_w * (area.y1 - area.y0) as usize];
        for (a, b) in &segments {
            let seg = area.restrict(
                a[0].min(b[0]) - reach,
                a[1].min(b[1]) - reach,
                a[0].max(b[0]) + reach,
                a[1].max(b[1]) + reach,
            );
            for y in seg.y0..seg.y1 {
                let row = (y - area.y0) as usize * mask_w;
                for x in seg.x0..seg.x1 {
                    let d = distance_to_segment([x as f32 + 0.5, y as f32 + 0.5], *a, *b);
                    // A pixel-wide linear ramp across the stroke boundary.
                    let cover = (half + 0.5 - d).clamp(0.0, 1.0);
                    let m = &mut mask[row + (x - area.x0) as usize];
                    if cover > *m {
                        *m = cover;
                    }
                }
            }
        }
        self.blend_mask(area, &mask, color);
    }

    fn blend_mask(&mut self, area: Window, mask: &[f32], color: Rgba) {
        let mask_w = (area.x1 - area.x0) as usize;
        for y in area.y0..area.y1 {
            for x in area.x0..area.x1 {
                let cover = mask[(y - area.y0) as usize * mask_w + (x - area.x0) as usize];
                if cover > 0.0 {
                    self.blend_unchecked(x, y, color, cover.min(1.0));
                }
            }
        }
    }

    /// Fills a simple or self-intersecting polygon (even-odd rule). Coverage
    /// is exact horizontally and 4x supersampled vertically.
    pub fn fill_polygon(&mut self, points: &[[f32; 2]], color: Rgba) {
        const SUBROWS: usize = 4;
        if points.len() < 3 || points.iter().any(|p| !p[0].is_finite() || !p[1].is_finite()) {
            return;
        }
        let (mut min_x, mut min_y, mut max_x, mut max_y) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
        for p in points {
            min_x = min_x.min(p[0]);
            min_y = min_y.min(p[1]);
            max_x = max_x.max(p[0]);
            max_y = max_y.max(p[1]);
        }
        let area = self.window().restrict(min_x, min_y, max_x, max_y);
        if area.is_empty() {
            return;
        }
        let row_w = (area.x1 - area.x0) as usize;
        let mut row = vec![0.0f32; row_w];
        let mut crossings: Vec<f32> = Vec::with_capacity(points.len());
        for y in area.y0..area.y1 {
            row.fill(0.0);
            for sub in 0..SUBROWS {
                let sy = y as f32 + (sub as f32 + 0.5) / SUBROWS as f32;
                crossings.clear();
                for i in 0..points.len() {
                    let a = points[i];
                    let b = points[(i + 1) % points.len()];
                    // Half-open test so a vertex shared by two edges counts once.
                    if (a[1] <= sy) != (b[1] <= sy) {
                        crossings.push(a[0] + (sy - a[1]) * (b[0] - a[0]) / (b[1] - a[1]));
                    }
                }
                crossings.sort_by(f32::total_cmp);
                for span in crossings.chunks_exact(2) {
                    let (xa, xb) = (span[0].max(area.x0 as f32), span[1].min(area.x1 as f32));
                    if xb <= xa {
                        continue;
                    }
                    for x in (xa.floor() as i64)..(xb.ceil() as i64) {
                        let cover = overlap(x as f32, xa, xb) / SUBROWS as f32;
                        row[(x - area.x0) as usize] += cover;
                    }
                }
            }
            for (i, &cover) in row.iter().enumerate() {
                if cover > 0.0 {
                    self.blend_unchecked(area.x0 + i as i64, y, color, cover.min(1.0));
                }
            }
        }
    }

    /// Outlines a closed polygon.
    pub fn stroke_polygon(&mut self, points: &[[f32; 2]], width: f32, color: Rgba) {
        self.stroke_path(points, true, width, color);
    }

    /// A filled disc.
    pub fn fill_circle(&mut self, center: [f32; 2], radius: f32, color: Rgba) {
        if radius <= 0.0 {
            return;
        }
        let reach = radius + 1.0;
        let area = self.window().restrict(center[0] - reach, center[1] - reach, center[0] + reach, center[1] + reach);
        for y in area.y0..area.y1 {
            for x in area.x0..area.x1 {
                let d = dist([x as f32 + 0.5, y as f32 + 0.5], center);
                let cover = (radius + 0.5 - d).clamp(0.0, 1.0);
                if cover > 0.0 {
                    self.blend_unchecked(x, y, color, cover);
                }
            }
        }
    }

    /// A circle outline of stroke `width`.
    pub fn stroke_circle(&mut self, center: [f32; 2], radius: f32, width: f32, color: Rgba) {
        let half = width / 2.0;
        let reach = radius + half + 1.0;
        let area = self.window().restrict(center[0] - reach, center[1] - reach, center[0] + reach, center[1] + reach);
        for y in area.y0..area.y1 {
            for x in area.x0..area.x1 {
                let d = dist([x as f32 + 0.5, y as f32 + 0.5], center);
                let cover = (half + 0.5 - (d - radius).abs()).clamp(0.0, 1.0);
                if cover > 0.0 {
                    self.blend_unchecked(x, y, color, cover);
                }
            }
        }
    }

    /// A line from `from` to `to` ending in a filled triangular head of
    /// length `head` pixels.
    pub fn arrow(&mut self, from: [f32; 2], to: [f32; 2], width: f32, head: f32, color: Rgba) {
        let length = dist(from, to);
        if length <= 0.0 || !length.is_finite() {
            return;
        }
        let head = head.min(length);
        let dir = [(to[0] - from[0]) / length, (to[1] - from[1]) / length];
        let normal = [-dir[1], dir[0]];
        let base = [to[0] - dir[0] * head, to[1] - dir[1] * head];
        // Stop the shaft inside the head so its round cap does not poke out.
        let shaft_end = [to[0] - dir[0] * head * 0.6, to[1] - dir[1] * head * 0.6];
        self.line(from, shaft_end, width, color);
        let half_base = head * 0.45;
        self.fill_polygon(
            &[
                to,
                [base[0] + normal[0] * half_base, base[1] + normal[1] * half_base],
                [base[0] - normal[0] * half_base, base[1] - normal[1] * half_base],
            ],
            color,
        );
    }

    /// Draws `text` (lines split at '\n') anchored at `pos`; returns the
    /// rectangle the text block occupies.
    pub fn draw_text(&mut self, pos: [f32; 2], text: &str, style: &TextStyle) -> PixelRect {
        let scale = style.scale.max(1);
        let lines: Vec<&str> = text.split('\n').collect();
        let line_step = (font::LINE_HEIGHT * scale) as f32;
        let block_h = (lines.len() as f32 - 1.0) * line_step + (font::GLYPH_ROWS * scale) as f32;
        let cap = (font::CAP_HEIGHT * scale) as f32;
        let top = match style.v_align {
            VAlign::Top => pos[1],
            VAlign::Middle => pos[1] - cap / 2.0,
            VAlign::Baseline => pos[1] - cap,
            VAlign::Bottom => pos[1] - block_h,
        }
        .round();
        let mut block_w = 0.0f32;
        let mut block_x = f32::MAX;
        for (i, line) in lines.iter().enumerate() {
            let (w, _) = font::text_size(line, scale);
            let left = match style.h_align {
                HAlign::Left => pos[0],
                HAlign::Center => pos[0] - w as f32 / 2.0,
                HAlign::Right => pos[0] - w as f32,
            }
            .round();
            block_w = block_w.max(w as f32);
            block_x = block_x.min(left);
            self.draw_line_of_text(left as i64, (top + i as f32 * line_step) as i64, line, scale, style.color, false);
        }
        PixelRect::new(block_x, top, block_w, block_h)
    }

    /// Draws one line of text rotated 90 degrees counter-clockwise (reading
    /// bottom to top), centred on `center`: the usual y-axis label.
    pub fn draw_text_vertical(&mut self, center: [f32; 2], text: &str, scale: u32, color: Rgba) {
        let scale = scale.max(1);
        let (w, _) = font::text_size(text, scale);
        let cap = (font::CAP_HEIGHT * scale) as f32;
        // In the rotated frame the text runs up from `bottom`, glyph tops face left.
        let left = (center[0] - cap / 2.0).round() as i64;
        let bottom = (center[1] + w as f32 / 2.0).round() as i64;
        self.draw_line_of_text(left, bottom, text, scale, color, true);
    }

    fn draw_line_of_text(&mut self, x0: i64, y0: i64, text: &str, scale: u32, color: Rgba, vertical: bool) {
        let s = scale as i64;
        for (k, c) in text.chars().enumerate() {
            let along = k as i64 * font::ADVANCE as i64 * s;
            for row in 0..font::GLYPH_ROWS {
                for col in 0..font::GLYPH_WIDTH {
                    if !font::is_inked(c, col, row) {
                        continue;
                    }
                    let u = along + col as i64 * s;
                    let v = row as i64 * s;
                    for dy in 0..s {
                        for dx in 0..s {
                            let (px, py) = if vertical { (x0 + v + dy, y0 - u - dx - 1) } else { (x0 + u + dx, y0 + v + dy) };
                            self.blend_pixel(px, py, color, 1.0);
                        }
                    }
                }
            }
        }
    }
}

/// Length of `[cell, cell+1) ∩ [lo, hi)`.
fn overlap(cell: f32, lo: f32, hi: f32) -> f32 {
    ((cell + 1.0).min(hi) - cell.max(lo)).max(0.0)
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn distance_to_segment(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if len2 > 0.0 { (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0) } else { 0.0 };
    dist(p, [a[0] + ab[0] * t, a[1] + ab[1] * t])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn is_background(c: Rgba) -> bool {
        c == Rgba::WHITE
    }

    #[test]
    fn horizontal_line_sets_pixels_on_the_line_only() {
        let mut c = Canvas::new(20, 20, Rgba::WHITE);
        c.line([2.0, 10.5], [18.0, 10.5], 1.0, Rgba::BLACK);
        assert_eq!(c.pixel(10, 10), Some(Rgba::BLACK));
        assert_eq!(c.pixel(10, 5), Some(Rgba::WHITE));
        assert_eq!(c.pixel(10, 14), Some(Rgba::WHITE));
    }

    #[test]
    fn diagonal_line_is_antialiased_and_continuous() {
        let mut c = Canvas::new(40, 40, Rgba::WHITE);
        c.line([2.0, 3.0], [37.0, 30.0], 2.0, Rgba::BLACK);
        // Every column the line crosses has some ink.
        for x in 3..36 {
            assert!((0..40).any(|y| !is_background(c.pixel(x, y).unwrap_or(Rgba::WHITE))), "gap at column {x}");
        }
        // Anti-aliasing leaves partially covered (grey) pixels.
        assert!(c.pixels().any(|p| p.r > 10 && p.r < 245));
    }

    #[test]
    fn line_width_widens_the_stroke() {
        let count = |w: f32| {
            let mut c = Canvas::new(30, 30, Rgba::WHITE);
            c.line([5.0, 15.0], [25.0, 15.0], w, Rgba::BLACK);
            c.pixels().filter(|p| p.r < 128).count()
        };
        assert!(count(5.0) > 3 * count(1.0));
    }

    #[test]
    fn fill_rect_is_exact_on_pixel_boundaries() {
        let mut c = Canvas::new(10, 10, Rgba::WHITE);
        c.fill_rect(PixelRect::new(2.0, 3.0, 4.0, 2.0), Rgba::RED);
        let red = c.pixels().filter(|&p| p == Rgba::RED).count();
        assert_eq!(red, 8);
        assert_eq!(c.pixel(2, 3), Some(Rgba::RED));
        assert_eq!(c.pixel(6, 3), Some(Rgba::WHITE));
    }

    #[test]
    fn polygon_fill_covers_its_area() {
        let mut c = Canvas::new(50, 50, Rgba::WHITE);
        // Right triangle with legs of 40 px: area 800.
        c.fill_polygon(&[[5.0, 5.0], [45.0, 5.0], [5.0, 45.0]], Rgba::BLACK);
        let ink: f32 = c.pixels().map(|p| 1.0 - p.r as f32 / 255.0).sum();
        assert!((ink - 800.0).abs() < 8.0, "ink {ink}");
        assert_eq!(c.pixel(10, 10), Some(Rgba::BLACK));
        assert_eq!(c.pixel(40, 40), Some(Rgba::WHITE));
    }

    #[test]
    fn circle_area_matches_pi_r_squared() {
        let mut c = Canvas::new(60, 60, Rgba::WHITE);
        c.fill_circle([30.0, 30.0], 20.0, Rgba::BLACK);
        let ink: f32 = c.pixels().map(|p| 1.0 - p.r as f32 / 255.0).sum();
        let expected = std::f32::consts::PI * 400.0;
        assert!((ink - expected).abs() / expected < 0.01, "ink {ink} vs {expected}");
    }

    #[test]
    fn clip_keeps_drawing_inside() {
        let mut c = Canvas::new(20, 20, Rgba::WHITE);
        c.set_clip(Some(PixelRect::new(0.0, 0.0, 10.0, 20.0)));
        c.line([0.0, 10.0], [20.0, 10.0], 3.0, Rgba::BLACK);
        assert_ne!(c.pixel(5, 10), Some(Rgba::WHITE));
        assert_eq!(c.pixel(15, 10), Some(Rgba::WHITE));
    }

    #[test]
    fn text_renders_ink_within_reported_bounds() {
        let mut c = Canvas::new(100, 30, Rgba::WHITE);
        let rect = c.draw_text([5.0, 5.0], "Hi 42", &TextStyle::new(2, Rgba::BLACK));
        let mut inked = 0;
        for y in 0..30 {
            for x in 0..100 {
                if c.pixel(x, y) != Some(Rgba::WHITE) {
                    inked += 1;
                    assert!(rect.contains([x as f32 + 0.5, y as f32 + 0.5]), "ink at ({x},{y}) outside {rect:?}");
                }
            }
        }
        assert!(inked > 50, "only {inked} inked pixels");
    }

    #[test]
    fn right_aligned_text_ends_at_anchor() {
        let mut c = Canvas::new(60, 20, Rgba::WHITE);
        let rect = c.draw_text([50.0, 2.0], "ab", &TextStyle::new(1, Rgba::BLACK).align(HAlign::Right, VAlign::Top));
        assert_eq!(rect.right(), 50.0);
        assert!((50..60).all(|x| (0..20).all(|y| c.pixel(x, y) == Some(Rgba::WHITE))));
    }

    #[test]
    fn vertical_text_is_taller_than_wide() {
        let mut c = Canvas::new(40, 80, Rgba::WHITE);
        c.draw_text_vertical([20.0, 40.0], "Label", 1, Rgba::BLACK);
        let inked: Vec<(u32, u32)> =
            (0..80).flat_map(|y| (0..40).map(move |x| (x, y))).filter(|&(x, y)| c.pixel(x, y) != Some(Rgba::WHITE)).collect();
        let (min_x, max_x) = (inked.iter().map(|p| p.0).min().unwrap_or(0), inked.iter().map(|p| p.0).max().unwrap_or(0));
        let (min_y, max_y) = (inked.iter().map(|p| p.1).min().unwrap_or(0), inked.iter().map(|p| p.1).max().unwrap_or(0));
        assert!(!inked.is_empty());
        assert!(max_y - min_y > 2 * (max_x - min_x), "x {min_x}..{max_x} y {min_y}..{max_y}");
    }

    #[test]
    fn arrow_head_has_ink_near_tip() {
        let mut c = Canvas::new(40, 40, Rgba::WHITE);
        c.arrow([5.0, 20.0], [35.0, 20.0], 1.5, 10.0, Rgba::BLACK);
        assert_ne!(c.pixel(33, 20), Some(Rgba::WHITE));
        // The head is wider than the shaft.
        assert_ne!(c.pixel(28, 17), Some(Rgba::WHITE));
        assert_eq!(c.pixel(12, 17), Some(Rgba::WHITE));
    }
}
