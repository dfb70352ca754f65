//! The distiller process: subscribes to every actor's demo chunks, keeps
//! them in the sequence replay, trains while enough data is stored and
//! broadcasts versioned planner weights, like the PPO learner does for the
//! backbone.
//!
//! - Input: `DemoChunk`s on `keys.demo_all(policy)` (`lpnav/<run>/demo/planner-dr/*`). Undecodable messages are
//!   counted by the bus subscriber; decodable chunks that do not fit the
//!   planner (dimension, label width, variant, NaN) are refused, counted per
//!   reason and logged with the sender; neither stops the process. A
//!   sender's streams are restarted when its sequence numbers jump (lost
//!   or refused chunks, restart), so no window joins non-consecutive steps.
//! - Training: one optimiser step per loop turn once the replay holds
//!   `min_replay_steps`, draining newly arrived chunks between steps.
//! - Output: `WeightsUpdate` on `keys.weights("planner-dr" | "planner-odom")`
//!   every `broadcast_every` steps, served to late joiners by a latest-value
//!   queryable; in the run directory `config.toml` (resolved), `distill.csv`
//!   (scalars), `checkpoints/distill-<step>.safetensors` and, at the end,
//!   `<policy>.safetensors` (inference weights).
//!
//! ```no_run
//! use lpnav_bus::{Bus, BusConfig};
//! use lpnav_distill::{run_distiller, DistillerProcessConfig};
//! use std::sync::atomic::AtomicBool;
//!
//! let bus = Bus::open(&BusConfig::local("run1").with_sender("distiller-dr")).unwrap();
//! let cfg = DistillerProcessConfig { run_dir: "runs/run1/distill-dr".into(), max_steps: 1000, ..Default::default() };
//! let report = run_distiller(&cfg, &bus, &AtomicBool::new(false)).unwrap();
//! println!("{} steps, {} chunks, version {}", report.steps, report.chunks_accepted, report.version);
//! ```
use crate::config::DistillConfig;
use crate::distiller::{BcStats, Distiller};
use crate::error::DistillError;
use indicatif::{ProgressBar, ProgressStyle};
use lpnav_bus::Bus;
use lpnav_model::{PlannerConfig, PlannerVariant};
use lpnav_proto::envelope::Envelope;
use lpnav_proto::messages::{DemoChunk, WeightsUpdate};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Settings of the distiller process (training settings in [`DistillConfig`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DistillerProcessConfig {
    /// Which planner to train (`dead_reckoning` or `odometry`).
    pub variant: PlannerVariant,
    /// Where `config.toml`, `distill.csv`, `checkpoints/` and the final weights go.
    pub run_dir: PathBuf,
    /// Stop when the version (optimiser steps, resumed ones included)
    /// reaches this; 0 = until stopped.
    pub max_steps: u64,
    /// Demo chunks queued before the actors are held back: a chunk is a
    /// few MB, so this bounds the memory a slow distiller can be made to use.
    pub queue_capacity: usize,
    /// Observation-layout fingerprint stamped on the weights (the actors'
    /// planner layout); an actor with another layout refuses them.
    pub obs_layout: String,
    /// Continue from the newest checkpoint in `run_dir`.
    pub resume: bool,
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// Checkpoints kept in `checkpoints/` (older ones are deleted); 0 = all.
    pub keep_checkpoints: usize,
    pub distill: DistillConfig,
}

impl Default for DistillerProcessConfig {
    fn default() -> Self {
        Self {
            variant: PlannerVariant::DeadReckoning,
            run_dir: PathBuf::from("runs/distill"),
            max_steps: 0,
            queue_capacity: 64,
            obs_layout: String::new(),
            resume: false,
            progress: false,
            keep_checkpoints: 5,
            distill: DistillConfig::default(),
        }
    }
}

/// The files of one distiller run.
#[derive(Debug, Clone)]
pub struct DistillRunDir {
    pub root: PathBuf,
}

impl DistillRunDir {
    pub fn create(root: &Path) -> Result<Self, DistillError> {
        let checkpoints = root.join("checkpoints");
        std::fs::create_dir_all(&checkpoints).map_err(DistillError::io(&checkpoints))?;
        Ok(Self { root: root.to_path_buf() })
    }
    /// The resolved process config.
    pub fn config(&self) -> PathBuf {
        self.root.join("config.toml")
    }
    pub fn scalars(&self) -> PathBuf {
        self.root.join("distill.csv")
    }
    pub fn checkpoint(&self, step: u64) -> PathBuf {
        self.root.join("checkpoints").join(format!("distill-{step:06}.safetensors"))
    }
    /// Final inference weights, `<policy>.safetensors`.
    pub fn weights(&self, policy: &str) -> PathBuf {
        self.root.join(format!("{policy}.safetensors"))
    }
    /// Checkpoints by step, oldest first.
    pub fn checkpoints(&self) -> Vec<(u64, PathBuf)> {
        let Ok(entries) = std::fs::read_dir(self.root.join("checkpoints")) else { return Vec::new() };
        let mut found: Vec<(u64, PathBuf)> = entries
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                let step = name.strip_prefix("distill-")?.strip_suffix(".safetensors")?.parse().ok()?;
                Some((step, e.path()))
            })
            .collect();
        found.sort();
        found
    }
    pub fn latest_checkpoint(&self) -> Option<(u64, PathBuf)> {
        self.checkpoints().pop()
    }
}

