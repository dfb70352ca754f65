//! The one-command evaluation: per seed, collect teacher demonstrations for
//! every label control the conditions need, distil the DR and Odom
//! planners, evaluate R1, T1, the teacher references and every planner
//! condition on the same episodes, save the records (`episodes.jsonl`), the
//! resolved config and the planner weights, then write the report (Tables
//! II and III, CSV, figures).
//!
//! Output directory:
//! - `config.toml`: the resolved config;
//! - `episodes.jsonl`: one [`EpisodeRecord`] per line, appended as
//!   conditions finish (a crashed run keeps what it had);
//! - `planners/seed_<s>/<policy>-<variant>.safetensors`: distilled weights;
//! - `tables.md`, `episodes.csv`, `summary.json`, PNGs: the report crate's;
//! - `pipeline.md`: timings, demo and distillation statistics, quick shares.
use crate::config::{BodyKind, PipelineConfig};
use crate::episodes::{episode_set, EpisodeSetup, ScenarioSpec, Stream};
use crate::error::EvalError;
use crate::fleet::{NavFleet, ProxyFleet};
use crate::rollout::{collect_demos, evaluate_condition, obs_variant, planner_mode, DemoOptions, RolloutConfig, Student};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use lpnav_distill::{DistillConfig, Distiller};
use lpnav_model::{PlannerConfig, PlannerGru, PlannerVariant};
use lpnav_nav::metrics::EpisodeResult;
use lpnav_nav::planner_obs::ObsVariant;
use lpnav_report::{Condition, EpisodeRecord, LabelControl, ReportOptions, ReportOutput, Task, Variant};
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What a pipeline run produced.
#[derive(Debug, Clone)]
pub struct PipelineOutcome {
    pub out_dir: PathBuf,
    /// Every evaluated episode.
    pub records: Vec<EpisodeRecord>,
    /// The report (None only when `write_report` was off).
    pub report: Option<ReportOutput>,
    /// Wall time of the whole run, s.
    pub wall_s: f64,
    /// `pipeline.md`: timings, demo and BC statistics, quick shares.
    pub summary_markdown: String,
}

/// One planner the conditions need: which variant, trained on which demos.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct PlannerJob {
    variant: PlannerVariant,
    /// Table III variant whose demos it learns from (Full, WaypointOnly,
    /// KeyGoalOnly, NoTeacherForcing); NoSafetyFilter reuses Full.
    trained_as: Variant,
}

/// The demo collections a config needs, each with the planners trained on it.
fn planner_jobs(cfg: &PipelineConfig) -> Vec<(LabelControl, bool, Vec<PlannerJob>)> {
    let both = |v: Variant| {
        vec![
            PlannerJob { variant: PlannerVariant::DeadReckoning, trained_as: v },
            PlannerJob { variant: PlannerVariant::Odometry, trained_as: v },
        ]
    };
    let mut jobs = vec![(LabelControl::Dynamic, true, both(Variant::Full))];
    if cfg.ablations && cfg.tasks.contains(&Task::OpenWall) {
        jobs.push((LabelControl::WaypointOnly, true, both(Variant::WaypointOnly)));
        jobs.push((LabelControl::KeyGoalOnly, true, both(Variant::KeyGoalOnly)));
        // The paper's Table III has no Odom no-teacher-forcing row.
        jobs.push((
            LabelControl::Dynamic,
            false,
            vec![PlannerJob { variant: PlannerVariant::DeadReckoning, trained_as: Variant::NoTeacherForcing }],
        ));
    }
    jobs
}

/// Planner conditions a trained planner is evaluated under, per task.
fn planner_conditions(job: PlannerJob, task: Task, ablations: bool) -> Vec<Condition> {
    let mode = planner_mode(job.variant);
    let mut out = Vec::new();
    match job.trained_as {
        Variant::Full => {
            out.push(Condition::Planner { mode, variant: Variant::Full });
            if ablations && task == Task::OpenWall {
                out.push(Condition::Planner { mode, variant: Variant::NoSafetyFilter });
            }
        }
        v if ablations && task == Task::OpenWall => out.push(Condition::Planner { mode, variant: v }),
        _ => {}
    }
    out
}

