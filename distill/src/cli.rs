//! `lpnav distill`: the distiller process from the command line. The main
//! CLI embeds [`DistillArgs`] as a subcommand and calls [`run`] (or
//! [`run_with_stop`] when it installs its own Ctrl-C handler).
//!
//! ```no_run
//! use clap::Parser;
//!
//! #[derive(Parser)]
//! struct Cli {
//!     #[command(flatten)]
//!     distill: lpnav_distill::cli::DistillArgs,
//! }
//! let cli = Cli::parse_from(["lpnav", "--variant", "odom", "--run", "smoke", "--steps", "500"]);
//! lpnav_distill::cli::run(&cli.distill).unwrap();
//! ```
use crate::config::DistillConfig;
use crate::process::{run_distiller, DistillerProcessConfig, DistillerReport};
use crate::replay::variant_name;
use anyhow::Context;
use lpnav_bus::Bus;
use lpnav_model::PlannerVariant;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// `dr` / `dead_reckoning` / `dead-reckoning`, `odom` / `odometry`.
pub fn parse_variant(s: &str) -> Result<PlannerVariant, String> {
    match s {
        "dr" | "dead_reckoning" | "dead-reckoning" => Ok(PlannerVariant::DeadReckoning),
        "odom" | "odometry" => Ok(PlannerVariant::Odometry),
        other => Err(format!("`{other}` is not a planner variant: use `dr` (dead reckoning) or `odom` (odometry)")),
    }
}

pub use lpnav_bus::cli::BusArgs;

/// Arguments of the distiller process.
#[derive(Debug, Clone, clap::Args)]
pub struct DistillArgs {
    /// Distiller settings (TOML; missing fields take their defaults).
    #[arg(long, value_name = "FILE", default_value = "configs/distill.toml")]
    pub config: PathBuf,
    /// Output directory: config.toml, distill.csv, checkpoints/, final weights.
    #[arg(long, value_name = "DIR", default_value = "runs/distill")]
    pub run_dir: PathBuf,
    /// Planner variant: `dr` (dead reckoning, predicts v_x) or `odom` (odometry).
    #[arg(long, value_parser = parse_variant, default_value = "dr")]
    pub variant: PlannerVariant,
    /// Run id: demo chunks are read from lpnav/RUN/demo/planner-VARIANT/*, weights go to lpnav/RUN/weights/planner-*.
    #[arg(long, value_name = "RUN", default_value = "default")]
    pub run: String,
    /// Stop when the version reaches this many optimiser steps (0: until Ctrl-C).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub steps: u64,
    /// `cpu` or `cuda` (overrides the config's `device`).
    #[arg(long)]
    pub device: Option<String>,
    /// Continue from the newest checkpoint in --run-dir.
    #[arg(long)]
    pub resume: bool,
    /// Observation-layout fingerprint to stamp on the weights (default: the
    /// shared planner layout of the variant, `lpnav_nav::planner_obs`).
    #[arg(long, value_name = "FINGERPRINT")]
    pub obs_layout: Option<String>,
    #[command(flatten)]
    pub bus: BusArgs,
}

impl DistillArgs {
    /// The process config these arguments resolve to.
    pub fn process_config(&self) -> anyhow::Result<DistillerProcessConfig> {
        let mut distill = DistillConfig::load(&self.config)?;
        if let Some(device) = &self.device {
            distill.device.clone_from(device);
        }
        distill.validate()?;
        Ok(DistillerProcessConfig {
            variant: self.variant,
            run_dir: self.run_dir.clone(),
            max_steps: self.steps,
            obs_layout: self.obs_layout.clone().unwrap_or_else(|| default_obs_layout(self.variant)),
            resume: self.resume,
            progress: std::io::stderr().is_terminal(),
            distill,
            ..Default::default()
        })
    }
}

/// The planner layout actors, the evaluator and the deploy runtime build
/// for `variant`: what its weights must be stamped with to be accepted.
pub fn default_obs_layout(variant: lpnav_model::PlannerVariant) -> String {
    use lpnav_nav::planner_obs::ObsVariant;
    match variant {
        lpnav_model::PlannerVariant::DeadReckoning => ObsVariant::DeadReckoning.fingerprint(),
        lpnav_model::PlannerVariant::Odometry => ObsVariant::Odometry.fingerprint(),
    }
}