/// What a distiller run did.
#[derive(Debug, Clone, Default)]
pub struct DistillerReport {
    /// Version at the start (non-zero after a resume).
    pub first_version: u64,
    /// Version at the end.
    pub version: u64,
    /// Optimiser steps taken in this run.
    pub steps: u64,
    /// Steps skipped for non-finite values.
    pub skipped_steps: u64,
    pub chunks_accepted: u64,
    pub chunks_rejected: u64,
    /// Refused chunks per reason (`ChunkError::class`).
    pub rejections: BTreeMap<String, u64>,
    /// Messages on the demo key that did not decode (per the bus subscriber).
    pub decode_errors: u64,
    /// Times a sender's streams were restarted (sequence gap or refused chunk).
    pub stream_breaks: u64,
    /// Demo steps stored.
    pub steps_received: u64,
    /// Steps in the replay at the end.
    pub replay_steps: usize,
    pub senders: BTreeSet<String>,
    pub broadcasts: u64,
    pub last_broadcast_version: Option<u64>,
    /// Labelled samples trained on.
    pub samples_trained: u64,
    pub last_stats: Option<BcStats>,
    pub wall_s: f64,
    /// Time spent in optimiser steps.
    pub train_s: f64,
    pub final_checkpoint: Option<PathBuf>,
    pub weights_file: Option<PathBuf>,
    pub scalars: PathBuf,
}

/// One line of `distill.csv`: means over one `log_every` interval. The
/// header is these field names (the `csv` crate's serde rows), so a new
/// column is one field here.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct DistillRow {
    /// Optimiser steps so far (the planner version).
    pub step: u64,
    pub loss: f64,
    pub dpsi_rmse: f64,
    /// NaN for the Odom planner (no velocity head).
    pub vx_rmse: f64,
    /// Samples trained on in the interval.
    pub samples: u64,
    pub steps_per_s: f64,
    pub samples_per_s: f64,
    pub grad_norm: f64,
    pub learning_rate: f64,
    /// Env steps held in the replay.
    pub replay_steps: u64,
    /// Demo chunks accepted so far.
    pub chunks: u64,
    /// Demo chunks refused so far.
    pub rejected: u64,
    pub wall_s: f64,
}

/// The rows of a `distill.csv`, naming the file and record that does not
/// parse.
pub fn read_distill_csv(path: &Path) -> Result<Vec<DistillRow>, DistillError> {
    let mut reader = csv::Reader::from_path(path).map_err(|e| DistillError::Csv { path: path.to_path_buf(), reason: e.to_string() })?;
    reader
        .deserialize()
        .map(|row| row.map_err(|e| DistillError::Csv { path: path.to_path_buf(), reason: e.to_string() }))
        .collect()
}

/// Appends [`DistillRow`]s to `distill.csv`, the header first in a new or
/// empty file.
struct ScalarCsv {
    writer: csv::Writer<std::fs::File>,
    path: PathBuf,
}

impl ScalarCsv {
    fn open(path: &Path, append: bool) -> Result<Self, DistillError> {
        let exists = append && path.metadata().is_ok_and(|m| m.len() > 0);
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(exists)
            .write(true)
            .truncate(!exists)
            .open(path)
            .map_err(DistillError::io(path))?;
        let writer = csv::WriterBuilder::new().has_headers(!exists).from_writer(file);
        Ok(Self { writer, path: path.to_path_buf() })
    }
    fn row(&mut self, row: &DistillRow) -> Result<(), DistillError> {
        let csv_error = |e: csv::Error| DistillError::Csv { path: self.path.clone(), reason: e.to_string() };
        self.writer.serialize(row).map_err(csv_error)?;
        self.writer.flush().map_err(DistillError::io(&self.path))
    }
}

/// Sums over one logging interval.
#[derive(Default)]
struct Interval {
    steps: u64,
    loss: f64,
    dpsi_mse: f64,
    vx_mse: f64,
    samples: u64,
    grad_norm: f64,
    started: Option<Instant>,
}