/// The teacher-driven conditions of a task: R1, T1 and (open wall with
/// ablations) the PP references of Table III's PP-NoPP gap.
fn reference_conditions(task: Task, ablations: bool) -> Vec<Condition> {
    let mut out = vec![Condition::R1, Condition::T1];
    if ablations && task == Task::OpenWall {
        out.push(Condition::Teacher { control: LabelControl::WaypointOnly, safety_filter: true });
        out.push(Condition::Teacher { control: LabelControl::KeyGoalOnly, safety_filter: true });
        out.push(Condition::Teacher { control: LabelControl::Dynamic, safety_filter: false });
    }
    out
}

fn variant_key(v: Variant) -> &'static str {
    match v {
        Variant::Full => "full",
        Variant::WaypointOnly => "waypoint_only",
        Variant::KeyGoalOnly => "key_goal_only",
        Variant::NoTeacherForcing => "no_teacher_forcing",
        Variant::NoSafetyFilter => "no_safety_filter",
    }
}

fn control_key(c: LabelControl) -> &'static str {
    match c {
        LabelControl::Dynamic => "dynamic",
        LabelControl::WaypointOnly => "waypoint_only",
        LabelControl::KeyGoalOnly => "key_goal_only",
    }
}

/// Quick shares of a result set (for the run log, not the tables).
fn quick(results: &[EpisodeResult]) -> String {
    let n = results.len().max(1) as f32;
    let share = |f: &dyn Fn(&EpisodeResult) -> bool| 100.0 * results.iter().filter(|r| f(r)).count() as f32 / n;
    format!(
        "success {:5.1}%  reached {:5.1}%  any brush {:5.1}%  contact {:5.1}%  hard {:4.1}%",
        share(&|r| r.success()),
        share(&|r| r.reached),
        share(&|r| r.any_brush),
        share(&|r| r.contact_brush),
        share(&|r| r.hard_collision)
    )
}

fn bar_style(template: &str) -> ProgressStyle {
    ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar())
}

/// The rollout settings of a config.
pub fn rollout_config(cfg: &PipelineConfig) -> RolloutConfig {
    RolloutConfig {
        metrics: cfg.nav.metrics.clone(),
        goal_radius_m: cfg.nav.termination.goal_radius_m,
        time_limit_s: cfg.time_limit_s,
        path_every_steps: cfg.path_every_steps,
        teacher: cfg.teacher.clone(),
    }
}

/// Demo options of a config for one label control (actor id and variants
/// still to set).
pub fn demo_options(cfg: &PipelineConfig, control: LabelControl, teacher_forcing: bool) -> DemoOptions {
    DemoOptions {
        control,
        teacher_forcing,
        chunk_steps: cfg.demo.chunk_steps,
        actor_id: String::new(),
        variants: Vec::new(),
        // Both variants share the head's bound.
        label_clip_rad: PlannerConfig::new(PlannerVariant::Odometry).dpsi_max as f32,
        command_noise_rad: cfg.demo.command_noise_rad,
        command_noise_time_s: cfg.demo.command_noise_time_s,
    }
}

/// The config's bodies (the proxy; the G1 fleet is not built here yet).
pub fn build_fleet(cfg: &PipelineConfig) -> Result<Box<dyn NavFleet>, EvalError> {
    match cfg.body {
        BodyKind::Proxy => Ok(Box::new(ProxyFleet::new(cfg.envs, &cfg.nav, &cfg.gait, cfg.policy_dt_s)?)),
        BodyKind::G1 => Err(EvalError::Unsupported(
            "g1",
            "the G1 fleet (sim::VecEnv + frozen backbone behind NavFleet) is not wired in yet; use --body proxy",
        )),
    }
}

/// Runs the whole pipeline on the config's body.
pub fn run(cfg: &PipelineConfig, out_dir: &Path, progress: &MultiProgress) -> Result<PipelineOutcome, EvalError> {
    cfg.validate()?;
    let mut fleet = build_fleet(cfg)?;
    run_with_fleet(cfg, fleet.as_mut(), out_dir, progress, true)
}

