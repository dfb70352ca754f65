//! Top-down pictures of a scene: obstacles, the robot's path and current
//! footprint, the goal, teacher waypoints and the current ToF returns.
use lpnav_nav::raygrid::{RayFrame, RayGeometry};
use lpnav_plot::{Canvas, Painter, PixelRect, PlotError, Rgba, TextStyle, View};
use lpnav_proto::layout::{LayoutSpec, Pose2};

/// What to draw on top of the layout.
#[derive(Debug, Clone, Default)]
pub struct SceneOverlay<'a> {
    /// Base positions over time, world frame.
    pub path: &'a [[f32; 2]],
    /// Current robot pose (footprint and heading arrow).
    pub pose: Option<Pose2>,
    /// Footprint radius, m.
    pub footprint_m: f32,
    /// Teacher waypoints.
    pub waypoints: &'a [[f32; 2]],
    /// Current ray returns: the geometry, base height and the normalised frame.
    pub rays: Option<(&'a RayGeometry, f32, &'a RayFrame, f32)>,
    /// Title line.
    pub title: &'a str,
}

/// Draws `layout` with `overlay` into a `width`-pixel-wide canvas.
pub fn draw_scene(layout: &LayoutSpec, overlay: &SceneOverlay, width: u32) -> Canvas {
    let [x0, y0, x1, y1] = layout.bounds;
    let aspect = ((y1 - y0) / (x1 - x0)).clamp(0.2, 5.0);
    let height = (width as f32 * aspect) as u32 + 24;
    let mut canvas = Canvas::new(width, height, Rgba::WHITE);
    canvas.draw_text([6.0, 6.0], overlay.title, &TextStyle::new(2, Rgba::BLACK));
    let view = View::fit(layout.bounds, PixelRect::new(4.0, 24.0, width as f32 - 8.0, height as f32 - 28.0));
    let mut p = Painter::new(&mut canvas, view);
    // 1 m grid.
    for x in (x0.ceil() as i32)..=(x1.floor() as i32) {
        p.line([x as f32, y0], [x as f32, y1], 1.0, Rgba::LIGHT_GREY);
    }
    for y in (y0.ceil() as i32)..=(y1.floor() as i32) {
        p.line([x0, y as f32], [x1, y as f32], 1.0, Rgba::LIGHT_GREY);
    }
    for o in &layout.obstacles {
        p.fill_polygon(&o.corners(), Rgba::rgb(150, 95, 60));
    }
    if overlay.path.len() > 1 {
        p.polyline(overlay.path, 2.0, Rgba::BLUE);
    }
    for w in overlay.waypoints {
        p.dot(*w, 3.0, Rgba::ORANGE);
    }
    p.stroke_circle(layout.goal, 0.5, 2.0, Rgba::GREEN);
    p.dot(layout.goal, 4.0, Rgba::GREEN);
    p.dot([layout.spawn.x, layout.spawn.y], 3.0, Rgba::DARK_GREY);
    if let Some(pose) = overlay.pose {
        p.stroke_circle([pose.x, pose.y], overlay.footprint_m.max(0.05), 2.0, Rgba::BLUE);
        let (s, c) = pose.yaw.sin_cos();
        p.arrow([pose.x, pose.y], [pose.x + 0.6 * c, pose.y + 0.6 * s], 2.0, 8.0, Rgba::BLUE);
        if let Some((geo, base_z, frame, range)) = overlay.rays {
            let rot = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), pose.yaw);
            let (origins, dirs) = geo.world_rays(nalgebra::Vector3::new(pose.x, pose.y, base_z), &rot);
            for (i, d) in dirs.iter().enumerate() {
                let rho = frame[i];
                if rho < 1.0 {
                    let o = origins[i / 64];
                    let t = rho * range;
                    p.dot([o[0] + t * d[0], o[1] + t * d[1]], 2.0, Rgba::RED);
                }
            }
        }
    }
    canvas
}

/// [`draw_scene`] straight to a PNG file.
pub fn save_scene(path: impl AsRef<std::path::Path>, layout: &LayoutSpec, overlay: &SceneOverlay, width: u32) -> Result<(), PlotError> {
    draw_scene(layout, overlay, width).save_png(path)
}
