//! 8-bit RGBA colours and the palette the plot helpers cycle through.

/// A straight (non-premultiplied) 8-bit RGBA colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Rgba {
    pub r: u8,
    pub g: u8,
    pub b: u8,
    pub a: u8,
}

impl Rgba {
    pub const WHITE: Rgba = Rgba::rgb(255, 255, 255);
    pub const BLACK: Rgba = Rgba::rgb(0, 0, 0);
    pub const TRANSPARENT: Rgba = Rgba::new(0, 0, 0, 0);
    pub const GREY: Rgba = Rgba::rgb(128, 128, 128);
    pub const LIGHT_GREY: Rgba = Rgba::rgb(220, 220, 220);
    pub const DARK_GREY: Rgba = Rgba::rgb(64, 64, 64);
    pub const RED: Rgba = Rgba::rgb(214, 39, 40);
    pub const GREEN: Rgba = Rgba::rgb(44, 160, 44);
    pub const BLUE: Rgba = Rgba::rgb(31, 100, 200);
    pub const ORANGE: Rgba = Rgba::rgb(245, 130, 20);

    pub const fn new(r: u8, g: u8, b: u8, a: u8) -> Self {
        Self { r, g, b, a }
    }

    /// Opaque colour.
    pub const fn rgb(r: u8, g: u8, b: u8) -> Self {
        Self { r, g, b, a: 255 }
    }

    /// The same colour with alpha replaced.
    pub const fn with_alpha(self, a: u8) -> Self {
        Self { a, ..self }
    }

    /// Linear mix in sRGB byte space: `t = 0` gives `self`, `t = 1` gives
    /// `other`. Good enough for shading ramps; not colour-science exact.
    pub fn lerp(self, other: Rgba, t: f32) -> Rgba {
        let t = t.clamp(0.0, 1.0);
        let mix = |a: u8, b: u8| (a as f32 + (b as f32 - a as f32) * t).round() as u8;
        Rgba::new(mix(self.r, other.r), mix(self.g, other.g), mix(self.b, other.b), mix(self.a, other.a))
    }

    /// Composites `self`, weighted by `coverage`, over `dst` ("source over").
    pub fn over(self, dst: Rgba, coverage: f32) -> Rgba {
        let src_a = (self.a as f32 / 255.0) * coverage.clamp(0.0, 1.0);
        if src_a <= 0.0 {
            return dst;
        }
        let dst_a = dst.a as f32 / 255.0;
        let out_a = src_a + dst_a * (1.0 - src_a);
        if out_a <= 0.0 {
            return Rgba::TRANSPARENT;
        }
        let channel = |s: u8, d: u8| {
            let v = (s as f32 * src_a + d as f32 * dst_a * (1.0 - src_a)) / out_a;
            v.round().clamp(0.0, 255.0) as u8
        };
        Rgba::new(
            channel(self.r, dst.r),
            channel(self.g, dst.g),
            channel(self.b, dst.b),
            (out_a * 255.0).round() as u8,
        )
    }
}

/// Series colours for plots: saturated enough to tell apart on white, and
/// ordered so the first few differ in hue and lightness (readable in print).
pub const PALETTE: [Rgba; 8] = [
    Rgba::rgb(31, 100, 200),
    Rgba::rgb(235, 120, 20),
    Rgba::rgb(40, 155, 60),
    Rgba::rgb(200, 40, 45),
    Rgba::rgb(130, 90, 185),
    Rgba::rgb(135, 85, 70),
    Rgba::rgb(220, 100, 180),
    Rgba::rgb(20, 170, 185),
];

/// The `index`-th palette colour, wrapping around.
pub fn palette(index: usize) -> Rgba {
    PALETTE[index % PALETTE.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opaque_full_coverage_replaces_destination() {
        assert_eq!(Rgba::RED.over(Rgba::WHITE, 1.0), Rgba::RED);
    }

    #[test]
    fn zero_coverage_keeps_destination() {
        assert_eq!(Rgba::RED.over(Rgba::WHITE, 0.0), Rgba::WHITE);
    }

    #[test]
    fn half_coverage_mixes_halfway() {
        let mixed = Rgba::BLACK.over(Rgba::WHITE, 0.5);
        assert!((126..=129).contains(&mixed.r), "got {mixed:?}");
        assert_eq!(mixed.a, 255);
    }

    #[test]
    fn lerp_endpoints() {
        assert_eq!(Rgba::BLACK.lerp(Rgba::WHITE, 0.0), Rgba::BLACK);
        assert_eq!(Rgba::BLACK.lerp(Rgba::WHITE, 1.0), Rgba::WHITE);
    }
}