/// The pipeline on any fleet (a G1 fleet plugs in here). `write_report`
/// off skips the report crate (records and planners are still written).
pub fn run_with_fleet(
    cfg: &PipelineConfig,
    fleet: &mut dyn NavFleet,
    out_dir: &Path,
    progress: &MultiProgress,
    write_report: bool,
) -> Result<PipelineOutcome, EvalError> {
    let started = Instant::now();
    cfg.validate()?;
    std::fs::create_dir_all(out_dir).map_err(EvalError::write(out_dir))?;
    let config_path = out_dir.join("config.toml");
    std::fs::write(&config_path, cfg.to_toml()?).map_err(EvalError::write(&config_path))?;
    let jsonl_path = out_dir.join("episodes.jsonl");
    // pipeline.md grows as the run goes (a long background run can be
    // watched, and a killed one keeps its log); the end rewrites it whole.
    let summary_path = out_dir.join("pipeline.md");
    let jsonl_file = std::fs::File::create(&jsonl_path).map_err(EvalError::write(&jsonl_path))?;
    let mut jsonl = std::io::BufWriter::new(jsonl_file);

    let rollout = rollout_config(cfg);
    let spec = ScenarioSpec { layouts: &cfg.layouts, teacher: &cfg.teacher, speed_range_mps: cfg.speed_range_mps };
    let jobs = planner_jobs(cfg);

    // The overall bar counts scored episodes.
    let per_task: Vec<(Task, usize)> = cfg
        .tasks
        .iter()
        .map(|&task| {
            let refs = reference_conditions(task, cfg.ablations).len();
            let planners: usize = jobs.iter().flat_map(|(_, _, js)| js).map(|&j| planner_conditions(j, task, cfg.ablations).len()).sum();
            (task, refs + planners)
        })
        .collect();
    let total: u64 =
        per_task.iter().map(|(_, c)| *c as u64).sum::<u64>() * u64::from(cfg.episodes_per_seed) * cfg.seeds.len() as u64;
    let overall = progress.add(ProgressBar::new(total));
    overall.set_style(bar_style("{prefix:>8} [{elapsed_precise}] {wide_bar} {pos}/{len} episodes ({eta}) {msg}"));
    overall.set_prefix("eval");

    let mut log = String::new();
    let _ = writeln!(
        log,
        "# lpnav eval pipeline\n\nbody `{}`, tasks {:?}, seeds {:?}, {} episodes per task/condition/seed, {} envs, \
         demos {} episodes per task and label control, distill {} steps ({} windows of {}+{} steps), DAgger rounds {}\n",
        fleet.body(),
        cfg.tasks.iter().map(|t| t.key()).collect::<Vec<_>>(),
        cfg.seeds,
        cfg.episodes_per_seed,
        fleet.len(),
        cfg.demo.episodes_per_task,
        cfg.distill.train_steps,
        cfg.distill.windows_per_batch,
        cfg.distill.burn_in,
        cfg.distill.window,
        cfg.demo.dagger_rounds
    );
    let mut records: Vec<EpisodeRecord> = Vec::new();
    let mut timings: Vec<(String, f64)> = Vec::new();
    let planner_dir = out_dir.join("planners");

    for &seed in &cfg.seeds {
        let _ = writeln!(log, "## seed {seed}\n");
        overall.set_message(format!("seed {seed}: episode sets"));
        let eval_sets: Vec<(Task, Vec<EpisodeSetup>)> = cfg
            .tasks
            .iter()
            .map(|&task| Ok((task, episode_set(&spec, task, seed, Stream::Eval, 0, cfg.episodes_per_seed)?)))
            .collect::<Result<_, EvalError>>()?;
        let demo_sets: Vec<(Task, Vec<EpisodeSetup>)> = cfg
            .tasks
            .iter()
            .map(|&task| Ok((task, episode_set(&spec, task, seed, Stream::Demo, 0, cfg.demo.episodes_per_task)?)))
            .collect::<Result<_, EvalError>>()?;

        // References first: they need no planner.
        let t = Instant::now();
        for (task, setups) in &eval_sets {
            for cond in reference_conditions(*task, cfg.ablations) {
                overall.set_message(format!("seed {seed}: {} on {}", cond.display(), task.display()));
                let recs = evaluate_condition(fleet, cond, setups, None, &rollout, Some(&overall))?;
                let results: Vec<EpisodeResult> = recs.iter().map(|r| r.result).collect();
                let _ = writeln!(log, "- {:<12} {:<36} {}", task.key(), cond.display(), quick(&results));
                append_records(&mut jsonl, &jsonl_path, &recs)?;
                records.extend(recs);
                save_log(&summary_path, &log)?;
            }
        }
        timings.push((format!("seed {seed}: reference conditions"), t.elapsed().as_secs_f64()));

        for (control, forcing, planners) in &jobs {
            let what = format!("{} demos{}", control_key(*control), if *forcing { "" } else { " (no teacher forcing)" });
            // Distillers of this collection, fed from the same rollout.
            let mut distillers: Vec<(PlannerJob, Distiller)> = Vec::new();
            for (k, &job) in planners.iter().enumerate() {
                let dcfg = DistillConfig { seed: cfg.distill.seed.wrapping_add(seed.wrapping_mul(1000)).wrapping_add(k as u64), ..cfg.distill.clone() };
                let pcfg = PlannerConfig { obs_layout: obs_variant(job.variant).fingerprint(), ..PlannerConfig::new(job.variant) };
                let d = Distiller::with_planner_config(pcfg, &dcfg)
                    .map_err(|source| EvalError::Distill { what: format!("{what}: building the planner"), source })?;
                distillers.push((job, d));
            }
            let variants: Vec<ObsVariant> = planners.iter().map(|j| obs_variant(j.variant)).collect();

            let t = Instant::now();
            // All tasks in one rollout: the envs that run out of episodes
            // idle (padding in the chunks) only once, at the very end.
            let all: Vec<EpisodeSetup> = demo_sets.iter().flat_map(|(_, s)| s.iter().cloned()).collect();
            let demo_bar = progress.add(ProgressBar::new(all.len() as u64));
            demo_bar.set_style(bar_style("{prefix:>8} {wide_bar} {pos}/{len} demo episodes {msg}"));
            demo_bar.set_prefix("demos");
            demo_bar.set_message(format!("seed {seed}: {what}"));
            let opts = DemoOptions {
                actor_id: format!("eval-{}-seed{seed}-{}", fleet.body(), what.replace(' ', "_")),
                variants: variants.clone(),
                ..demo_options(cfg, *control, *forcing)
            };
            let stats = feed(fleet, &all, &opts, None, &rollout, &mut distillers, Some(&demo_bar), &what)?;
            log_demo_stats(&mut log, &what, &all, &stats);
            save_log(&summary_path, &log)?;
            demo_bar.finish_and_clear();
            timings.push((format!("seed {seed}: {what} collection"), t.elapsed().as_secs_f64()));

            for (job, distiller) in &mut distillers {
                let name = format!("{} {}", lpnav_distill::policy_name(job.variant), variant_key(job.trained_as));
                let t = Instant::now();
                train(distiller, cfg.distill.train_steps, progress, &format!("seed {seed}: {name}"), &mut log)?;
                save_log(&summary_path, &log)?;
                for round in 0..cfg.demo.dagger_rounds {
                    let first = cfg.demo.episodes_per_task + round * cfg.demo.dagger_episodes_per_task;
                    let mut all = Vec::new();
                    for &task in &cfg.tasks {
                        all.extend(episode_set(&spec, task, seed, Stream::Demo, first, cfg.demo.dagger_episodes_per_task)?);
                    }
                    let student_net = clone_planner(distiller.planner(), job.variant)?;
                    let student = Student { planner: &student_net, drive_prob: cfg.demo.dagger_drive_prob, version: distiller.version() };
                    let opts = DemoOptions {
                        actor_id: format!("eval-dagger{round}-seed{seed}-{name}").replace(' ', "_"),
                        variants: vec![obs_variant(job.variant)],
                        ..demo_options(cfg, *control, *forcing)
                    };
                    let stats = feed_one(fleet, &all, &opts, Some(student), &rollout, distiller, &name)?;
                    log_demo_stats(&mut log, &format!("DAgger round {round} for {name}"), &all, &stats);
                    train(distiller, cfg.demo.dagger_train_steps, progress, &format!("seed {seed}: {name} DAgger {round}"), &mut log)?;
                }
                timings.push((format!("seed {seed}: distil {name}"), t.elapsed().as_secs_f64()));

                let dir = planner_dir.join(format!("seed_{seed}"));
                std::fs::create_dir_all(&dir).map_err(EvalError::write(&dir))?;
                let path = dir.join(format!("{}-{}.safetensors", distiller.policy(), variant_key(job.trained_as)));
                distiller
                    .save_weights(&path)
                    .map_err(|source| EvalError::Distill { what: format!("saving {}", path.display()), source })?;
                // Evaluate from the saved file: exactly what a deployment loads.
                let planner = load_planner(&path, job.variant)?;
                let t = Instant::now();
                for (task, setups) in &eval_sets {
                    for cond in planner_conditions(*job, *task, cfg.ablations) {
                        overall.set_message(format!("seed {seed}: {} on {}", cond.display(), task.display()));
                        let recs = evaluate_condition(fleet, cond, setups, Some(&planner), &rollout, Some(&overall))?;
                        let results: Vec<EpisodeResult> = recs.iter().map(|r| r.result).collect();
                        let _ = writeln!(log, "- {:<12} {:<36} {}", task.key(), cond.display(), quick(&results));
                        append_records(&mut jsonl, &jsonl_path, &recs)?;
                        records.extend(recs);
                save_log(&summary_path, &log)?;
                    }
                }
                timings.push((format!("seed {seed}: evaluate {name}"), t.elapsed().as_secs_f64()));
            }
        }
        let _ = writeln!(log);
    }
    jsonl.flush().map_err(EvalError::write(&jsonl_path))?;
    overall.finish_with_message("done");

    let report = if write_report {
        overall.set_message("writing the report");
        let opts = ReportOptions { budget_quantile: cfg.nav.metrics.on_time_quantile, ..ReportOptions::default() };
        Some(lpnav_report::write_reports(&records, out_dir, &opts)?)
    } else {
        None
    };
    let wall_s = started.elapsed().as_secs_f64();
    let _ = writeln!(log, "## timings\n");
    for (what, s) in &timings {
        let _ = writeln!(log, "- {what}: {s:.1} s");
    }
    let _ = writeln!(log, "- total: {wall_s:.1} s ({:.1} min)\n", wall_s / 60.0);
    if let Some(r) = &report {
        let _ = writeln!(log, "{}\n{}\n{}", r.table2_markdown, r.calibration_markdown, r.table3_markdown);
    }
    std::fs::write(&summary_path, &log).map_err(EvalError::write(&summary_path))?;
    Ok(PipelineOutcome { out_dir: out_dir.to_path_buf(), records, report, wall_s, summary_markdown: log })
}

