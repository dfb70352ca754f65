//! `lpnav bench walk`: the walk table of issue 13's stage (b), measured the
//! way a user would check it. For each seed it starts `lpnav record` and
//! `lpnav deploy --family flat --goal X,Y --speed V --duration D --seed S`
//! as separate processes on the local bus (each seed on its own source, so
//! the runs never mix), reads the recording back, and scores the base path:
//! the lowest the base went and the mean planar speed toward the goal.
//!
//! ```text
//! lpnav bench walk --weights results/g1_backbone/deploy/ckpt-*.safetensors --out runs/walk
//! ```
//!
//! (`--layout configs/layouts/side_wall.toml` walks the same table in an
//! obstacle layout instead: a wall beside the path, in the rays, never in
//! the way) prints one row per model and seed, a pass count per model, and writes
//! `walk.csv`, `summary.json`, `paths.png`, `heights.png` and the MCAP
//! recordings under `--out`.
use anyhow::{bail, Context, Result};
use lpnav_deploy::cli::SimModel;
use lpnav_plot::{LegendPlacement, LinePlot, Rgba, Series};
use lpnav_proto::envelope;
use lpnav_proto::messages::Telemetry;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// What a walk run is asked to do and what counts as walking.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct WalkOptions {
    /// Backbone weights (a weights file or a PPO checkpoint).
    pub weights: PathBuf,
    /// Seeds 0..seeds per model.
    pub seeds: u64,
    /// The sim models to run (training, mesh).
    pub models: Vec<SimModel>,
    /// Body-frame goal, m.
    pub goal: [f32; 2],
    /// Commanded speed, m/s.
    pub speed: f32,
    /// Robot seconds per run.
    pub duration_s: f64,
    /// Run at the wall-clock rate (as a robot would), not as fast as possible.
    pub realtime: bool,
    /// Deploy/record pairs running at once.
    pub jobs: usize,
    /// The base must never drop below this, m (issue 13: 0.45).
    pub min_height_m: f32,
    /// Mean planar speed toward the goal must reach this, m/s (0.35).
    pub min_speed_mps: f32,
    /// Share of the 50 Hz stream the recording must hold for a row to count
    /// (issue 15's live-telemetry bar: 0.95).
    pub min_coverage: f64,
    /// An obstacle layout file to walk in instead of flat ground (`None`:
    /// `--family flat`, issue 13's walk table).
    #[serde(default)]
    pub layout: Option<PathBuf>,
    /// Where the recordings, the table and the pictures go.
    pub out: PathBuf,
}

/// One seed's result, a row of `walk.csv`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct WalkRow {
    pub model: String,
    pub seed: u64,
    /// Telemetry samples in the recording.
    pub samples: usize,
    /// Samples recorded / control steps the deploy ran.
    pub coverage: f64,
    pub min_base_height_m: f32,
    /// Displacement along the start-to-goal direction over the run's time.
    pub speed_toward_goal_mps: f32,
    /// Planar distance from start to end, m.
    pub distance_m: f32,
    /// Remaining distance to the goal at the end, m.
    pub final_distance_to_goal_m: f32,
    /// The deploy's last mode (`walk`, `damping`, ...).
    pub final_mode: String,
    pub walks: bool,
}

/// The per-model tally.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct WalkSummary {
    pub options: WalkOptions,
    pub rows: Vec<WalkRow>,
    /// (model, seeds that walk, seeds run).
    pub passed: Vec<(String, usize, usize)>,
}

fn model_name(m: SimModel) -> &'static str {
    match m {
        SimModel::Training => "training",
        SimModel::Mesh => "mesh",
    }
}

/// One deploy + recorder pair in flight.
struct Pair {
    model: SimModel,
    seed: u64,
    mcap: PathBuf,
    recorder: Child,
    deploy: Child,
    log: PathBuf,
}

