//! `lpnav eval`: the one-command evaluation (demos, distillation, every
//! condition, Tables II and III). The lead wires [`EvalArgs`] into the CLI.
use crate::config::{BodyKind, PipelineConfig};
use anyhow::Context;
use indicatif::MultiProgress;
use std::path::PathBuf;

/// Arguments of `lpnav eval`.
#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// Pipeline config (TOML; missing keys take their defaults).
    #[arg(long, default_value = "configs/eval/proxy.toml")]
    pub config: PathBuf,
    /// Output directory (records, planners, tables, figures).
    #[arg(long, default_value = "runs/eval")]
    pub out: PathBuf,
    /// Body to evaluate on (overrides the config's `body`).
    #[arg(long, value_enum)]
    pub body: Option<BodyKind>,
    /// Frozen backbone checkpoint (G1 body only).
    #[arg(long)]
    pub backbone: Option<PathBuf>,
    /// Scored episodes per task, condition and seed (overrides `episodes_per_seed`).
    #[arg(long)]
    pub episodes: Option<u32>,
    /// Parallel envs (overrides `envs`).
    #[arg(long)]
    pub envs: Option<usize>,
    /// Seeds, comma separated (overrides `seeds`).
    #[arg(long, value_delimiter = ',')]
    pub seeds: Option<Vec<u64>>,
}

impl EvalArgs {
    /// The config file with the command-line overrides applied, validated.
    pub fn resolve(&self) -> anyhow::Result<PipelineConfig> {
        let mut cfg = PipelineConfig::load(&self.config)?;
        if let Some(b) = self.body {
            cfg.body = b;
        }
        if let Some(e) = self.episodes {
            cfg.episodes_per_seed = e;
        }
        if let Some(n) = self.envs {
            cfg.envs = n;
        }
        if let Some(s) = &self.seeds {
            cfg.seeds = s.clone();
        }
        if cfg.body == BodyKind::G1 && self.backbone.is_none() {
            anyhow::bail!("--body g1 needs --backbone <checkpoint>: the G1 is driven by a frozen backbone");
        }
        if cfg.body == BodyKind::Proxy && self.backbone.is_some() {
            anyhow::bail!("--backbone applies to --body g1 only; the proxy tracks commands without a backbone");
        }
        cfg.validate()?;
        Ok(cfg)
    }
}

/// Runs the pipeline and prints the end summary (tables, timings).
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let cfg = args.resolve()?;
    let progress = MultiProgress::new();
    let outcome = match (&args.backbone, cfg.body) {
        (Some(backbone), BodyKind::G1) => {
            let env = crate::g1_fleet::env_config(&cfg);
            let mut fleet = crate::g1_fleet::G1Fleet::new(cfg.envs, &env, backbone)
                .with_context(|| format!("the G1 bodies with backbone {}", backbone.display()))?;
            crate::pipeline::run_with_fleet(&cfg, &mut fleet, &args.out, &progress, true)
        }
        _ => crate::pipeline::run(&cfg, &args.out, &progress),
    }
        .with_context(|| format!("evaluation with {} into {}", args.config.display(), args.out.display()))?;
    println!("{}", outcome.summary_markdown);
    println!(
        "{} episodes in {:.1} min; records {}, report {}",
        outcome.records.len(),
        outcome.wall_s / 60.0,
        outcome.out_dir.join("episodes.jsonl").display(),
        outcome.out_dir.join("tables.md").display()
    );
    Ok(())
}
