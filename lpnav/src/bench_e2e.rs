//! `lpnav bench e2e`: end-to-end training throughput of 1 vs 2 actor
//! processes. Each row is a real `lpnav train` (learner + K actor processes
//! on loopback Zenoh, the same binary and config users run), timed from the
//! learner's own `scalars.csv` over the iterations after a warm-up, so
//! process start, MuJoCo load and the first weights exchange are left out.
use crate::train::TrainFile;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// What one `lpnav train` run measured.
#[derive(Debug, Clone)]
pub struct E2eRow {
    pub actors: usize,
    pub envs_per_actor: usize,
    pub timed_iterations: usize,
    pub env_steps: f64,
    pub wall_s: f64,
    pub mean_lag: f64,
}

impl E2eRow {
    pub fn env_steps_per_s(&self) -> f64 {
        self.env_steps / self.wall_s.max(1e-9)
    }
}

fn read_scalars(run_dir: &Path) -> Vec<[f64; lpnav_learner::curves::N_COLUMNS]> {
    lpnav_learner::curves::read_rows(&run_dir.join("scalars.csv"))
}

fn column(name: &str) -> Result<usize> {
    lpnav_learner::curves::COLUMNS.iter().position(|c| *c == name).with_context(|| format!("scalars.csv has no `{name}` column"))
}

/// Runs `lpnav train` with `actors` actor processes for `iterations` and
/// times the iterations after `warmup`.
pub fn run_row(config: &Path, scratch: &Path, actors: usize, iterations: u64, warmup: usize) -> Result<E2eRow> {
    let mut file = TrainFile::load(config)?;
    let name = format!("e2e-{actors}-actors");
    file.run.name = name.clone();
    file.run.runs_dir = scratch.to_path_buf();
    file.run.actors = actors;
    file.learner.iterations = iterations;
    file.learner.progress = false;
    let cfg_path = scratch.join(format!("{name}.toml"));
    std::fs::write(&cfg_path, file.to_toml()?).with_context(|| format!("writing {}", cfg_path.display()))?;
    let run_dir: PathBuf = scratch.join(&name);
    let exe = std::env::current_exe().context("locating the lpnav binary")?;
    let log_path = scratch.join(format!("{name}.log"));
    let log = std::fs::File::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
    let mut child = Command::new(exe)
        .args(["train", "--config"])
        .arg(&cfg_path)
        .stdout(Stdio::from(log.try_clone()?))
        .stderr(Stdio::from(log))
        .spawn()
        .context("starting lpnav train")?;
    let bar = ProgressBar::new(iterations);
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg} iter {pos}/{len} {elapsed_precise}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    bar.set_message(format!("{actors} actor(s) x {} envs", file.actor.num_envs));
    let started = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait()? {
            break s;
        }
        bar.set_position(read_scalars(&run_dir).len() as u64);
        std::thread::sleep(Duration::from_millis(250));
    };
    bar.finish_and_clear();
    anyhow::ensure!(
        status.success(),
        "lpnav train with {actors} actors failed ({status}) after {:.0} s; its output is in {}",
        started.elapsed().as_secs_f64(),
        log_path.display()
    );
    let rows = read_scalars(&run_dir);
    anyhow::ensure!(
        rows.len() > warmup + 1,
        "only {} iterations were logged (warm-up {warmup}); see {}",
        rows.len(),
        log_path.display()
    );
    let (steps, wall, lag) = (column("env_steps")?, column("wall_s")?, column("mean_policy_lag")?);
    let (first, last) = (&rows[warmup], &rows[rows.len() - 1]);
    Ok(E2eRow {
        actors,
        envs_per_actor: file.actor.num_envs,
        timed_iterations: rows.len() - 1 - warmup,
        env_steps: last[steps] - first[steps],
        wall_s: last[wall] - first[wall],
        mean_lag: last[lag],
    })
}

pub fn format_table(rows: &[E2eRow]) -> String {
    let base = rows.first().map(E2eRow::env_steps_per_s).unwrap_or(f64::NAN);
    let mut s = String::from(
        "| actor processes | envs each | timed iterations | env steps | wall s | env-steps/s | vs 1 actor | mean policy lag |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {:.0} | {:.1} | {:.0} | {:.2}x | {:.2} |\n",
            r.actors,
            r.envs_per_actor,
            r.timed_iterations,
            r.env_steps,
            r.wall_s,
            r.env_steps_per_s(),
            r.env_steps_per_s() / base,
            r.mean_lag
        ));
    }
    s
}
