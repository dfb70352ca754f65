//! Small PNG drawing and plotting: top-down scenes, curves, bar charts.
//!
//! `lpnav-plot` owns every picture the project writes: an RGBA [`Canvas`]
//! with anti-aliased lines, polygons, circles, arrows and text in a built-in
//! 5x7 bitmap font (no system fonts, no font files), a [`View`]/[`Painter`]
//! pair that draws in world metres for top-down scenes (teacher plans, the
//! simulator's bird's-eye view), and two chart helpers, [`LinePlot`] for
//! training curves and [`BarChart`] for evaluation tables. Output is PNG via
//! the `png` crate; every IO failure is a [`PlotError`] naming the file.
//!
//! ```
//! use lpnav_plot::{Canvas, LinePlot, Painter, PixelRect, Rgba, TextStyle, View};
//!
//! // A top-down scene in world coordinates (metres, y up).
//! let mut canvas = Canvas::new(200, 200, Rgba::WHITE);
//! let view = View::fit([0.0, 0.0, 10.0, 10.0], PixelRect::new(0.0, 0.0, 200.0, 200.0));
//! let mut painter = Painter::new(&mut canvas, view);
//! painter.fill_polygon(&[[4.0, 2.0], [6.0, 2.0], [6.0, 8.0], [4.0, 8.0]], Rgba::DARK_GREY);
//! painter.arrow([1.0, 5.0], [3.5, 5.0], 2.0, 8.0, Rgba::BLUE);
//! painter.text([0.5, 9.5], "wall", &TextStyle::new(1, Rgba::BLACK));
//! assert_ne!(canvas.pixel(100, 100), Some(Rgba::WHITE));
//!
//! // A training curve.
//! let curve = LinePlot::new("return")
//!     .x_label("iteration")
//!     .series("teacher", (0..100).map(|i| [i as f64, (i as f64).sqrt()]));
//! let png = curve.render(640, 400).to_png_bytes().expect("encodes");
//! assert!(png.starts_with(b"\x89PNG"));
//! ```

mod axes;
mod bar_chart;
mod canvas;
mod color;
mod error;
pub mod font;
mod line_plot;
mod png_io;
mod view;

pub use axes::{format_tick, Axis, LegendPlacement};
pub use bar_chart::{BarChart, BarSeries};
pub use canvas::{Canvas, HAlign, PixelRect, TextStyle, VAlign};
pub use color::{palette, Rgba, PALETTE};
pub use error::PlotError;
pub use line_plot::{LinePlot, LineStyle, Series};
pub use view::{Painter, View};
