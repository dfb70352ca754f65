//! PNG encoding and decoding of canvases via the `png` crate.

use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::Path;

use crate::canvas::Canvas;
use crate::error::PlotError;

impl Canvas {
    /// Encodes the canvas as an 8-bit RGBA PNG into `out`; `target` names
    /// the destination in error messages.
    pub fn write_png<W: Write>(&self, out: W, target: &str) -> Result<(), PlotError> {
        let encode = |source| PlotError::Encode { target: target.to_string(), source };
        let mut encoder = png::Encoder::new(out, self.width(), self.height());
        encoder.set_color(png::ColorType::Rgba);
        encoder.set_depth(png::BitDepth::Eight);
        // Plots are mostly flat colour; the default level is a good size/speed trade.
        encoder.set_compression(png::Compression::Balanced);
        let mut writer = encoder.write_header().map_err(encode)?;
        writer.write_image_data(self.as_rgba()).map_err(encode)?;
        writer.finish().map_err(encode)
    }

    /// Encodes to PNG bytes in memory.
    pub fn to_png_bytes(&self) -> Result<Vec<u8>, PlotError> {
        let mut bytes = Vec::new();
        self.write_png(&mut bytes, "<memory>")?;
        Ok(bytes)
    }

    /// Writes the canvas to `path` as PNG, creating or truncating the file.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<(), PlotError> {
        let path = path.as_ref();
        let file = File::create(path).map_err(|source| PlotError::Create { path: path.to_path_buf(), source })?;
        let mut out = BufWriter::new(file);
        self.write_png(&mut out, &path.display().to_string())?;
        out.flush().map_err(|source| PlotError::Create { path: path.to_path_buf(), source })
    }

    /// Reads a PNG (any 8/16-bit grey, grey+alpha, RGB, RGBA or palette
    /// image) into an RGBA canvas.
    pub fn load_png(path: impl AsRef<Path>) -> Result<Canvas, PlotError> {
        let path = path.as_ref();
        let file = File::open(path).map_err(|source| PlotError::Open { path: path.to_path_buf(), source })?;
        let decode = |source| PlotError::Decode { path: path.to_path_buf(), source };
        let mut decoder = png::Decoder::new(BufReader::new(file));
        decoder.set_transformations(png::Transformations::normalize_to_color8());
        let mut reader = decoder.read_info().map_err(decode)?;
        let size = reader.output_buffer_size().ok_or_else(|| PlotError::TooLarge { path: path.to_path_buf() })?;
        let mut buf = vec![0u8; size];
        let info = reader.next_frame(&mut buf).map_err(decode)?;
        let pixels = info.width as usize * info.height as usize;
        let mut rgba = Vec::with_capacity(pixels * 4);
        for row in buf[..info.buffer_size()].chunks_exact(info.line_size) {
            match info.color_type {
                png::ColorType::Rgba => rgba.extend_from_slice(&row[..info.width as usize * 4]),
                png::ColorType::Rgb => row[..info.width as usize * 3].chunks_exact(3).for_each(|p| rgba.extend_from_slice(&[p[0], p[1], p[2], 255])),
                png::ColorType::GrayscaleAlpha => row[..info.width as usize * 2].chunks_exact(2).for_each(|p| rgba.extend_from_slice(&[p[0], p[0], p[0], p[1]])),
                png::ColorType::Grayscale => row[..info.width as usize].iter().for_each(|&g| rgba.extend_from_slice(&[g, g, g, 255])),
                color @ png::ColorType::Indexed => return Err(PlotError::UnsupportedColor { path: path.to_path_buf(), color }),
            }
        }
        Canvas::from_rgba(info.width, info.height, rgba).ok_or_else(|| PlotError::TooLarge { path: path.to_path_buf() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::color::Rgba;

    fn scratch_dir() -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("lpnav-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir is writable");
        dir
    }

    #[test]
    fn png_round_trip_preserves_size_and_pixels() {
        let mut c = Canvas::new(37, 23, Rgba::WHITE);
        c.line([1.0, 1.0], [35.0, 20.0], 2.0, Rgba::RED);
        c.put_pixel(0, 22, Rgba::new(1, 2, 3, 4));
        let path = scratch_dir().join("round_trip.png");
        c.save_png(&path).expect("save");
        let back = Canvas::load_png(&path).expect("load");
        assert_eq!((back.width(), back.height()), (37, 23));
        assert_eq!(back.as_rgba(), c.as_rgba());
    }

    #[test]
    fn png_bytes_have_signature() {
        let bytes = Canvas::new(2, 2, Rgba::BLACK).to_png_bytes().expect("encode");
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    }

    #[test]
    fn io_errors_name_the_path() {
        let missing = scratch_dir().join("no-such-dir").join("x.png");
        let err = Canvas::new(1, 1, Rgba::WHITE).save_png(&missing).expect_err("directory does not exist");
        assert!(err.to_string().contains("no-such-dir"), "{err}");
        let err = Canvas::load_png(&missing).expect_err("file does not exist");
        assert!(matches!(err, PlotError::Open { .. }) && err.to_string().contains("x.png"), "{err}");
    }
}