/// One log line per task of a demo collection (results are in `setups` order).
fn log_demo_stats(log: &mut String, what: &str, setups: &[EpisodeSetup], stats: &crate::rollout::DemoStats) {
    let mut tasks: Vec<Task> = setups.iter().map(|s| s.task).collect();
    tasks.dedup();
    for task in tasks {
        let results: Vec<EpisodeResult> =
            setups.iter().zip(&stats.results).filter(|(s, _)| s.task == task).map(|(_, r)| *r).collect();
        let _ = writeln!(log, "- {:<12} {what}: {} episodes, rollouts {}", task.key(), results.len(), quick(&results));
    }
    let _ = writeln!(
        log,
        "- {what}: {} labelled steps in {} chunks per variant, {} episodes driven by the student",
        stats.labelled_steps, stats.chunks, stats.student_episodes
    );
}

fn save_log(path: &Path, log: &str) -> Result<(), EvalError> {
    std::fs::write(path, log).map_err(EvalError::write(path))
}

fn append_records(out: &mut impl std::io::Write, path: &Path, recs: &[EpisodeRecord]) -> Result<(), EvalError> {
    for r in recs {
        lpnav_report::jsonl::write_record_line(out, r, path)?;
    }
    out.flush().map_err(EvalError::write(path))
}

