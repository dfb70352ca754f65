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

fn read_scalars(run_dir: &Path) -> Vec<lpnav_learner::curves::ScalarRow> {
    lpnav_learner::curves::read_rows(&run_dir.join("scalars.csv"))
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
    let (first, last) = (&rows[warmup], &rows[rows.len() - 1]);
    Ok(E2eRow {
        actors,
        envs_per_actor: file.actor.num_envs,
        timed_iterations: rows.len() - 1 - warmup,
        env_steps: last.env_steps - first.env_steps,
        wall_s: last.wall_s - first.wall_s,
        mean_lag: last.mean_policy_lag,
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

/// Core-milliseconds per fresh sample of each part of a training
/// iteration, each timed alone on one thread in this process, and the
/// throughput they allow on `cores` cores however the processes overlap.
#[derive(Debug, Clone)]
pub struct CostRow {
    /// One env step (physics, rays, rewards, observations) per sample.
    pub env_ms: f64,
    /// The actor's batched policy forward, per sample.
    pub inference_ms: f64,
    /// The learner's batch assembly and PPO update (all epochs), per sample.
    pub learner_ms: f64,
    pub cores: usize,
}

impl CostRow {
    /// Samples per second the machine can reach at best:
    /// `cores / (env + inference + learner)` core-ms.
    pub fn limit_samples_per_s(&self) -> f64 {
        self.cores as f64 * 1e3 / (self.env_ms + self.inference_ms + self.learner_ms)
    }
}

/// Times the three parts of an iteration of `config` alone, on one thread:
/// `steps` policy steps of the config's envs, the same number of batched
/// forwards, and PPO updates on batches of the config's size.
pub fn measure_costs(config: &Path, steps: usize) -> Result<CostRow> {
    use lpnav_model::{ActorCritic, BackboneActorCritic};
    let file = TrainFile::load(config)?;
    lpnav_model::runtime::set_threads(1)?;
    lpnav_ppo::enable_flush_to_zero();
    let n = file.actor.num_envs;
    let base = lpnav_sim::scene::load_training_model(file.env.obstacle_pool, &lpnav_sim::scene::default_cache_dir())?;
    let mut envs = lpnav_sim::env::VecEnv::new(&base, &file.env, n)?;
    let net = BackboneActorCritic::new(file.model.clone(), tch::Device::Cpu)?;
    let (od, cd) = (envs.obs_dim, envs.critic_dim);
    let dims = lpnav_model::PolicyDims { obs: od, critic_obs: cd, action: 29 };
    let obs_tensor = |v: &[f32]| tch::Tensor::from_slice(v).reshape([n as i64, od as i64]);
    // Actions for the env timing come from the policy, outside the clock.
    let mut env_s = 0.0;
    let mut inference_s = 0.0;
    let chunk_steps = file.ppo.steps_per_env;
    let mut recorder = lpnav_ppo::ChunkRecorder::new("bench", 0, n, chunk_steps, dims).with_critic_shared_prefix(od)?;
    let mut chunks = vec![];
    let per_update = file.learner.chunks_per_update.max(file.run.actors).max(1);
    let (mut dones, mut timeouts) = (vec![0f32; n], vec![0f32; n]);
    for step in 0..steps.max(chunk_steps * per_update) {
        let (obs, critic) = (envs.obs.clone(), envs.critic_obs.clone());
        let t = Instant::now();
        let act = net.act_policy(&obs_tensor(&obs));
        let actions = lpnav_model::to_f32_vec(&act.action)?;
        inference_s += t.elapsed().as_secs_f64();
        let t = Instant::now();
        envs.step(&actions)?;
        env_s += t.elapsed().as_secs_f64();
        let mut timeout_critic = vec![];
        for i in 0..n {
            dones[i] = envs.dones[i] as u8 as f32;
            timeouts[i] = envs.timeouts[i] as u8 as f32;
            if envs.timeouts[i] {
                timeout_critic.extend_from_slice(&envs.envs[i].terminal_critic_obs);
            }
        }
        let outcome = lpnav_ppo::StepOutcome { rewards: &envs.rewards, dones: &dones, timeouts: &timeouts, timeout_critic_obs: &timeout_critic };
        recorder.record(&obs, &critic, &act, &outcome)?;
        if (step + 1) % chunk_steps == 0 {
            let done = std::mem::replace(
                &mut recorder,
                lpnav_ppo::ChunkRecorder::new("bench", 0, n, chunk_steps, dims).with_critic_shared_prefix(od)?,
            );
            chunks.push(done.finish(&lpnav_model::to_f32_vec(&net.action_std())?, &envs.critic_obs)?);
        }
    }
    let stepped = steps.max(chunk_steps * per_update) as f64 * n as f64;
    let mut ppo = lpnav_ppo::Ppo::new(net, lpnav_ppo::PpoConfig { update_normalizers: false, ..file.ppo.clone() })?;
    let mut batch_chunks: Vec<_> = chunks.iter().take(per_update).cloned().collect();
    let samples = (batch_chunks.len() * n * chunk_steps) as f64;
    // The learner's iteration as `run_learner` runs it: chunks `policy_lag`
    // versions old (an on-policy batch skips the update-start forward
    // pass), the update, then the normaliser fold.
    let mut learner_iteration = |ppo: &mut lpnav_ppo::Ppo<BackboneActorCritic>| -> Result<()> {
        for c in &mut batch_chunks {
            c.policy_version = ppo.version().saturating_sub(file.actor.policy_lag);
        }
        let batch = ppo.prepare_batch(&batch_chunks)?;
        ppo.update(&batch);
        if file.ppo.update_normalizers {
            ppo.fold_into_normalizers(&batch.obs, &batch.critic_obs)?;
        }
        Ok(())
    };
    // One untimed update warms libtorch's allocator and kernels.
    learner_iteration(&mut ppo)?;
    let updates = 2;
    let t = Instant::now();
    for _ in 0..updates {
        learner_iteration(&mut ppo)?;
    }
    let learner_s = t.elapsed().as_secs_f64() / updates as f64;
    Ok(CostRow {
        env_ms: env_s * 1e3 / stepped,
        inference_ms: inference_s * 1e3 / stepped,
        learner_ms: learner_s * 1e3 / samples,
        cores: std::thread::available_parallelism().map(|c| c.get()).unwrap_or(1),
    })
}

/// The cost table, and each end-to-end row against the limit.
pub fn format_costs(costs: &CostRow, rows: &[E2eRow]) -> String {
    let mut s = String::from("| part (timed alone, 1 thread) | core-ms per sample |\n|---|---|\n");
    for (name, ms) in [
        ("env stepping", costs.env_ms),
        ("actor inference", costs.inference_ms),
        ("learner (batch + PPO update, all epochs)", costs.learner_ms),
        ("sum", costs.env_ms + costs.inference_ms + costs.learner_ms),
    ] {
        s.push_str(&format!("| {name} | {ms:.3} |\n"));
    }
    s.push_str(&format!(
        "\nlimit = {} cores / sum = {:.0} samples/s; learner / env = {:.2}\n\n| actor processes | env-steps/s | e2e / limit |\n|---|---|---|\n",
        costs.cores,
        costs.limit_samples_per_s(),
        costs.learner_ms / costs.env_ms
    ));
    for r in rows {
        s.push_str(&format!("| {} | {:.0} | {:.2} |\n", r.actors, r.env_steps_per_s(), r.env_steps_per_s() / costs.limit_samples_per_s()));
    }
    s
}
