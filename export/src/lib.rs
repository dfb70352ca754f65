//! `lpnav export`: a trained backbone as the files the G1 community deploys
//! (unitree_rl_mjlab's deploy reads them): `policy.onnx` and `deploy.yaml`.
//!
//! - [`onnx`]: the actor as an ONNX graph, written from Rust with prost on
//!   the fields of `onnx.proto` ([`onnx_proto`]); no Python anywhere in the
//!   export. Opset 17, IR version 8, one input `obs` (float `[batch, 289]`,
//!   the backbone actor observation of `lpnav describe obs`) and one output
//!   `actions` (float `[batch, 29]`, the deterministic action = the mean,
//!   actuator order = Unitree motor order). The observation normaliser is
//!   folded in (Sub, Div, Clip); the ray encoder CNN and the MLP follow.
//! - [`deploy_yaml`]: joint names in motor order, `joint_ids_map`, PD
//!   stiffness and damping, default joint positions, action scale and
//!   offset, control and simulation rates, and every observation term with
//!   its size, from the same tables the simulator trains with
//!   (`lpnav_sim::robot`, `lpnav_sim::obs`).
//!
//! The weights are a `lpnav-weights-v1` safetensors file or a PPO
//! checkpoint (loaded as `lpnav deploy` loads them, refused with the
//! layout difference when they were trained on another observation layout).
use lpnav_model::BackboneActorCritic;
use lpnav_sim::env::EnvConfig;
use std::path::{Path, PathBuf};

pub mod cli;
pub mod deploy_yaml;
pub mod onnx;
pub mod onnx_proto;

/// File names inside the output directory.
pub const POLICY_FILE: &str = "policy.onnx";
pub const DEPLOY_FILE: &str = "deploy.yaml";

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Weights(#[from] lpnav_deploy::weights::WeightsError),
    #[error("the network cannot be exported: {0}")]
    Network(String),
    #[error("the G1 model: {0}")]
    Robot(String),
    #[error("config {path}: {reason}")]
    Config { path: PathBuf, reason: String },
    #[error("writing {0}")]
    Write(String),
    #[error("{action} {path}: {source}")]
    Io { action: &'static str, path: PathBuf, source: std::io::Error },
}

/// What was written.
#[derive(Debug, Clone)]
pub struct ExportSummary {
    pub policy: PathBuf,
    pub deploy: PathBuf,
    /// The weights' version (learner iteration).
    pub version: u64,
    pub onnx_bytes: usize,
    pub obs_dim: usize,
    pub action_dim: usize,
}

impl std::fmt::Display for ExportSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "wrote {} ({} kB, opset {}, input `{}` [batch, {}], output `{}` [batch, {}]) and {} (weights version {})",
            self.policy.display(),
            self.onnx_bytes / 1024,
            onnx::OPSET,
            onnx::INPUT,
            self.obs_dim,
            onnx::OUTPUT,
            self.action_dim,
            self.deploy.display(),
            self.version
        )
    }
}

/// Reads the `[env]` table of a training config (`lpnav train --config`, or
/// the resolved `config.toml` of a run directory); a file without one gives
/// the defaults. The rates, gait period and PD gains of `deploy.yaml` come
/// from it.
pub fn read_env_config(path: &Path) -> Result<EnvConfig, ExportError> {
    let bad = |reason: String| ExportError::Config { path: path.into(), reason };
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
    match table.get("env") {
        Some(env) => env.clone().try_into().map_err(|e: toml::de::Error| bad(format!("[env]: {e}"))),
        None => Ok(EnvConfig::default()),
    }
}

/// Writes `policy.onnx` and `deploy.yaml` for the weights at `weights` into
/// `out_dir` (created if missing); `env` is the training env's config.
pub fn export(weights: &Path, out_dir: &Path, env: &EnvConfig) -> Result<ExportSummary, ExportError> {
    let (net, version) = lpnav_deploy::weights::load_backbone(weights)?;
    export_network(&net, version, &weights.display().to_string(), out_dir, env)
}

/// [`export`] of an already-loaded network (`source` names it in the files).
pub fn export_network(
    net: &BackboneActorCritic,
    version: u64,
    source: &str,
    out_dir: &Path,
    env: &EnvConfig,
) -> Result<ExportSummary, ExportError> {
    let robot = deploy_yaml::RobotTables::from_sim(env)?;
    let deploy = deploy_yaml::DeployYaml::new(net, &robot, env, source, version)?;
    let metadata = vec![
        ("lpnav.obs_layout".to_string(), lpnav_model::NamedState::obs_layout(net).to_string()),
        ("lpnav.weights".to_string(), source.to_string()),
        ("lpnav.version".to_string(), version.to_string()),
    ];
    let doc = format!(
        "lpnav backbone policy from {source} (version {version}): input `{}` [batch, {}] as `lpnav describe obs`, \
         output `{}` [batch, {}] = mean action in Unitree motor order; PD target = default_joint_pos + scale * clip(action, -1, 1) \
         (deploy.yaml)",
        onnx::INPUT,
        net.config().obs_dim(),
        onnx::OUTPUT,
        net.config().action_dim
    );
    let model = onnx::backbone_model(net, &doc, &metadata)?;
    let bytes = onnx::to_bytes(&model);
    std::fs::create_dir_all(out_dir)
        .map_err(|source| ExportError::Io { action: "creating", path: out_dir.into(), source })?;
    let policy = out_dir.join(POLICY_FILE);
    let deploy_path = out_dir.join(DEPLOY_FILE);
    write_atomic(&policy, &bytes)?;
    write_atomic(&deploy_path, deploy.to_yaml().as_bytes())?;
    Ok(ExportSummary {
        policy,
        deploy: deploy_path,
        version,
        onnx_bytes: bytes.len(),
        obs_dim: net.config().obs_dim(),
        action_dim: net.config().action_dim,
    })
}

/// Temporary file, then rename: a reader never sees half a policy.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ExportError> {
    lpnav_model::weights::write_atomic(path, bytes).map_err(|e| ExportError::Write(e.to_string()))
}
