//! `lpnav bench stand`: issue 13's stage (a) measured on a checkpoint, not
//! read off the training run. The training env of a train config (its mix of
//! layouts, domain randomisation, pushes and commands, at the curriculum
//! level the checkpoint holds) is driven by the checkpoint's deterministic
//! backbone, the action a deploy sends; the learner's own episode lengths
//! come from the stochastic policy that explores.
//!
//! ```text
//! lpnav bench stand --config configs/train/g1_backbone.toml \
//!     --weights results/g1_backbone/checkpoints/ckpt-*.safetensors --out runs/stand
//! ```
//!
//! prints one row per layout family (episodes, mean length, how they ended)
//! and writes `episodes.csv`, `summary.json` and `lengths.png` under `--out`.
use crate::train::TrainFile;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use lpnav_model::{ActorCritic, TensorFile};
use lpnav_proto::layout::LayoutFamily;
use lpnav_proto::messages::EpisodeEnd;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What a stand run is asked to do.
#[derive(Debug, Clone, Serialize)]
pub struct StandOptions {
    /// The training config whose env is measured.
    pub config: PathBuf,
    /// Backbone weights (a weights file or a PPO checkpoint; a checkpoint's
    /// curriculum level is used, a weights file runs at level 0).
    pub weights: PathBuf,
    /// Envs stepped together (one batched inference per step).
    pub envs: usize,
    /// Episodes each env runs (its first ones, however long they last, so
    /// that short episodes are not favoured).
    pub episodes_per_env: usize,
    /// Added to the config's env seed: other layouts and draws than training's.
    pub seed: u64,
    pub out: PathBuf,
}

/// One finished episode, a row of `episodes.csv`.
#[derive(Debug, Clone, Serialize)]
pub struct StandEpisode {
    pub env: usize,
    pub family: String,
    pub length_s: f32,
    pub end: String,
    pub tracking_score: f32,
}

/// One family's tally.
#[derive(Debug, Clone, Serialize)]
pub struct StandRow {
    pub family: String,
    pub episodes: usize,
    pub mean_length_s: f32,
    pub falls: usize,
    pub hard_collisions: usize,
    pub time_outs: usize,
    pub goals_reached: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct StandSummary {
    pub options: StandOptions,
    pub backbone_version: u64,
    pub curriculum_level: usize,
    pub curriculum_v_max_mps: f32,
    pub episode_s: f32,
    pub rows: Vec<StandRow>,
}

/// The family as configs and layout files spell it (`open_wall`).
fn family_name(f: LayoutFamily) -> String {
    serde_json::to_value(f).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_else(|| format!("{f:?}"))
}

fn end_name(e: EpisodeEnd) -> &'static str {
    match e {
        EpisodeEnd::TimeOut => "time_out",
        EpisodeEnd::Fall => "fall",
        EpisodeEnd::HardCollision => "hard_collision",
        EpisodeEnd::GoalReached => "goal_reached",
        EpisodeEnd::Unfinished => "unfinished",
    }
}

/// The curriculum state a checkpoint saved (None: a weights file, or a
/// checkpoint from before curricula were saved).
fn checkpoint_curriculum(path: &Path) -> Result<Option<lpnav_nav::command::VelocityCurriculumState>> {
    let file = TensorFile::read(path).with_context(|| format!("reading {}", path.display()))?;
    file.meta(lpnav_learner::META_CURRICULUM)
        .map(|json| serde_json::from_str(json).with_context(|| format!("the curriculum state in {}: `{json}`", path.display())))
        .transpose()
}

