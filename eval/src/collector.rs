//! `lpnav collect`: the demo-collecting actor process. It rolls the body
//! (proxy, or the G1 under a frozen backbone) out under a teacher and
//! publishes DemoChunks for each planner variant on
//! `lpnav/<run>/demo/planner-<variant>/<actor>`, where a BC distiller
//! (`lpnav distill`) picks them up. With `--dagger P` it follows the
//! distiller's planner broadcast and lets the student drive a share P of
//! the episodes while the teacher still labels every step.
use crate::config::{BodyKind, PipelineConfig};
use crate::episodes::{episode_set, ScenarioSpec, Stream};
use crate::error::EvalError;
use crate::pipeline::{demo_options, rollout_config};
use crate::rollout::{collect_demos, obs_variant, Student};
use anyhow::{anyhow, Context};
use lpnav_model::{NamedState, PlannerConfig, PlannerGru, PlannerVariant};
use lpnav_nav::planner_obs::ObsVariant;
use lpnav_proto::messages::{DemoChunk, WeightsUpdate};
use lpnav_report::LabelControl;
use lpnav_telemetry::cli::{stop_on_signals, BusArgs};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Instant;

fn label_control(s: &str) -> Result<LabelControl, String> {
    serde_json::from_value(serde_json::Value::String(s.into()))
        .map_err(|_| format!("`{s}` is not a label control (dynamic, waypoint_only, key_goal_only)"))
}

fn variant(s: &str) -> Result<PlannerVariant, String> {
    match s {
        "dr" | "dead_reckoning" => Ok(PlannerVariant::DeadReckoning),
        "odom" | "odometry" => Ok(PlannerVariant::Odometry),
        other => Err(format!("`{other}` is not a planner variant (dr, odom)")),
    }
}

/// The distiller's policy name of a variant (`planner-dr`, `planner-odom`).
pub fn policy_name(v: PlannerVariant) -> &'static str {
    lpnav_distill::replay::policy_name(v)
}

/// Arguments of `lpnav collect`.
#[derive(Debug, Clone, clap::Args)]
pub struct CollectArgs {
    /// Scenario, teacher, body and chunk settings (the evaluation config).
    #[arg(long, default_value = "configs/eval/proxy.toml")]
    pub config: PathBuf,
    /// Run name: the key space shared with the distiller.
    #[arg(long, default_value = "distill")]
    pub run: String,
    /// This actor's id (default: host-pid).
    #[arg(long)]
    pub actor_id: Option<String>,
    /// Body (overrides the config).
    #[arg(long, value_enum)]
    pub body: Option<BodyKind>,
    /// Frozen backbone checkpoint (G1 body).
    #[arg(long)]
    pub backbone: Option<PathBuf>,
    /// Which bearing the labels follow.
    #[arg(long, value_parser = label_control, default_value = "dynamic")]
    pub control: LabelControl,
    /// The key-goal bearing drives while the labels stay the shaped target.
    #[arg(long)]
    pub no_teacher_forcing: bool,
    /// Planner variants to publish chunks for (comma separated: dr, odom).
    #[arg(long, value_parser = variant, value_delimiter = ',', default_value = "dr,odom")]
    pub variants: Vec<PlannerVariant>,
    /// Layout seed of the demo stream (distinct actors: distinct seeds).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Episodes per task and round.
    #[arg(long, default_value_t = 16)]
    pub episodes: u32,
    /// Rounds to collect (0: until Ctrl-C).
    #[arg(long, default_value_t = 0)]
    pub rounds: u32,
    /// Parallel bodies (overrides the config's `envs`).
    #[arg(long)]
    pub envs: Option<usize>,
    /// DAgger: probability per episode that the student (the newest planner
    /// broadcast of the first variant) drives; 0 = the teacher always drives.
    #[arg(long, default_value_t = 0.0)]
    pub dagger: f32,
    #[command(flatten)]
    pub bus: BusArgs,
}

/// Counters of a collection run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CollectSummary {
    pub rounds: u32,
    pub episodes: usize,
    pub chunks_sent: u64,
    pub labelled_steps: usize,
    pub student_episodes: usize,
    pub student_version: u64,
    pub teacher_success: f32,
}

fn build_fleet(cfg: &PipelineConfig, backbone: Option<&std::path::Path>) -> Result<Box<dyn crate::NavFleet>, EvalError> {
    match (cfg.body, backbone) {
        (BodyKind::G1, Some(path)) => {
            let env = crate::g1_fleet::env_config(cfg);
            Ok(Box::new(crate::g1_fleet::G1Fleet::new(cfg.envs, &env, path)?))
        }
        (BodyKind::G1, None) => Err(EvalError::Config {
            field: "body".into(),
            reason: "the G1 body needs --backbone <checkpoint>".into(),
        }),
        (BodyKind::Proxy, _) => crate::pipeline::build_fleet(cfg),
    }
}

