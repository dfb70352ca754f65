//! The whole navigation config in one struct, as `configs/nav.toml` spells
//! it. Every section defaults to the values documented on its fields, so a
//! file only needs the lines it changes; unknown keys are errors so a typo
//! cannot silently fall back to a default.
use crate::command::CommandConfig;
use crate::error::ConfigError;
use crate::metrics::MetricsConfig;
use crate::proxy::ProxyBodyConfig;
use crate::raygrid::SensorConfig;
use crate::reward::RewardConfig;
use crate::safety::SafetyFilterConfig;
use crate::termination::TerminationConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Every navigation setting shared by the simulator, the deploy runtime,
/// the proxy body and the evaluator.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NavConfig {
    /// ToF groups: grid, mounts, noise.
    pub sensors: SensorConfig,
    /// Training commands and the velocity curriculum.
    pub command: CommandConfig,
    /// The command-side safety filter.
    pub safety: SafetyFilterConfig,
    /// Locomotion reward terms and weights.
    pub reward: RewardConfig,
    /// Episode terminations.
    pub termination: TerminationConfig,
    /// Evaluation metric definitions.
    pub metrics: MetricsConfig,
    /// The physics-free proxy body.
    pub proxy: ProxyBodyConfig,
}

impl NavConfig {
    /// Checks every section; the error names the first bad field by its
    /// TOML path.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.sensors.validate("sensors")?;
        self.command.validate("command")?;
        self.safety.validate("safety", &self.sensors.grid)?;
        self.reward.validate("reward")?;
        self.termination.validate("termination")?;
        self.metrics.validate("metrics")?;
        self.proxy.validate("proxy")
    }

    /// Parses and validates TOML text.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let cfg: Self = toml::from_str(text)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads, parses and validates a TOML file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io { path: path.to_owned(), source })?;
        Self::from_toml_str(&text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate() {
        NavConfig::default().validate().unwrap();
    }

    #[test]
    fn partial_files_fill_in_defaults() {
        let cfg = NavConfig::from_toml_str("[safety]\nenabled = false\n").unwrap();
        assert!(!cfg.safety.enabled);
        assert_eq!(cfg.safety.stop_time_s, SafetyFilterConfig::default().stop_time_s);
        assert_eq!(cfg.reward, RewardConfig::default());
    }

    #[test]
    fn unknown_keys_are_rejected() {
        let e = NavConfig::from_toml_str("[safety]\nstop_tme_s = 1.0\n").unwrap_err().to_string();
        assert!(e.contains("stop_tme_s"), "{e}");
    }

    #[test]
    fn invalid_values_name_their_toml_path() {
        let e = NavConfig::from_toml_str("[proxy]\nyaw_rate_time_constant_s = -0.2\n").unwrap_err().to_string();
        assert!(e.contains("proxy.yaw_rate_time_constant_s") && e.contains("-0.2"), "{e}");
        let e = NavConfig::from_toml_str("[sensors.mounts.left]\npitch_deg = 120.0\n").unwrap_err().to_string();
        assert!(e.contains("sensors.mounts.left.pitch_deg"), "{e}");
    }

    #[test]
    fn missing_file_names_the_path() {
        let e = NavConfig::load("/nonexistent/nav.toml").unwrap_err().to_string();
        assert!(e.contains("/nonexistent/nav.toml"), "{e}");
    }
}