/// Collects demos on `setups` and adds every chunk to the distillers of its variant.
#[allow(clippy::too_many_arguments)]
fn feed(
    fleet: &mut dyn NavFleet,
    setups: &[EpisodeSetup],
    opts: &DemoOptions,
    student: Option<Student>,
    rollout: &RolloutConfig,
    distillers: &mut [(PlannerJob, Distiller)],
    bar: Option<&ProgressBar>,
    what: &str,
) -> Result<crate::rollout::DemoStats, EvalError> {
    let sender = opts.actor_id.clone();
    let mut sink = |variant: ObsVariant, chunk: lpnav_proto::messages::DemoChunk| -> Result<(), EvalError> {
        for (job, d) in distillers.iter_mut() {
            if obs_variant(job.variant) == variant {
                d.add_demo(&sender, &chunk).map_err(|source| EvalError::Distill { what: format!("{what}: adding a chunk"), source })?;
            }
        }
        Ok(())
    };
    collect_demos(fleet, setups, opts, student, rollout, &mut sink, bar)
}

fn feed_one(
    fleet: &mut dyn NavFleet,
    setups: &[EpisodeSetup],
    opts: &DemoOptions,
    student: Option<Student>,
    rollout: &RolloutConfig,
    distiller: &mut Distiller,
    what: &str,
) -> Result<crate::rollout::DemoStats, EvalError> {
    let sender = opts.actor_id.clone();
    let mut sink = |_: ObsVariant, chunk: lpnav_proto::messages::DemoChunk| -> Result<(), EvalError> {
        distiller.add_demo(&sender, &chunk).map_err(|source| EvalError::Distill { what: format!("{what}: adding a DAgger chunk"), source })?;
        Ok(())
    };
    collect_demos(fleet, setups, opts, student, rollout, &mut sink, None)
}