/// Collects and publishes until the rounds are done or Ctrl-C.
pub fn run_collect(args: &CollectArgs) -> anyhow::Result<CollectSummary> {
    let mut cfg = PipelineConfig::load(&args.config)?;
    if let Some(b) = args.body {
        cfg.body = b;
    }
    if let Some(n) = args.envs {
        cfg.envs = n;
    }
    cfg.validate()?;
    anyhow::ensure!(!args.variants.is_empty(), "--variants needs at least one of dr, odom");
    anyhow::ensure!((0.0..=1.0).contains(&args.dagger), "--dagger {} must be a probability in [0, 1]", args.dagger);
    let actor_id = args.actor_id.clone().unwrap_or_else(lpnav_bus::config::default_sender_id);
    lpnav_proto::keys::segment("actor id", &actor_id).map_err(|e| anyhow!("--actor-id: {e}"))?;
    let bus = args.bus.open(&args.run, &actor_id).map_err(|e| anyhow!("{e}"))?;
    let keys = bus.keys().clone();
    let publishers = args
        .variants
        .iter()
        .map(|&v| Ok((obs_variant(v), bus.publisher::<DemoChunk>(&keys.demo(policy_name(v), &actor_id))?)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    // A collector's token names its role, so a PPO learner on the same
    // run does not wait for chunks it will never send.
    let _alive = bus.declare_alive(lpnav_proto::keys::AliveRole::DemoCollector, &actor_id)?;
    // DAgger: follow the first variant's planner broadcast.
    let student_variant = args.variants[0];
    let weights = if args.dagger > 0.0 { Some(bus.subscribe::<WeightsUpdate>(&keys.weights(policy_name(student_variant)))?) } else { None };
    let mut student: Option<(PlannerGru, u64)> = None;

    let mut fleet = build_fleet(&cfg, args.backbone.as_deref()).context("building the bodies")?;
    let rcfg = rollout_config(&cfg);
    let mut opts = demo_options(&cfg, args.control, !args.no_teacher_forcing);
    opts.actor_id = actor_id.clone();
    opts.variants = args.variants.iter().map(|&v| obs_variant(v)).collect();
    let spec = ScenarioSpec { layouts: &cfg.layouts, teacher: &cfg.teacher, speed_range_mps: cfg.speed_range_mps };
    let stop = stop_on_signals();
    let mut summary = CollectSummary::default();
    let mut successes = 0usize;
    let started = Instant::now();
    eprintln!(
        "lpnav collect: {} bodies ({}), {:?} labels, teacher forcing {}, publishing {:?} on {}",
        cfg.envs,
        cfg.body.name(),
        args.control,
        !args.no_teacher_forcing,
        args.variants,
        keys.demo_all("<policy>")
    );
    let mut round = 0u32;
    while !stop.load(Ordering::Relaxed) && (args.rounds == 0 || round < args.rounds) {
        if let Some(sub) = &weights {
            let mut newest: Option<WeightsUpdate> = None;
            while let Ok(Some(env)) = sub.try_recv() {
                if newest.as_ref().is_none_or(|n| env.message.version > n.version) {
                    newest = Some(env.message);
                }
            }
            if let Some(update) = newest {
                let pcfg = PlannerConfig { obs_layout: obs_variant(student_variant).fingerprint(), ..PlannerConfig::new(student_variant) };
                let mut p = PlannerGru::new(pcfg, tch::Device::Cpu)?;
                match p.load_weights_update(&update) {
                    Ok(v) => student = Some((p, v)),
                    Err(e) => eprintln!("lpnav collect: refused planner weights v{}: {e}", update.version),
                }
            }
        }
        let mut setups = Vec::new();
        for &task in &cfg.tasks {
            setups.extend(episode_set(&spec, task, args.seed, Stream::Demo, round * args.episodes, args.episodes)?);
        }
        let student_ref = student.as_ref().map(|(p, v)| Student { planner: p, drive_prob: args.dagger, version: *v });
        let mut sent = 0u64;
        let mut send_error = None;
        let mut sink = |variant: ObsVariant, chunk: DemoChunk| -> Result<(), EvalError> {
            if let Some((_, p)) = publishers.iter().find(|(v, _)| *v == variant) {
                if let Err(e) = p.send(&chunk) {
                    send_error = Some(e.to_string());
                } else {
                    sent += 1;
                }
            }
            Ok(())
        };
        let stats = collect_demos(fleet.as_mut(), &setups, &opts, student_ref, &rcfg, &mut sink, None)?;
        if let Some(e) = send_error {
            eprintln!("lpnav collect: a demo chunk was not sent: {e}");
        }
        successes += stats.results.iter().filter(|r| r.success()).count();
        summary.rounds += 1;
        summary.episodes += stats.episodes;
        summary.chunks_sent += sent;
        summary.labelled_steps += stats.labelled_steps;
        summary.student_episodes += stats.student_episodes;
        summary.student_version = student.as_ref().map_or(0, |(_, v)| *v);
        summary.teacher_success = successes as f32 / summary.episodes.max(1) as f32;
        eprintln!(
            "lpnav collect: round {} done: {} episodes, {} chunks, {} labelled steps, student v{} drove {} ({:.0} s)",
            round,
            stats.episodes,
            sent,
            stats.labelled_steps,
            summary.student_version,
            stats.student_episodes,
            started.elapsed().as_secs_f64()
        );
        round += 1;
    }
    println!(
        "lpnav collect: {} rounds, {} episodes ({:.0}% teacher first-approach successes), {} chunks, {} labelled steps per variant",
        summary.rounds,
        summary.episodes,
        100.0 * summary.teacher_success,
        summary.chunks_sent,
        summary.labelled_steps
    );
    bus.close()?;
    Ok(summary)
}
