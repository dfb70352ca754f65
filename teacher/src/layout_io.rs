//! Reading layout specs from disk: TOML or JSON, chosen by file extension.

use std::path::Path;

use lpnav_proto::layout::LayoutSpec;

use crate::error::TeacherError;

/// Reads a [`LayoutSpec`] from a `.toml` or `.json` file.
pub fn load_layout(path: &Path) -> Result<LayoutSpec, TeacherError> {
    let extension = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let kind = match extension.as_deref() {
        Some("toml") => LayoutFormat::Toml,
        Some("json") => LayoutFormat::Json,
        _ => return Err(TeacherError::UnknownLayoutFormat { path: path.to_path_buf() }),
    };
    let text = std::fs::read_to_string(path).map_err(|source| TeacherError::ReadLayout { path: path.to_path_buf(), source })?;
    parse_layout(&text, kind, path)
}

/// Serialisation formats a layout spec may be stored in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LayoutFormat {
    Toml,
    Json,
}

/// Parses and validates layout text; `origin` names the source in errors.
pub fn parse_layout(text: &str, format: LayoutFormat, origin: &Path) -> Result<LayoutSpec, TeacherError> {
    let layout: LayoutSpec = match format {
        LayoutFormat::Toml => toml::from_str(text).map_err(|source| TeacherError::ParseLayoutToml { path: origin.to_path_buf(), source })?,
        LayoutFormat::Json => serde_json::from_str(text).map_err(|source| TeacherError::ParseLayoutJson { path: origin.to_path_buf(), source })?,
    };
    // A NaN corner or inverted bounds would reach the grid and the picture.
    layout.validate().map_err(|source| TeacherError::InvalidLayout { path: origin.to_path_buf(), source })?;
    Ok(layout)
}

#[cfg(test)]
mod tests {
    use super::*;
    use lpnav_proto::layout::LayoutFamily;

    fn shipped(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/layouts").join(name)
    }

    #[test]
    fn shipped_layouts_parse() {
        let wall = load_layout(&shipped("open_wall.toml")).expect("open_wall.toml parses");
        assert_eq!(wall.family, LayoutFamily::OpenWall);
        assert_eq!([wall.spawn.x, wall.spawn.y], [0.0, 0.0]);
        assert!(wall.goal[0] > 7.0);
        let indoor = load_layout(&shipped("indoor.toml")).expect("indoor.toml parses");
        assert_eq!(indoor.family, LayoutFamily::Indoor);
        assert!(indoor.obstacles.len() >= 6);
    }

    #[test]
    fn json_and_toml_agree() {
        let wall = load_layout(&shipped("open_wall.toml")).expect("parses");
        let json = serde_json::to_string(&wall).expect("serialises");
        let back = parse_layout(&json, LayoutFormat::Json, Path::new("<json>")).expect("parses back");
        assert_eq!(back, wall);
    }

    #[test]
    fn errors_name_the_file() {
        let err = load_layout(Path::new("/nonexistent/room.toml")).expect_err("missing file");
        assert!(matches!(err, TeacherError::ReadLayout { .. }) && err.to_string().contains("room.toml"), "{err}");
        let err = load_layout(Path::new("room.yaml")).expect_err("unknown extension");
        assert!(matches!(err, TeacherError::UnknownLayoutFormat { .. }));
        let err = parse_layout("family = 3", LayoutFormat::Toml, Path::new("bad.toml")).expect_err("bad toml");
        assert!(err.to_string().contains("bad.toml"), "{err}");
        let mut wall = load_layout(&shipped("open_wall.toml")).expect("parses");
        wall.bounds = [5.0, 0.0, -5.0, 1.0];
        let err = parse_layout(&serde_json::to_string(&wall).unwrap(), LayoutFormat::Json, Path::new("flip.json")).expect_err("inverted bounds");
        assert!(matches!(err, TeacherError::InvalidLayout { .. }) && err.to_string().contains("bounds"), "{err}");
    }
}