/// Runs the distiller until Ctrl-C (or `--steps`), then prints a summary.
pub fn run(args: &DistillArgs) -> anyhow::Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst)) {
        // Another handler owns Ctrl-C (an embedding CLI): it then ends the
        // process, and the newest periodic checkpoint is what survives.
        eprintln!("distiller: cannot install a Ctrl-C handler ({e}); Ctrl-C ends without a final checkpoint");
    }
    let report = run_with_stop(args, &stop)?;
    print_summary(args, &report);
    Ok(())
}

/// [`run`] with the caller's stop flag, without printing.
pub fn run_with_stop(args: &DistillArgs, stop: &AtomicBool) -> anyhow::Result<DistillerReport> {
    let cfg = args.process_config()?;
    let sender = format!("distiller-{}", crate::replay::policy_name(cfg.variant).trim_start_matches("planner-"));
    let bus_cfg = args.bus.to_config(&args.run, &sender);
    let bus = Bus::open(&bus_cfg).with_context(|| format!("opening the Zenoh session ({})", bus_cfg.describe()))?;
    eprintln!(
        "distiller: {} planner, run `{}`, {}, writing {}",
        variant_name(cfg.variant),
        args.run,
        bus_cfg.describe(),
        cfg.run_dir.display()
    );
    let report = run_distiller(&cfg, &bus, stop).context("distiller")?;
    let _ = bus.close();
    Ok(report)
}

fn print_summary(args: &DistillArgs, r: &DistillerReport) {
    println!(
        "lpnav distill ({}): {} steps (version {} -> {}) in {:.1} s",
        variant_name(args.variant),
        r.steps,
        r.first_version,
        r.version,
        r.wall_s
    );
    println!(
        "  training        {:.1} steps/s, {:.0} samples/s ({} labelled samples, {} skipped steps)",
        r.steps as f64 / r.train_s.max(1e-9),
        r.samples_trained as f64 / r.train_s.max(1e-9),
        r.samples_trained,
        r.skipped_steps
    );
    if let Some(s) = &r.last_stats {
        let vx = s.vx_rmse.map(|v| format!(", vx rmse {v:.3} m/s")).unwrap_or_default();
        println!("  last step       loss {:.5}, dpsi rmse {:.4} rad{vx}, grad norm {:.3}", s.loss, s.dpsi_rmse, s.grad_norm);
    }
    let senders: Vec<&str> = r.senders.iter().map(String::as_str).collect();
    println!("  demo chunks     {} accepted ({} steps) from {}", r.chunks_accepted, r.steps_received, senders.join(", "));
    let reasons: Vec<String> = r.rejections.iter().map(|(k, v)| format!("{k}: {v}")).collect();
    println!(
        "  refused         {} chunks [{}], {} undecodable messages, {} stream restarts",
        r.chunks_rejected,
        reasons.join(", "),
        r.decode_errors,
        r.stream_breaks
    );
    println!("  broadcasts      {} (last version {:?})", r.broadcasts, r.last_broadcast_version);
    println!("  replay          {} steps", r.replay_steps);
    if let Some(p) = &r.weights_file {
        println!("  weights         {}", p.display());
    }
    if let Some(p) = &r.final_checkpoint {
        println!("  checkpoint      {}", p.display());
    }
    println!("  scalars         {}", r.scalars.display());
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        distill: DistillArgs,
    }

    #[test]
    fn arguments_resolve_to_a_process_config() {
        let config = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/distill.toml");
        let cli = Cli::try_parse_from([
            "lpnav",
            "--config",
            config.to_str().unwrap(),
            "--variant",
            "odom",
            "--steps",
            "300",
            "--connect",
            "tcp/127.0.0.1:7448",
            "--no-listen",
        ])
        .unwrap();
        let cfg = cli.distill.process_config().unwrap();
        assert_eq!(cfg.variant, PlannerVariant::Odometry);
        assert_eq!(cfg.max_steps, 300);
        assert_eq!(cfg.distill, DistillConfig::default());
        let bus = cli.distill.bus.to_config("r", "distiller-odom");
        assert_eq!(bus.connect, Some(vec!["tcp/127.0.0.1:7448".to_string()]));
        assert_eq!(bus.listen, Some(vec![]));

        let err = Cli::try_parse_from(["lpnav", "--variant", "gps"]).err().unwrap().to_string();
        assert!(err.contains("not a planner variant"), "{err}");
        let missing = Cli::try_parse_from(["lpnav", "--config", "/nonexistent/distill.toml"]).unwrap();
        let err = missing.distill.process_config().unwrap_err().to_string();
        assert!(err.contains("/nonexistent/distill.toml"), "{err}");
    }
}
