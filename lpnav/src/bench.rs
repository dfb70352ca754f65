//! `lpnav bench sim`: raw MuJoCo speed of the training model against the
//! menagerie mesh model in the same floor + obstacle scene, single thread,
//! with MuJoCo's own timers showing where a step goes.
use anyhow::{Context, Result};
use lpnav_mujoco::{ffi, Data, Model};
use lpnav_proto::layout::LayoutFamily;
use lpnav_sim::layouts::{generate, LayoutConfig, ObstaclePool};
use lpnav_sim::robot::{GainPreset, RobotConfig, G1};
use lpnav_sim::env::{EnvConfig, VecEnv};
use lpnav_sim::scene;
use std::time::Instant;

#[derive(clap::Args)]
pub struct BenchArgs {
    /// What to benchmark: `sim` (raw MuJoCo vs the training model),
    /// `deploy` (control-loop step time and telemetry latency), `e2e`
    /// (training env-steps/s with 1 and 2 actor processes) or `chaos`
    /// (training through zenohd while actors and the router are killed),
    /// `walk` (issue 13's walk table: recorded deploys on flat, per seed) or
    /// `stand` (issue 13's stage (a) on a checkpoint: the training env of
    /// `--config`, deterministic backbone, episode lengths).
    what: String,
    /// Simulated seconds per measurement (`sim`, `deploy`).
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Training config of the `e2e` and `stand` runs.
    #[arg(long, default_value = "configs/train/smoke.toml")]
    config: std::path::PathBuf,
    /// PPO iterations per `e2e` run (the first `--warmup` are not timed).
    #[arg(long, default_value_t = 30)]
    iterations: u64,
    /// Untimed leading iterations of each `e2e` run.
    #[arg(long, default_value_t = 3)]
    warmup: usize,
    /// Wall seconds of the `chaos` run.
    #[arg(long, default_value_t = 300.0)]
    chaos_seconds: f64,
    /// Seconds between actor kills in the `chaos` run.
    #[arg(long, default_value_t = 30.0)]
    kill_every: f64,
    /// The router of the `chaos` run (scripts/setup.sh installs it).
    #[arg(long, default_value = ".deps/zenohd/bin/zenohd")]
    zenohd: std::path::PathBuf,
    /// Envs of the `stand` run (one batched inference per step).
    #[arg(long, default_value_t = 32)]
    envs: usize,
    /// Episodes each env of the `stand` run runs.
    #[arg(long, default_value_t = 2)]
    episodes: usize,
    /// Backbone of the `walk` and `stand` runs (a weights file or PPO checkpoint).
    #[arg(long)]
    weights: Option<std::path::PathBuf>,
    /// Seeds per model of the `walk` runs.
    #[arg(long, default_value_t = 10)]
    seeds: u64,
    /// Sim models of the `walk` runs: training, mesh (comma-separated).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "training,mesh")]
    models: Vec<lpnav_deploy::cli::SimModel>,
    /// Body-frame goal X,Y of the `walk` runs, m.
    #[arg(long, default_value = "10,0", value_delimiter = ',', num_args = 2)]
    goal: Vec<f32>,
    /// Commanded speed of the `walk` runs, m/s.
    #[arg(long, default_value_t = 0.5)]
    speed: f32,
    /// Robot seconds of each `walk` run.
    #[arg(long, default_value_t = 20.0)]
    duration: f64,
    /// Deploy/record pairs at once in the `walk` runs.
    #[arg(long, default_value_t = 5)]
    jobs: usize,
    /// Step the `walk` runs as fast as possible instead of in real time.
    #[arg(long)]
    no_realtime: bool,
    /// Obstacle layout of the `walk` runs (a layout TOML such as
    /// `configs/layouts/side_wall.toml`) in place of flat ground: does the
    /// backbone keep walking with a wall in its rays?
    #[arg(long)]
    layout: Option<std::path::PathBuf>,
    /// Output directory of the `walk` runs (recordings, table, pictures;
    /// the `stand` run writes its table and picture there too).
    #[arg(long, default_value = "runs/walk")]
    out: std::path::PathBuf,
}

