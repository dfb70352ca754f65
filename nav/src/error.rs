//! Typed errors of the crate. Each message names the offending config field
//! or input so a bad `nav.toml` or a mis-wired caller is fixed without a
//! debugger.
use std::path::PathBuf;

/// A config value or file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A field failed its range check.
    #[error("config field `{field}` must be {requirement}, got {value}")]
    Invalid { field: String, requirement: &'static str, value: String },
    /// Two fields contradict each other, or a list is malformed.
    #[error("config field `{field}`: {reason}")]
    Inconsistent { field: String, reason: String },
    /// The TOML text does not match the config schema.
    #[error("nav config does not parse: {0}")]
    Parse(#[from] toml::de::Error),
    /// The config file could not be read.
    #[error("cannot read nav config {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
}

/// Data handed to a per-step function does not fit what it was built for.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    /// Two arrays that must line up have different lengths.
    #[error("input `{field}` has {found} entries, expected {expected} (to match `{against}`)")]
    LengthMismatch { field: &'static str, against: &'static str, expected: usize, found: usize },
    /// A value that must be finite is NaN or infinite.
    #[error("input `{field}` is not finite: {value}")]
    NonFinite { field: &'static str, value: f32 },
    /// A value is outside the range the function accepts.
    #[error("input `{field}` must be {requirement}, got {value}")]
    OutOfRange { field: &'static str, requirement: &'static str, value: f32 },
}

/// Evaluation data from which a statistic cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    /// The statistic needs at least one sample of the named kind.
    #[error("no {what} to compute {statistic} from")]
    Empty { what: &'static str, statistic: &'static str },
    /// A quantile outside [0, 1] was requested.
    #[error("quantile must lie in [0, 1], got {0}")]
    BadQuantile(f32),
    /// A sample is NaN or infinite.
    #[error("{what} contains a non-finite value {value} at index {index}")]
    NonFinite { what: &'static str, index: usize, value: f32 },
}

/// Range checks shared by every config's `validate`, so error messages have
/// one wording.
pub(crate) mod check {
    use super::ConfigError;

    fn invalid(field: &str, requirement: &'static str, value: f32) -> ConfigError {
        ConfigError::Invalid { field: field.to_owned(), requirement, value: value.to_string() }
    }

    pub fn finite(field: &str, v: f32) -> Result<(), ConfigError> {
        if v.is_finite() {
            Ok(())
        } else {
            Err(invalid(field, "finite", v))
        }
    }

    pub fn positive(field: &str, v: f32) -> Result<(), ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(invalid(field, "finite and > 0", v))
        }
    }

    pub fn non_negative(field: &str, v: f32) -> Result<(), ConfigError> {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(invalid(field, "finite and >= 0", v))
        }
    }

    pub fn unit_interval(field: &str, v: f32) -> Result<(), ConfigError> {
        if (0.0..=1.0).contains(&v) {
            Ok(())
        } else {
            Err(invalid(field, "in [0, 1]", v))
        }
    }

    pub fn at_most(field: &str, v: f32, max: f32, requirement: &'static str) -> Result<(), ConfigError> {
        if v <= max {
            Ok(())
        } else {
            Err(invalid(field, requirement, v))
        }
    }
}
