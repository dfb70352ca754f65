//! World-to-pixel mapping for top-down pictures, and a painter that draws in
//! world coordinates (metres, y up) onto a [`Canvas`].

use crate::canvas::{Canvas, PixelRect, TextStyle};
use crate::color::Rgba;

/// A uniform-scale map from a world rectangle (y up) to a pixel rectangle
/// (y down). Uniform so circles stay round and angles stay true.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// World x that maps to `origin_px[0]`.
    world_left: f64,
    /// World y that maps to `origin_px[1]` (the top edge: y is flipped).
    world_top: f64,
    /// Pixels per world unit.
    scale: f64,
    origin_px: [f64; 2],
}

impl View {
    /// Fits `world` = [min_x, min_y, max_x, max_y] into `target`, keeping the
    /// aspect ratio and centring the slack.
    pub fn fit(world: [f32; 4], target: PixelRect) -> Self {
        let ww = (world[2] - world[0]).max(f32::MIN_POSITIVE) as f64;
        let wh = (world[3] - world[1]).max(f32::MIN_POSITIVE) as f64;
        let scale = (target.width as f64 / ww).min(target.height as f64 / wh);
        let slack_x = (target.width as f64 - ww * scale) / 2.0;
        let slack_y = (target.height as f64 - wh * scale) / 2.0;
        Self {
            world_left: world[0] as f64,
            world_top: world[3] as f64,
            scale,
            origin_px: [target.x as f64 + slack_x, target.y as f64 + slack_y],
        }
    }

    /// A view at a fixed `pixels_per_unit` whose world top-left corner
    /// (`world[0]`, `world[3]`) lands at pixel `origin`.
    pub fn with_scale(world: [f32; 4], pixels_per_unit: f32, origin: [f32; 2]) -> Self {
        Self {
            world_left: world[0] as f64,
            world_top: world[3] as f64,
            scale: pixels_per_unit as f64,
            origin_px: [origin[0] as f64, origin[1] as f64],
        }
    }

    /// Pixels per world unit.
    pub fn scale(&self) -> f32 {
        self.scale as f32
    }

    /// World point to pixel position.
    pub fn to_px(&self, p: [f32; 2]) -> [f32; 2] {
        [
            (self.origin_px[0] + (p[0] as f64 - self.world_left) * self.scale) as f32,
            (self.origin_px[1] + (self.world_top - p[1] as f64) * self.scale) as f32,
        ]
    }

    /// Pixel position to world point.
    pub fn to_world(&self, px: [f32; 2]) -> [f32; 2] {
        [
            (self.world_left + (px[0] as f64 - self.origin_px[0]) / self.scale) as f32,
            (self.world_top - (px[1] as f64 - self.origin_px[1]) / self.scale) as f32,
        ]
    }

    /// The pixel rectangle covering the world rectangle `r` = [min_x, min_y, max_x, max_y].
    pub fn rect_to_px(&self, r: [f32; 4]) -> PixelRect {
        let a = self.to_px([r[0], r[3]]);
        let b = self.to_px([r[2], r[1]]);
        PixelRect::new(a[0], a[1], b[0] - a[0], b[1] - a[1])
    }
}

/// Draws in world coordinates. Geometry (points, world radii) is in world
/// units; stroke widths, dot radii and text stay in pixels so a picture reads
/// the same at any zoom.
pub struct Painter<'a> {
    pub canvas: &'a mut Canvas,
    pub view: View,
}

impl<'a> Painter<'a> {
    pub fn new(canvas: &'a mut Canvas, view: View) -> Self {
        Self { canvas, view }
    }

    fn px(&self, points: &[[f32; 2]]) -> Vec<[f32; 2]> {
        points.iter().map(|&p| self.view.to_px(p)).collect()
    }

    pub fn line(&mut self, from: [f32; 2], to: [f32; 2], width_px: f32, color: Rgba) {
        let (a, b) = (self.view.to_px(from), self.view.to_px(to));
        self.canvas.line(a, b, width_px, color);
    }