fn train(distiller: &mut Distiller, steps: u64, progress: &MultiProgress, what: &str, log: &mut String) -> Result<(), EvalError> {
    if steps == 0 {
        return Ok(());
    }
    let bar = progress.add(ProgressBar::new(steps));
    bar.set_style(bar_style("{prefix:>8} {wide_bar} {pos}/{len} BC steps ({eta}) {msg}"));
    bar.set_prefix("distill");
    let summary = distiller
        .train(steps, Some(&bar))
        .map_err(|source| EvalError::Distill { what: what.to_string(), source })?;
    bar.finish_and_clear();
    let last = summary.last.as_ref();
    let _ = writeln!(
        log,
        "- {what}: {} BC steps in {:.1} s ({:.0} samples/s), loss {:.4} -> {:.4}, dpsi rmse {:.3} rad{}, replay {} steps",
        summary.steps,
        summary.wall_s,
        summary.samples_per_s(),
        summary.first_loss,
        summary.last_loss,
        last.map_or(f64::NAN, |s| s.dpsi_rmse),
        last.and_then(|s| s.vx_rmse).map(|v| format!(", vx rmse {v:.3} m/s")).unwrap_or_default(),
        distiller.replay().len()
    );
    Ok(())
}

/// A planner with the layout fingerprint of its variant, loaded from a
/// weights file written by the distiller.
pub fn load_planner(path: &Path, variant: PlannerVariant) -> Result<PlannerGru, EvalError> {
    use lpnav_model::NamedState;
    let cfg = PlannerConfig { obs_layout: obs_variant(variant).fingerprint(), ..PlannerConfig::new(variant) };
    let mut planner = PlannerGru::new(cfg, tch::Device::Cpu)?;
    planner.load_safetensors(path)?;
    Ok(planner)
}

/// An independent copy of a planner (the DAgger student is frozen while
/// the distiller keeps training).
fn clone_planner(src: &PlannerGru, variant: PlannerVariant) -> Result<PlannerGru, EvalError> {
    use lpnav_model::NamedState;
    let mut copy = PlannerGru::new(src.config().clone(), tch::Device::Cpu)?;
    debug_assert_eq!(src.config().variant, variant);
    copy.load_state_dict(&src.state_dict()?)?;
    Ok(copy)
}