/// Runs the episodes and writes the outputs.
pub fn run_stand(opts: &StandOptions) -> Result<StandSummary> {
    anyhow::ensure!(opts.envs > 0 && opts.episodes_per_env > 0, "--envs and --episodes must be at least 1");
    let mut file = TrainFile::load(&opts.config)?;
    file.env.seed = file.env.seed.wrapping_add(opts.seed);
    lpnav_model::runtime::set_threads(1)?;
    let (backbone, version) = lpnav_deploy::weights::load_backbone(&opts.weights)?;
    let base = lpnav_sim::scene::load_training_model(file.env.obstacle_pool, &lpnav_sim::scene::default_cache_dir())?;
    let mut envs = lpnav_sim::env::VecEnv::new(&base, &file.env, opts.envs)?;
    envs.local_curriculum = false;
    if let Some(state) = checkpoint_curriculum(&opts.weights)? {
        envs.adopt_curriculum(state).map_err(|e| anyhow::anyhow!("the checkpoint's curriculum: {e}"))?;
    }
    let (n, od) = (envs.len(), envs.obs_dim);
    std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let wanted = n * opts.episodes_per_env;
    let progress = ProgressBar::new(wanted as u64).with_style(
        ProgressStyle::with_template("stand {bar:30} {pos}/{len} episodes {elapsed_precise} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let dt = file.env.policy_dt();
    let mut episodes: Vec<StandEpisode> = vec![];
    let mut per_env = vec![0usize; n];
    while episodes.len() < wanted {
        let obs = tch::Tensor::from_slice(&envs.obs).reshape([n as i64, od as i64]);
        let action = tch::no_grad(|| backbone.act_deterministic(&obs));
        envs.step(&lpnav_model::to_f32_vec(&action)?)?;
        for (env, done) in envs.finished.drain(..) {
            if per_env[env] == opts.episodes_per_env {
                continue;
            }
            per_env[env] += 1;
            let s = &done.summary;
            episodes.push(StandEpisode {
                env,
                family: family_name(s.family),
                length_s: s.length_steps as f32 * dt,
                end: end_name(s.end).into(),
                tracking_score: s.tracking_score,
            });
            progress.inc(1);
        }
    }
    progress.finish_and_clear();
    let mut by_family: BTreeMap<String, Vec<&StandEpisode>> = BTreeMap::new();
    for e in &episodes {
        by_family.entry(e.family.clone()).or_default().push(e);
    }
    let rows = by_family
        .into_iter()
        .map(|(family, eps)| {
            let count = |end: &str| eps.iter().filter(|e| e.end == end).count();
            StandRow {
                mean_length_s: eps.iter().map(|e| e.length_s).sum::<f32>() / eps.len() as f32,
                episodes: eps.len(),
                falls: count("fall"),
                hard_collisions: count("hard_collision"),
                time_outs: count("time_out"),
                goals_reached: count("goal_reached"),
                family,
            }
        })
        .collect();
    let summary = StandSummary {
        options: opts.clone(),
        backbone_version: version,
        curriculum_level: envs.curriculum.level(),
        curriculum_v_max_mps: envs.curriculum.v_max(),
        episode_s: file.env.nav.termination.time_limit_s,
        rows,
    };
    let mut csv = csv::Writer::from_path(opts.out.join("episodes.csv"))?;
    for e in &episodes {
        csv.serialize(e)?;
    }
    csv.flush()?;
    std::fs::write(opts.out.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
    plot_lengths(&episodes, summary.episode_s, &opts.out.join("lengths.png"))?;
    Ok(summary)
}

/// Episode lengths per family as a histogram of 2 s bins.
fn plot_lengths(episodes: &[StandEpisode], episode_s: f32, path: &Path) -> Result<()> {
    let bins = (episode_s / 2.0).ceil().max(1.0) as usize;
    let mut chart = lpnav_plot::BarChart::new("episode length, deterministic backbone")
        .y_label("episodes")
        .categories((0..bins).map(|b| format!("{}-{}s", 2 * b, 2 * b + 2)));
    let mut families: Vec<&str> = episodes.iter().map(|e| e.family.as_str()).collect();
    families.sort_unstable();
    families.dedup();
    for family in families {
        let mut counts = vec![0.0; bins];
        for e in episodes.iter().filter(|e| e.family == family) {
            counts[((e.length_s / 2.0) as usize).min(bins - 1)] += 1.0;
        }
        chart = chart.series(family, counts);
    }
    chart.save_png(path, 900, 420).with_context(|| format!("writing {}", path.display()))
}

/// The table a person reads.
pub fn format_summary(s: &StandSummary) -> String {
    let mut out = format!(
        "lpnav bench stand: {} (v{}) on {}, curriculum level {} (v_max {:.2} m/s), deterministic actions, {} envs\n\n",
        s.options.weights.display(),
        s.backbone_version,
        s.options.config.display(),
        s.curriculum_level,
        s.curriculum_v_max_mps,
        s.options.envs
    );
    let length = format!("mean length s (of {:.0})", s.episode_s);
    let header = ["family", "episodes", length.as_str(), "falls", "hard collisions", "time-outs", "goals reached"];
    out.push_str(&crate::bench::markdown_table(
        &header,
        s.rows.iter().map(|r| {
            vec![
                r.family.clone(),
                r.episodes.to_string(),
                format!("{:.1}", r.mean_length_s),
                format!("{} ({:.0}%)", r.falls, 100.0 * r.falls as f32 / r.episodes.max(1) as f32),
                r.hard_collisions.to_string(),
                r.time_outs.to_string(),
                r.goals_reached.to_string(),
            ]
        }),
    ));
    out.push_str(&format!("\nwritten: {}/episodes.csv, summary.json, lengths.png\n", s.options.out.display()));
    out
}