impl Interval {
    fn add(&mut self, s: &BcStats) {
        self.started.get_or_insert_with(Instant::now);
        self.steps += 1;
        self.loss += s.loss;
        self.dpsi_mse += s.dpsi_rmse * s.dpsi_rmse;
        self.vx_mse += s.vx_rmse.map_or(f64::NAN, |v| v * v);
        self.samples += s.samples as u64;
        self.grad_norm += s.grad_norm;
    }
}

/// Handles one received chunk: stream continuity, storage, rejection bookkeeping.
struct Intake {
    last_seq: HashMap<String, u64>,
    logged: BTreeSet<(String, &'static str)>,
}

impl Intake {
    fn take(&mut self, env: Envelope<DemoChunk>, distiller: &mut Distiller, report: &mut DistillerReport) -> Result<(), DistillError> {
        let sender = env.header.sender_id;
        report.senders.insert(sender.clone());
        // A gap (lost messages) or a restart (lower number): the chunk does
        // not continue the stored streams.
        if let Some(last) = self.last_seq.insert(sender.clone(), env.header.seq) {
            if env.header.seq != last.wrapping_add(1) {
                distiller.replay_mut().break_streams(&sender);
                report.stream_breaks += 1;
            }
        }
        match distiller.add_demo(&sender, &env.message) {
            Ok(steps) => {
                report.chunks_accepted += 1;
                report.steps_received += steps as u64;
                Ok(())
            }
            Err(DistillError::Chunk { source, .. }) => {
                report.chunks_rejected += 1;
                let count = report.rejections.entry(source.class().to_string()).or_default();
                *count += 1;
                // The next good chunk of this sender does not follow the last stored one.
                distiller.replay_mut().break_streams(&sender);
                report.stream_breaks += 1;
                // Every first rejection per (sender, reason) in full, then every 100th.
                if self.logged.insert((sender.clone(), source.class())) || *count % 100 == 0 {
                    eprintln!(
                        "distiller: rejected demo chunk #{} from `{sender}` (seq {}): {source} [{} so far for `{}`]",
                        report.chunks_rejected,
                        env.header.seq,
                        *count,
                        source.class()
                    );
                }
                Ok(())
            }
            Err(other) => Err(other),
        }
    }
}

/// Runs the distiller until `stop` is set or `cfg.max_steps` is reached.
pub fn run_distiller(cfg: &DistillerProcessConfig, bus: &Bus, stop: &AtomicBool) -> Result<DistillerReport, DistillError> {
    let started = Instant::now();
    let dir = DistillRunDir::create(&cfg.run_dir)?;
    let resolved = toml::to_string(cfg)
        .map_err(|e| DistillError::ConfigParse { path: dir.config(), reason: format!("serialising: {e}") })?;
    lpnav_model::weights::write_atomic(&dir.config(), resolved.as_bytes())?;
    let planner_cfg = PlannerConfig { obs_layout: cfg.obs_layout.clone(), ..PlannerConfig::new(cfg.variant) };
    let mut distiller = Distiller::with_planner_config(planner_cfg, &cfg.distill)?;
    if cfg.resume {
        if let Some((_, path)) = dir.latest_checkpoint() {
            distiller.load_checkpoint(&path)?;
            eprintln!("distiller: resumed from {} at version {}", path.display(), distiller.version());
        }
    }
    let mut report = DistillerReport { first_version: distiller.version(), scalars: dir.scalars(), ..Default::default() };
    let mut csv = ScalarCsv::open(&dir.scalars(), cfg.resume)?;

    let keys = bus.keys().clone();
    let demos = bus.subscribe_bounded::<DemoChunk>(&keys.demo_all(crate::replay::policy_name(cfg.variant)), cfg.queue_capacity.max(1))?;
    let weights = bus.latest_publisher::<WeightsUpdate>(&keys.weights(distiller.policy()))?;
    let broadcast = |distiller: &Distiller, report: &mut DistillerReport| -> Result<(), DistillError> {
        weights.send(&distiller.weights_update()?)?;
        report.broadcasts += 1;
        report.last_broadcast_version = Some(distiller.version());
        Ok(())
    };
    // A resumed distiller has weights worth serving before its next step.
    if distiller.version() > 0 {
        broadcast(&distiller, &mut report)?;
    }

    let bar = if cfg.progress {
        if cfg.max_steps > 0 {
            ProgressBar::new(cfg.max_steps)
        } else {
            ProgressBar::new_spinner()
        }
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} step {pos}/{len} {elapsed_precise} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    bar.set_position(distiller.version());
    bar.set_message("waiting for demo chunks");

    let mut intake = Intake { last_seq: HashMap::new(), logged: BTreeSet::new() };
    let mut interval = Interval::default();
    let mut last_checkpoint = distiller.version();
    let min_steps = cfg.distill.min_replay_steps.max(1);
    let done = |d: &Distiller| cfg.max_steps > 0 && d.version() >= cfg.max_steps;
    while !stop.load(Ordering::Relaxed) && !done(&distiller) {
        // New chunks first (bounded, so a flood cannot starve training).
        for _ in 0..cfg.queue_capacity.max(1) {
            match demos.try_recv()? {
                Some(env) => intake.take(env, &mut distiller, &mut report)?,
                None => break,
            }
        }
        if distiller.replay().len() < min_steps {
            if let Some(env) = demos.recv_timeout(Duration::from_millis(50))? {
                intake.take(env, &mut distiller, &mut report)?;
            }
            bar.set_message(format!(
                "waiting for data: {} / {min_steps} steps stored, {} chunks ({} refused)",
                distiller.replay().len(),
                report.chunks_accepted,
                report.chunks_rejected
            ));
            bar.tick();
            continue;
        }
        let stats = match distiller.train_step() {
            Ok(s) => s,
            Err(e @ DistillError::NonFinite { .. }) => {
                eprintln!("distiller: {e}");
                report.skipped_steps += 1;
                continue;
            }
            Err(e) => return Err(e),
        };
        report.steps += 1;
        report.samples_trained += stats.samples as u64;
        report.train_s += stats.seconds;
        interval.add(&stats);
        let version = distiller.version();
        if cfg.distill.broadcast_every > 0 && version % cfg.distill.broadcast_every == 0 {
            broadcast(&distiller, &mut report)?;
        }
        if cfg.distill.log_every > 0 && version % cfg.distill.log_every == 0 {
            let n = interval.steps.max(1) as f64;
            let seconds = interval.started.map_or(0.0, |t| t.elapsed().as_secs_f64()).max(1e-9);
            csv.row(&DistillRow {
                step: version,
                loss: interval.loss / n,
                dpsi_rmse: (interval.dpsi_mse / n).sqrt(),
                vx_rmse: (interval.vx_mse / n).sqrt(),
                samples: interval.samples,
                steps_per_s: interval.steps as f64 / seconds,
                samples_per_s: interval.samples as f64 / seconds,
                grad_norm: interval.grad_norm / n,
                learning_rate: stats.learning_rate,
                replay_steps: distiller.replay().len() as u64,
                chunks: report.chunks_accepted,
                rejected: report.chunks_rejected,
                wall_s: started.elapsed().as_secs_f64(),
            })?;
            bar.set_message(format!(
                "loss {:.4}  dpsi rmse {:.3} rad{}  {:.1} steps/s  replay {} steps  chunks {} ({} refused, {} undecodable)",
                interval.loss / n,
                (interval.dpsi_mse / n).sqrt(),
                stats.vx_rmse.map(|_| format!("  vx rmse {:.3} m/s", (interval.vx_mse / n).sqrt())).unwrap_or_default(),
                interval.steps as f64 / seconds,
                distiller.replay().len(),
                report.chunks_accepted,
                report.chunks_rejected,
                demos.stats().total_decode_errors(),
            ));
            interval = Interval::default();
        }
        if cfg.distill.checkpoint_every > 0 && version % cfg.distill.checkpoint_every == 0 {
            save_checkpoint(&distiller, &dir, cfg.keep_checkpoints)?;
            last_checkpoint = version;
        }
        bar.set_position(version);
        report.last_stats = Some(stats);
    }
    // Final state (also on stop): checkpoint, weights file, broadcast.
    if distiller.version() != last_checkpoint || dir.latest_checkpoint().is_none() {
        save_checkpoint(&distiller, &dir, cfg.keep_checkpoints)?;
    }
    if distiller.version() > 0 {
        let path = dir.weights(distiller.policy());
        distiller.save_weights(&path)?;
        report.weights_file = Some(path);
        if report.last_broadcast_version != Some(distiller.version()) {
            broadcast(&distiller, &mut report)?;
        }
    }
    bar.finish_and_clear();
    report.final_checkpoint = dir.latest_checkpoint().map(|(_, p)| p);
    report.version = distiller.version();
    report.replay_steps = distiller.replay().len();
    report.decode_errors = demos.stats().total_decode_errors();
    report.wall_s = started.elapsed().as_secs_f64();
    Ok(report)
}

fn save_checkpoint(distiller: &Distiller, dir: &DistillRunDir, keep: usize) -> Result<(), DistillError> {
    distiller.save_checkpoint(&dir.checkpoint(distiller.version()))?;
    if keep > 0 {
        let all = dir.checkpoints();
        for (_, old) in all.iter().take(all.len().saturating_sub(keep)) {
            // A checkpoint that cannot be deleted only costs disk space.
            let _ = std::fs::remove_file(old);
        }
    }
    Ok(())
}
