//! Writes one picture of each kind into a directory, for eyeballing the
//! renderer: `cargo run -p lpnav-plot --example gallery -- /tmp/gallery`.

use std::path::PathBuf;

use lpnav_plot::{BarChart, Canvas, LinePlot, LineStyle, Painter, PixelRect, PlotError, Rgba, Series, TextStyle, View};

fn main() -> Result<(), PlotError> {
    let dir = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "gallery".to_string()));
    if let Err(source) = std::fs::create_dir_all(&dir) {
        return Err(PlotError::Create { path: dir, source });
    }

    let mut font = Canvas::new(620, 200, Rgba::WHITE);
    let all: String = (32u8..=126).map(char::from).collect();
    for (row, chunk) in all.as_bytes().chunks(32).enumerate() {
        let line = String::from_utf8_lossy(chunk);
        font.draw_text([10.0, 10.0 + row as f32 * 22.0], &line, &TextStyle::new(2, Rgba::BLACK));
    }
    font.draw_text([10.0, 90.0], "The quick brown fox jumps over the lazy dog: 0.125 m, -3.5 rad", &TextStyle::new(1, Rgba::DARK_GREY));
    font.draw_text([10.0, 110.0], "Route length 12.34 m", &TextStyle::new(3, Rgba::BLUE));
    font.save_png(dir.join("font.png"))?;

    let mut scene = Canvas::new(400, 400, Rgba::WHITE);
    let view = View::fit([-1.0, -5.0, 9.0, 5.0], PixelRect::new(10.0, 10.0, 380.0, 380.0));
    let mut p = Painter::new(&mut scene, view);
    p.fill_polygon(&[[3.9, -2.0], [4.1, -2.0], [4.1, 2.0], [3.9, 2.0]], Rgba::DARK_GREY);
    p.polyline(&[[0.0, 0.0], [3.0, 2.6], [5.0, 2.6], [8.0, 0.0]], 2.5, Rgba::BLUE);
    p.stroke_circle([8.0, 0.0], 0.4, 1.5, Rgba::RED);
    p.arrow([0.0, 0.0], [1.0, 0.0], 2.0, 8.0, Rgba::GREEN);
    scene.save_png(dir.join("scene.png"))?;

    let curves = LinePlot::new("Episode return")
        .x_label("iteration")
        .y_label("return")
        .series("dynamic", (0..200).map(|i| [i as f64, 10.0 * (1.0 - (-(i as f64) / 40.0).exp())]))
        .series("waypoint-only", (0..200).map(|i| [i as f64, 8.0 * (1.0 - (-(i as f64) / 60.0).exp())]))
        .with_series(Series::new("key-goal-only", (0..200).step_by(10).map(|i| [i as f64, 3.0 + (i as f64 / 30.0).sin()])).style(LineStyle::Dashed).markers(true));
    curves.save_png(dir.join("lines.png"), 800, 500)?;

    let bars = BarChart::new("Success rate by condition")
        .y_label("success")
        .categories(["R1", "T1", "LP-odom", "LP-DR"])
        .series_with_errors("open wall", vec![0.42, 0.97, 0.91, 0.88], vec![0.05, 0.02, 0.03, 0.04])
        .series_with_errors("indoor", vec![0.18, 0.93, 0.80, 0.74], vec![0.04, 0.03, 0.05, 0.05])
        .value_labels(true)
        .y_range(0.0, 1.1);
    bars.save_png(dir.join("bars.png"), 800, 500)?;
    println!("wrote font.png, scene.png, lines.png, bars.png to {}", dir.display());
    Ok(())
}