    pub fn dashed_line(&mut self, from: [f32; 2], to: [f32; 2], width_px: f32, dash_px: f32, gap_px: f32, color: Rgba) {
        let (a, b) = (self.view.to_px(from), self.view.to_px(to));
        self.canvas.dashed_line(a, b, width_px, dash_px, gap_px, color);
    }

    pub fn polyline(&mut self, points: &[[f32; 2]], width_px: f32, color: Rgba) {
        let px = self.px(points);
        self.canvas.polyline(&px, width_px, color);
    }

    pub fn fill_polygon(&mut self, points: &[[f32; 2]], color: Rgba) {
        let px = self.px(points);
        self.canvas.fill_polygon(&px, color);
    }

    pub fn stroke_polygon(&mut self, points: &[[f32; 2]], width_px: f32, color: Rgba) {
        let px = self.px(points);
        self.canvas.stroke_polygon(&px, width_px, color);
    }

    /// Fills the world rectangle [min_x, min_y, max_x, max_y].
    pub fn fill_rect(&mut self, rect: [f32; 4], color: Rgba) {
        let r = self.view.rect_to_px(rect);
        self.canvas.fill_rect(r, color);
    }

    /// A disc of a world radius (e.g. the robot footprint).
    pub fn fill_circle(&mut self, center: [f32; 2], radius: f32, color: Rgba) {
        let c = self.view.to_px(center);
        self.canvas.fill_circle(c, radius * self.view.scale(), color);
    }

    /// A circle outline of a world radius (e.g. a reach radius).
    pub fn stroke_circle(&mut self, center: [f32; 2], radius: f32, width_px: f32, color: Rgba) {
        let c = self.view.to_px(center);
        self.canvas.stroke_circle(c, radius * self.view.scale(), width_px, color);
    }

    /// A marker dot whose size is fixed in pixels.
    pub fn dot(&mut self, center: [f32; 2], radius_px: f32, color: Rgba) {
        let c = self.view.to_px(center);
        self.canvas.fill_circle(c, radius_px, color);
    }

    pub fn arrow(&mut self, from: [f32; 2], to: [f32; 2], width_px: f32, head_px: f32, color: Rgba) {
        let (a, b) = (self.view.to_px(from), self.view.to_px(to));
        self.canvas.arrow(a, b, width_px, head_px, color);
    }

    /// Text anchored at a world point.
    pub fn text(&mut self, at: [f32; 2], text: &str, style: &TextStyle) -> PixelRect {
        let p = self.view.to_px(at);
        self.canvas.draw_text(p, text, style)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_flips_y_and_keeps_aspect() {
        let v = View::fit([0.0, 0.0, 10.0, 5.0], PixelRect::new(0.0, 0.0, 200.0, 200.0));
        assert_eq!(v.scale(), 20.0);
        // Wide world in a square: vertically centred, so y=5 lands at 50 px.
        assert_eq!(v.to_px([0.0, 5.0]), [0.0, 50.0]);
        assert_eq!(v.to_px([10.0, 0.0]), [200.0, 150.0]);
    }

    #[test]
    fn to_world_inverts_to_px() {
        let v = View::fit([-3.0, -2.0, 7.0, 9.0], PixelRect::new(10.0, 20.0, 300.0, 250.0));
        let p = [1.25f32, 4.5];
        let back = v.to_world(v.to_px(p));
        assert!((back[0] - p[0]).abs() < 1e-4 && (back[1] - p[1]).abs() < 1e-4);
    }

    #[test]
    fn painter_draws_at_mapped_position() {
        let mut c = Canvas::new(100, 100, Rgba::WHITE);
        let v = View::fit([0.0, 0.0, 10.0, 10.0], c.bounds());
        let mut p = Painter::new(&mut c, v);
        p.fill_circle([2.0, 8.0], 0.5, Rgba::BLACK);
        // World (2, 8) is pixel (20, 20): top-left quadrant.
        assert_eq!(c.pixel(20, 20), Some(Rgba::BLACK));
        assert_eq!(c.pixel(20, 80), Some(Rgba::WHITE));
    }
}