/// A markdown table: the header row, its rule, one line per row.
pub fn markdown_table(header: &[&str], rows: impl IntoIterator<Item = Vec<String>>) -> String {
    let line = |cells: &[String]| format!("| {} |\n", cells.join(" | "));
    let mut out = line(&header.iter().map(|h| h.to_string()).collect::<Vec<_>>());
    out.push_str(&format!("|{}\n", "---|".repeat(header.len())));
    for row in rows {
        out.push_str(&line(&row));
    }
    out
}

struct Row {
    name: String,
    steps_per_s: f64,
    timers: [f64; 4],
}

fn measure(name: &str, mut model: Model, seconds: f64) -> Result<Row> {
    model.set_timestep(0.005);
    let cfg = RobotConfig { gains: GainPreset::Uniform { kp: 500.0, kd: 10.0 }, ..Default::default() };
    let g1 = G1::configure(&mut model, &cfg)?;
    let mut data = Data::new(&model);
    g1.reset_pose(&model, &mut data, 0.0, 0.0, 0.0);
    ObstaclePool::find(&model).apply(&mut model, &mut data, &generate(&LayoutConfig::default(), LayoutFamily::OpenWall, 0))?;
    data.forward(&model);
    let steps = (seconds / 0.005) as usize;
    let t = Instant::now();
    for _ in 0..steps {
        data.step(&model);
    }
    let el = t.elapsed().as_secs_f64();
    let tm = data.timers();
    let us = |k: u32| {
        let (d, n) = tm[k as usize];
        if n > 0 { 1e6 * d / n as f64 } else { 0.0 }
    };
    Ok(Row {
        name: name.into(),
        steps_per_s: steps as f64 / el,
        timers: [
            us(ffi::mjtTimer_mjTIMER_STEP),
            us(ffi::mjtTimer_mjTIMER_POS_COLLISION),
            us(ffi::mjtTimer_mjTIMER_CONSTRAINT),
            us(ffi::mjtTimer_mjTIMER_POSITION),
        ],
    })
}