fn spawn_pair(exe: &Path, opts: &WalkOptions, model: SimModel, seed: u64) -> Result<Pair> {
    let name = format!("{}-seed{seed}", model_name(model));
    let source = format!("walk-{}-{seed}-{}", model_name(model), std::process::id());
    let mcap = opts.out.join(format!("{name}.mcap"));
    let rec_log = opts.out.join(format!("{name}.record.log"));
    let log = opts.out.join(format!("{name}.deploy.log"));
    let file = |p: &Path| std::fs::File::create(p).with_context(|| format!("creating {}", p.display()));
    let rec_out = file(&rec_log)?;
    let recorder = Command::new(exe)
        .arg("record")
        .arg(&mcap)
        .args(["--key", &format!("lpnav/{source}/telemetry/**")])
        .stdout(Stdio::from(rec_out.try_clone()?))
        .stderr(Stdio::from(rec_out))
        .spawn()
        .context("starting lpnav record")?;
    let out = file(&log)?;
    let mut deploy = Command::new(exe);
    deploy
        .args(["deploy", "--robot", "sim", "--model", model_name(model)]);
    match &opts.layout {
        Some(layout) => deploy.arg("--layout").arg(layout),
        None => deploy.args(["--family", "flat"]),
    };
    deploy
        .arg("--weights")
        .arg(&opts.weights)
        .args(["--goal", &format!("{},{}", opts.goal[0], opts.goal[1])])
        .args(["--speed", &opts.speed.to_string(), "--duration", &opts.duration_s.to_string()])
        .args(["--seed", &seed.to_string(), "--source", &source, "--wait-subscribers", "30"])
        .stdout(Stdio::from(out.try_clone()?))
        .stderr(Stdio::from(out));
    if !opts.realtime {
        deploy.arg("--no-realtime");
    }
    let deploy = match deploy.spawn() {
        Ok(child) => child,
        Err(e) => {
            stop_child(recorder);
            return Err(e).context("starting lpnav deploy");
        }
    };
    Ok(Pair { model, seed, mcap, recorder, deploy, log })
}

/// Ends a child this bench started and reaps it (no orphan outlives a
/// failed run).
fn stop_child(mut child: Child) {
    let _ = child.kill();
    let _ = child.wait();
}

