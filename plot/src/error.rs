use std::path::PathBuf;

/// Everything that can go wrong writing or reading a picture.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("cannot create PNG file {path}: {source}")]
    Create { path: PathBuf, source: std::io::Error },
    #[error("cannot open PNG file {path}: {source}")]
    Open { path: PathBuf, source: std::io::Error },
    #[error("cannot encode PNG {target}: {source}")]
    Encode { target: String, source: png::EncodingError },
    #[error("cannot decode PNG {path}: {source}")]
    Decode { path: PathBuf, source: png::DecodingError },
    #[error("PNG {path} is too large to decode into memory")]
    TooLarge { path: PathBuf },
    #[error("PNG {path} has unsupported colour type {color:?}")]
    UnsupportedColor { path: PathBuf, color: png::ColorType },
    #[error("bar chart series {series:?} has {found} values but there are {expected} categories")]
    SeriesLength { series: String, expected: usize, found: usize },
    #[error("bar chart series {series:?} has {found} error bars but there are {expected} categories")]
    ErrorBarLength { series: String, expected: usize, found: usize },
}