pub fn run(args: BenchArgs) -> Result<()> {
    if args.what == "e2e" {
        let scratch = tempfile::tempdir().context("creating a scratch directory")?;
        let mut rows = vec![];
        for actors in [1, 2] {
            rows.push(crate::bench_e2e::run_row(&args.config, scratch.path(), actors, args.iterations, args.warmup)?);
        }
        println!(
            "lpnav bench e2e: {} ({} iterations per run, first {} untimed), {} cores",
            args.config.display(),
            args.iterations,
            args.warmup,
            std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0)
        );
        print!("{}", crate::bench_e2e::format_table(&rows));
        // The parts alone, after the runs, so the runs see an idle machine.
        let costs = crate::bench_e2e::measure_costs(&args.config, 240)?;
        print!("\n{}", crate::bench_e2e::format_costs(&costs, &rows));
        return Ok(());
    }
    if args.what == "walk" {
        let Some(weights) = args.weights.clone() else {
            anyhow::bail!("lpnav bench walk needs --weights <backbone or checkpoint>");
        };
        let &[gx, gy] = args.goal.as_slice() else { anyhow::bail!("--goal takes X,Y") };
        let opts = crate::bench_walk::WalkOptions {
            weights,
            seeds: args.seeds,
            models: args.models.clone(),
            goal: [gx, gy],
            speed: args.speed,
            duration_s: args.duration,
            realtime: !args.no_realtime,
            jobs: args.jobs,
            min_height_m: 0.45,
            min_speed_mps: 0.35,
            min_coverage: 0.95,
            layout: args.layout.clone(),
            out: args.out.clone(),
        };
        let summary = crate::bench_walk::run_walk(&opts)?;
        print!("{}", crate::bench_walk::format_summary(&summary));
        return Ok(());
    }
    if args.what == "stand" {
        let Some(weights) = args.weights.clone() else {
            anyhow::bail!("lpnav bench stand needs --weights <backbone or checkpoint> (and --config, the training config)");
        };
        let opts = crate::bench_stand::StandOptions {
            config: args.config.clone(),
            weights,
            envs: args.envs,
            episodes_per_env: args.episodes,
            // Layouts and draws no training env of the config walks.
            seed: 1_000_003,
            out: args.out.clone(),
        };
        let summary = crate::bench_stand::run_stand(&opts)?;
        print!("{}", crate::bench_stand::format_summary(&summary));
        return Ok(());
    }
    if args.what == "chaos" {
        let scratch = tempfile::tempdir().context("creating a scratch directory")?;
        let opts = crate::bench_chaos::ChaosOptions {
            config: args.config.clone(),
            duration_s: args.chaos_seconds,
            kill_every_s: args.kill_every,
            zenohd: args.zenohd.clone(),
        };
        let report = crate::bench_chaos::run_chaos(&opts, scratch.path())?;
        print!("{}", crate::bench_chaos::format_report(&report));
        return Ok(());
    }
    if args.what == "deploy" {
        let steps = (args.seconds * 50.0).round().max(50.0) as usize;
        let mut rows = lpnav_deploy::bench::run_bench(steps, steps, 50.0)?;
        rows.extend(lpnav_deploy::bench::run_dds_bench(steps, 77)?);
        print!("{}", lpnav_deploy::bench::format_table(&rows));
        return Ok(());
    }
    anyhow::ensure!(args.what == "sim", "unknown benchmark `{}`; try `lpnav bench sim`, `lpnav bench deploy`, `lpnav bench e2e`, `lpnav bench chaos`, `lpnav bench walk` or `lpnav bench stand`", args.what);
    lpnav_mujoco::enable_timers();
    let cache = scene::default_cache_dir();
    let t = Instant::now();
    let train = scene::load_training_model(16, &cache).context("training model")?;
    let train_load = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mesh = scene::load_mesh_model(16).context("mesh model")?;
    let mesh_load = t.elapsed().as_secs_f64();
    // Interleaved rounds, median per model: the machine is shared and single
    // runs varied by up to 35% here.
    let mut runs: [Vec<Row>; 2] = [vec![], vec![]];
    for _ in 0..3 {
        runs[0].push(measure("training model (primitive colliders)", train.try_clone().context("copy")?, args.seconds)?);
        runs[1].push(measure("menagerie mesh model", mesh.try_clone().context("copy")?, args.seconds)?);
    }
    let rows = runs.map(|mut r| {
        r.sort_by(|a, b| a.steps_per_s.total_cmp(&b.steps_per_s));
        r.swap_remove(1)
    });
    println!("| model (median of 3 interleaved runs) | mj_step/s | step us | collision us | constraint us | position us |");
    println!("|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {:.0} | {:.1} | {:.1} | {:.1} | {:.1} |",
            r.name, r.steps_per_s, r.timers[0], r.timers[1], r.timers[2], r.timers[3]
        );
    }
    println!("\ntraining / mesh speed: {:.2}x (target >= 1.2x)", rows[0].steps_per_s / rows[1].steps_per_s);
    println!("load: training {:.3} s (cached .mjb), mesh {:.3} s (XML)", train_load, mesh_load);

    // The full env: rays (12 Hz), state, rewards, terminations, metrics,
    // observations for actor and critic, resets after falls.
    let base = scene::load_training_model(16, &cache)?;
    println!("\n| env (1 env, single thread) | policy steps/s | us/step | raw bound steps/s | env / raw |");
    println!("|---|---|---|---|---|");
    let raw_bound = rows[0].steps_per_s / 4.0;
    for (name, family, stiff) in [
        ("flat, soft gains (falls, resets)", LayoutFamily::Flat, false),
        ("open wall, stiff gains (standing)", LayoutFamily::OpenWall, true),
        ("indoor, stiff gains (standing)", LayoutFamily::Indoor, true),
    ] {
        let mut cfg = EnvConfig { family, ..Default::default() };
        if stiff {
            cfg.robot.gains = GainPreset::Uniform { kp: 500.0, kd: 10.0 };
        }
        let mut env = VecEnv::new(&base, &cfg, 1)?;
        let steps = (args.seconds / 0.02) as usize;
        let zero = vec![0.0f32; 29];
        let t = Instant::now();
        for _ in 0..steps {
            env.step(&zero)?;
        }
        let rate = steps as f64 / t.elapsed().as_secs_f64();
        println!("| {name} | {rate:.0} | {:.1} | {raw_bound:.0} | {:.2} |", 1e6 / rate, rate / raw_bound);
    }
    println!("\nraw bound = training-model mj_step/s / decimation 4 (target: env >= 0.9 of it)");
    Ok(())
}
