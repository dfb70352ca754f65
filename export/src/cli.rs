//! `lpnav export` arguments and entry point.
use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
pub struct ExportArgs {
    /// Backbone weights: a `lpnav-weights-v1` safetensors file or a PPO
    /// checkpoint (e.g. runs/smoke/checkpoints/ckpt-000200.safetensors).
    #[arg(long)]
    pub weights: PathBuf,
    /// Output directory for policy.onnx and deploy.yaml (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// The training config whose `[env]` gives rates, gait period and PD
    /// gains (a run's resolved config.toml); default: the built-in env.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Runs the export and prints what was written.
pub fn run_export(args: &ExportArgs) -> Result<(), crate::ExportError> {
    let env = match &args.config {
        Some(path) => crate::read_env_config(path)?,
        None => Default::default(),
    };
    let summary = crate::export(&args.weights, &args.out, &env)?;
    print!("{summary}");
    Ok(())
}