/// Waits for the deploy, lets the last samples arrive, then stops the
/// recorder the way a user would (Ctrl-C), so it writes its summary.
fn finish_pair(mut pair: Pair) -> Result<(WalkRow, BasePath)> {
    let status = pair.deploy.wait();
    std::thread::sleep(Duration::from_millis(1500));
    // SAFETY: kill(2) on our own child's pid; no memory is involved.
    unsafe { libc::kill(pair.recorder.id() as libc::pid_t, libc::SIGINT) };
    let deadline = Instant::now() + Duration::from_secs(20);
    let recorded = loop {
        if let Some(s) = pair.recorder.try_wait()? {
            break s;
        }
        if Instant::now() > deadline {
            let _ = pair.recorder.kill();
            break pair.recorder.wait()?;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let status = status.context("waiting for lpnav deploy")?;
    let log = std::fs::read_to_string(&pair.log).unwrap_or_default();
    if !status.success() {
        bail!("lpnav deploy ({} model, seed {}) failed ({status}); its output, {}:\n{log}", model_name(pair.model), pair.seed, pair.log.display());
    }
    let final_mode = log
        .lines()
        .find_map(|l| l.split("final mode `").nth(1).and_then(|r| r.split('`').next()))
        .unwrap_or("?")
        .to_string();
    score(&pair.mcap, model_name(pair.model), pair.seed, &final_mode)
        .with_context(|| format!("scoring {} (recorder exit: {recorded})", pair.mcap.display()))
}

/// The path of a recording: telemetry in step order.
pub fn read_path(mcap: &Path) -> Result<Vec<Telemetry>> {
    let contents = lpnav_telemetry::replay::read_recording(mcap)?;
    let mut samples = Vec::new();
    for (i, m) in contents.raw.iter().enumerate() {
        if !m.topic.contains("/telemetry/") {
            continue;
        }
        let e = envelope::decode::<Telemetry>(&m.data)
            .with_context(|| format!("message {i} on `{}` of {} is not telemetry", m.topic, mcap.display()))?;
        samples.push(e.message);
    }
    samples.sort_by_key(|t| t.step);
    samples.dedup_by_key(|t| t.step);
    Ok(samples)
}

/// A run's base track for the pictures: (time s, x, y, z) per sample.
type BasePath = Vec<[f64; 4]>;

/// Scores one recorded run (the caller applies the thresholds) and keeps
/// its base track, so each recording is decoded once.
fn score(mcap: &Path, model: &str, seed: u64, final_mode: &str) -> Result<(WalkRow, BasePath)> {
    let samples = read_path(mcap)?;
    let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
        bail!("{} holds no telemetry: the recorder heard nothing from the deploy", mcap.display());
    };
    let steps = (last.step - first.step + 1) as f64;
    let start = nalgebra::Vector2::new(first.base_pos[0], first.base_pos[1]);
    let end = nalgebra::Vector2::new(last.base_pos[0], last.base_pos[1]);
    let goal = nalgebra::Vector2::new(first.goal_world[0], first.goal_world[1]);
    let toward = (goal - start).try_normalize(1e-6).unwrap_or_else(nalgebra::Vector2::zeros);
    let elapsed = (last.time_s - first.time_s).max(1e-6) as f32;
    let track = samples.iter().map(|t| [t.time_s, t.base_pos[0] as f64, t.base_pos[1] as f64, t.base_pos[2] as f64]).collect();
    let row = WalkRow {
        model: model.into(),
        seed,
        samples: samples.len(),
        coverage: samples.len() as f64 / steps.max(1.0),
        min_base_height_m: samples.iter().map(|t| t.base_pos[2]).fold(f32::INFINITY, f32::min),
        speed_toward_goal_mps: (end - start).dot(&toward) / elapsed,
        distance_m: (end - start).norm(),
        final_distance_to_goal_m: (goal - end).norm(),
        final_mode: final_mode.into(),
        walks: false,
    };
    Ok((row, track))
}

/// Runs every model and seed, `opts.jobs` pairs at a time.
pub fn run_walk(opts: &WalkOptions) -> Result<WalkSummary> {
    if opts.seeds == 0 || opts.models.is_empty() || opts.jobs == 0 {
        bail!("nothing to run: {} seeds, models {:?}, {} jobs", opts.seeds, opts.models, opts.jobs);
    }
    if !(opts.duration_s > 0.0 && opts.duration_s.is_finite() && opts.speed.is_finite()) {
        bail!("--seconds {} and --speed {} must be finite, the duration positive", opts.duration_s, opts.speed);
    }
    std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let exe = std::env::current_exe().context("locating the lpnav binary")?;
    let todo: Vec<(SimModel, u64)> = opts.models.iter().flat_map(|&m| (0..opts.seeds).map(move |s| (m, s))).collect();
    let bar = indicatif::ProgressBar::new(todo.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} walk runs {pos}/{len} [{elapsed_precise}] {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let (mut rows, mut tracks) = (Vec::new(), Vec::new());
    for batch in todo.chunks(opts.jobs) {
        let mut pairs = Vec::with_capacity(batch.len());
        for &(m, s) in batch {
            match spawn_pair(&exe, opts, m, s) {
                Ok(pair) => pairs.push(pair),
                Err(e) => {
                    for pair in pairs {
                        stop_child(pair.deploy);
                        stop_child(pair.recorder);
                    }
                    return Err(e);
                }
            }
        }
        // Every pair is waited for before an error is returned, so none is
        // left running.
        let finished: Vec<(SimModel, u64, Result<(WalkRow, BasePath)>)> =
            pairs.into_iter().map(|p| (p.model, p.seed, finish_pair(p))).collect();
        for (model, seed, result) in finished {
            bar.set_message(format!("{} seed {seed}", model_name(model)));
            let (mut row, track) = result?;
            row.walks = row.coverage >= opts.min_coverage
                && row.min_base_height_m >= opts.min_height_m
                && row.speed_toward_goal_mps >= opts.min_speed_mps;
            rows.push(row);
            tracks.push(track);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let passed = opts
        .models
        .iter()
        .map(|&m| {
            let of: Vec<&WalkRow> = rows.iter().filter(|r| r.model == model_name(m)).collect();
            (model_name(m).to_string(), of.iter().filter(|r| r.walks).count(), of.len())
        })
        .collect();
    let summary = WalkSummary { options: opts.clone(), rows, passed };
    write_outputs(&summary, &tracks)?;
    Ok(summary)
}

/// walk.csv, summary.json and the two pictures; `tracks[i]` is row i's.
fn write_outputs(summary: &WalkSummary, tracks: &[BasePath]) -> Result<()> {
    let out = &summary.options.out;
    let csv_path = out.join("walk.csv");
    let mut w = csv::Writer::from_path(&csv_path).with_context(|| format!("creating {}", csv_path.display()))?;
    for row in &summary.rows {
        w.serialize(row)?;
    }
    w.flush()?;
    std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(summary)?)?;
    let mut paths = LinePlot::new(format!(
        "Base paths to the goal ({}, {}) m at {} m/s",
        summary.options.goal[0], summary.options.goal[1], summary.options.speed
    ))
    .x_label("x (m, start heading)")
    .y_label("y (m)")
    .legend(LegendPlacement::Auto);
    let mut heights = LinePlot::new(format!("Base height (pass: never below {} m)", summary.options.min_height_m))
        .x_label("time (s)")
        .y_label("base height (m)")
        .legend(LegendPlacement::Auto);
    for (row, track) in summary.rows.iter().zip(tracks) {
        let color = if row.model == "mesh" { Rgba::ORANGE } else { Rgba::BLUE };
        let first = track.first().copied().unwrap_or_default();
        let label = if row.seed == 0 { format!("{} model", row.model) } else { String::new() };
        paths.push(Series::new(label.clone(), track.iter().map(|p| [p[1] - first[1], p[2] - first[2]])).color(color));
        heights.push(Series::new(label, track.iter().map(|p| [p[0], p[3]])).color(color));
    }
    paths.push(
        Series::new("goal", [[summary.options.goal[0] as f64, summary.options.goal[1] as f64]])
            .color(Rgba::GREEN)
            .markers(true),
    );
    paths.save_png(out.join("paths.png"), 1100, 500)?;
    heights.save_png(out.join("heights.png"), 1100, 450)?;
    Ok(())
}

/// The table `lpnav bench walk` prints.
pub fn format_summary(summary: &WalkSummary) -> String {
    let o = &summary.options;
    let mut s = format!(
        "lpnav bench walk: {} on {}, goal ({}, {}) m at {} m/s for {} s ({}), pass = base >= {} m and >= {} m/s toward the goal\n\n",
        o.weights.display(),
        o.layout.as_ref().map_or_else(|| "flat".to_string(), |l| format!("layout {}", l.display())),
        o.goal[0],
        o.goal[1],
        o.speed,
        o.duration_s,
        if o.realtime { "real time" } else { "as fast as possible" },
        o.min_height_m,
        o.min_speed_mps
    );
    let header = ["model", "seed", "min base height m", "speed toward goal m/s", "distance m", "left to goal m", "final mode", "recorded", "walks"];
    s.push_str(&crate::bench::markdown_table(
        &header,
        summary.rows.iter().map(|r| {
            vec![
                r.model.clone(),
                r.seed.to_string(),
                format!("{:.3}", r.min_base_height_m),
                format!("{:.3}", r.speed_toward_goal_mps),
                format!("{:.2}", r.distance_m),
                format!("{:.2}", r.final_distance_to_goal_m),
                r.final_mode.clone(),
                format!("{:.1}%", 100.0 * r.coverage),
                (if r.walks { "yes" } else { "no" }).to_string(),
            ]
        }),
    ));
    s.push('\n');
    for (model, ok, n) in &summary.passed {
        let speeds: Vec<f32> = summary.rows.iter().filter(|r| &r.model == model).map(|r| r.speed_toward_goal_mps).collect();
        let mean = speeds.iter().sum::<f32>() / speeds.len().max(1) as f32;
        s.push_str(&format!("{model} model: {ok} of {n} seeds walk (mean speed toward the goal {mean:.3} m/s)\n"));
    }
    s.push_str(&format!("written: {}/walk.csv, summary.json, paths.png, heights.png, *.mcap\n", o.out.display()));
    s
}
