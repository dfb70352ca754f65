//! The evaluator on the proxy body with the real teacher, libtorch planner,
//! distiller and report crate (no mocks).
#![allow(clippy::result_large_err)]
use indicatif::{MultiProgress, ProgressDrawTarget};
use lpnav_distill::{DistillConfig, Distiller};
use lpnav_eval::episodes::{episode_set, EpisodeSetup, ScenarioSpec, Stream};
use lpnav_eval::pipeline::rollout_config;
use lpnav_eval::rollout::obs_variant;
use lpnav_eval::{collect_demos, evaluate_condition, DemoOptions, EvalError, PipelineConfig, ProxyFleet};
use lpnav_model::{PlannerConfig, PlannerGru, PlannerVariant};
use lpnav_nav::angles::world_to_body;
use lpnav_nav::planner_obs::{goal_features, ObsVariant};
use lpnav_proto::messages::DemoChunk;
use lpnav_report::{Condition, PlannerMode, Task, Variant};
use std::path::Path;

fn config() -> PipelineConfig {
    PipelineConfig::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/eval/proxy.toml")).unwrap()
}

fn setups(cfg: &PipelineConfig, task: Task, stream: Stream, n: u32) -> Vec<EpisodeSetup> {
    let spec = ScenarioSpec { layouts: &cfg.layouts, teacher: &cfg.teacher, speed_range_mps: cfg.speed_range_mps };
    episode_set(&spec, task, 0, stream, 0, n).unwrap()
}

fn fleet(cfg: &PipelineConfig, n: usize) -> ProxyFleet {
    ProxyFleet::new(n, &cfg.nav, &cfg.gait, cfg.policy_dt_s).unwrap()
}

#[test]
fn planner_obs_layout_matches_the_simulator_and_the_model() {
    for (variant, sim) in [
        (PlannerVariant::DeadReckoning, lpnav_sim::obs::PlannerVariant::DeadReckoning),
        (PlannerVariant::Odometry, lpnav_sim::obs::PlannerVariant::Odometry),
    ] {
        let ours = obs_variant(variant);
        let layout = lpnav_sim::obs::planner(sim);
        assert_eq!(ours.fingerprint(), layout.fingerprint(), "term order and sizes");
        assert_eq!(ours.obs_dim(), layout.dim());
        assert_eq!(ours.obs_dim(), PlannerConfig::new(variant).obs_dim(), "the network's input width");
        let names: Vec<&str> = layout.terms.iter().map(|t| t.name).collect();
        assert_eq!(names, ours.terms().iter().map(|t| t.0).collect::<Vec<_>>());
    }
    assert_eq!(lpnav_sim::obs::DR_JOINTS.len(), lpnav_nav::proxy::GAIT_JOINTS);
}

#[test]
fn r1_brushes_at_the_open_wall_while_t1_gets_through() {
    let cfg = config();
    let set = setups(&cfg, Task::OpenWall, Stream::Eval, 12);
    let mut f = fleet(&cfg, 6);
    let rc = rollout_config(&cfg);
    let r1 = evaluate_condition(&mut f, Condition::R1, &set, None, &rc, None).unwrap();
    let t1 = evaluate_condition(&mut f, Condition::T1, &set, None, &rc, None).unwrap();
    assert_eq!((r1.len(), t1.len()), (12, 12));
    let count = |recs: &[lpnav_report::EpisodeRecord], f: &dyn Fn(&lpnav_nav::metrics::EpisodeResult) -> bool| {
        recs.iter().filter(|r| f(&r.result)).count()
    };
    // The wall always blocks the direct line: R1 presses against the safety envelope.
    assert!(count(&r1, &|r| r.any_brush || r.hard_collision) >= 11, "R1 {:?}", r1.iter().map(|r| r.result).collect::<Vec<_>>());
    assert!(count(&r1, &|r| r.success()) <= 1);
    assert!(count(&t1, &|r| r.success()) >= 10, "T1 {:?}", t1.iter().map(|r| r.result).collect::<Vec<_>>());
    assert!(count(&t1, &|r| r.any_brush) <= 3);
    // Records carry what the report needs.
    for r in t1.iter().filter(|r| r.result.success()) {
        assert_eq!(r.body, "proxy");
        assert!(r.path.len() > 10, "decimated path kept");
        let end = *r.path.last().unwrap();
        assert!(lpnav_nav::angles::distance(end, r.layout.goal) < cfg.nav.termination.goal_radius_m + 1e-3);
        assert!(r.result.t0_s > 0.0 && r.result.d_eff_m > 0.0);
    }
}

#[test]
fn the_same_episode_index_is_the_same_scene_for_every_condition() {
    let cfg = config();
    let a = setups(&cfg, Task::Indoor, Stream::Eval, 6);
    let b = setups(&cfg, Task::Indoor, Stream::Eval, 6);
    assert_eq!(a, b, "episode sets are a function of task, seed, stream and index");
    let demo = setups(&cfg, Task::Indoor, Stream::Demo, 6);
    assert!(a.iter().zip(&demo).all(|(x, y)| x.layout != y.layout), "demo scenes are held out of evaluation");
    assert!(a.windows(2).all(|w| w[0].layout != w[1].layout && w[0].v_cmd != w[1].v_cmd));
    assert!(a.iter().all(|s| (0.5..1.2).contains(&s.v_cmd) && s.route_length_m.is_some()));

    let mut f = fleet(&cfg, 4);
    let rc = rollout_config(&cfg);
    let planner = PlannerGru::new(PlannerConfig::new(PlannerVariant::Odometry), tch::Device::Cpu).unwrap();
    let conditions = [Condition::R1, Condition::T1, Condition::Planner { mode: PlannerMode::Odom, variant: Variant::Full }];
    let runs: Vec<_> = conditions.iter().map(|&c| evaluate_condition(&mut f, c, &a, Some(&planner), &rc, None).unwrap()).collect();
    for recs in &runs {
        assert_eq!(recs.iter().map(|r| r.episode).collect::<Vec<_>>(), (0..6).collect::<Vec<_>>());
        for (r, s) in recs.iter().zip(&a) {
            assert_eq!(r.layout, s.layout);
            assert_eq!(r.result.commanded_speed_mps, s.v_cmd);
            assert_eq!(Some(r.result.objective_length_m), s.route_length_m);
        }
    }
    // Results do not depend on the batch size (each episode's randomness is its own).
    let mut f3 = fleet(&cfg, 3);
    let t1_again = evaluate_condition(&mut f3, Condition::T1, &a, None, &rc, None).unwrap();
    assert_eq!(t1_again, runs[1]);
    // A planner condition without its planner is refused by name.
    let dr = Condition::Planner { mode: PlannerMode::Dr, variant: Variant::Full };
    let e = evaluate_condition(&mut f, dr, &a, Some(&planner), &rc, None).unwrap_err();
    assert!(matches!(e, EvalError::MissingPlanner { .. }) && e.to_string().contains("dead-reckoning"), "{e}");
}

#[test]
fn demo_chunks_are_consistent_for_both_variants_and_the_distiller_takes_them() {
    let cfg = config();
    let set = setups(&cfg, Task::OpenWall, Stream::Demo, 5);
    let n = 3usize;
    let mut f = fleet(&cfg, n);
    let rc = rollout_config(&cfg);
    let opts = DemoOptions {
        control: lpnav_report::LabelControl::Dynamic,
        teacher_forcing: true,
        chunk_steps: 48,
        actor_id: "test-actor".into(),
        variants: vec![ObsVariant::DeadReckoning, ObsVariant::Odometry],
        label_clip_rad: std::f32::consts::FRAC_PI_2,
        command_noise_rad: 0.0,
        command_noise_time_s: 0.5,
    };
    let mut chunks: Vec<(ObsVariant, DemoChunk)> = Vec::new();
    let stats = collect_demos(&mut f, &set, &opts, None, &rc, &mut |v, c| {
        chunks.push((v, c));
        Ok(())
    }, None)
    .unwrap();
    assert_eq!(stats.episodes, 5);
    assert_eq!(chunks.len(), 2 * stats.chunks);
    let (dr, odom): (Vec<_>, Vec<_>) = chunks.iter().partition(|(v, _)| *v == ObsVariant::DeadReckoning);
    assert_eq!(dr.len(), odom.len());
    let mut labelled = 0usize;
    let mut starts = 0usize;
    for ((_, a), (_, b)) in dr.iter().zip(&odom) {
        let (t, e) = (a.num_steps as usize, a.num_envs as usize);
        assert_eq!(e, n);
        assert!((1..=48).contains(&t));
        assert_eq!(a.obs.shape, vec![t as u32, n as u32, 202]);
        assert_eq!(b.obs.shape, vec![t as u32, n as u32, 201]);
        assert_eq!(a.labels.shape, vec![t as u32, n as u32, 2]);
        assert_eq!(b.labels.shape, vec![t as u32, n as u32, 1]);
        assert_eq!(a.masks, b.masks, "one rollout, one set of steps");
        assert_eq!(a.episode_starts, b.episode_starts);
        assert_eq!((a.actor_id.as_str(), a.planner_version), ("test-actor", 0));
        for cell in 0..t * n {
            let m = a.masks.data[cell];
            assert!(m == 0.0 || m == 1.0);
            assert!(a.episode_starts.data[cell] <= m, "an episode starts only on a real step");
            assert_eq!(a.student_drove.data[cell], 0.0, "no student");
            if m == 1.0 {
                // Same dpsi* label in both; v_x only in DR.
                assert_eq!(a.labels.data[cell * 2], b.labels.data[cell]);
                let dpsi = b.labels.data[cell];
                assert!(dpsi.abs() <= std::f32::consts::FRAC_PI_2, "clipped to the head's range");
                let vx = a.labels.data[cell * 2 + 1];
                assert!((-0.01..1.3).contains(&vx), "v_x label {vx}");
                // Odom nu_body_vel's v_x is the DR v_x label.
                assert_eq!(b.obs.data[cell * 201 + 2], vx);
                // xi's unit bearing.
                let xi = &b.obs.data[cell * 201 + 197..cell * 201 + 201];
                assert!((xi[2].hypot(xi[3]) - 1.0).abs() < 1e-4);
            } else {
                assert!(a.obs.data[cell * 202..(cell + 1) * 202].iter().all(|&x| x == 0.0), "padding is zeros");
            }
        }
        labelled += a.masks.data.iter().filter(|&&m| m == 1.0).count();
        starts += a.episode_starts.data.iter().filter(|&&s| s == 1.0).count();
    }
    assert_eq!(labelled, stats.labelled_steps, "every scored step is labelled once");
    assert_eq!(starts, 5, "one GRU reset per episode");
    // The very first step of every env starts an episode, and the DR xi
    // there is the true body-frame goal offset (dead reckoning starts exact).
    let (_, first) = &dr[0];
    for (env, s) in set.iter().enumerate().take(n) {
        assert_eq!(first.episode_starts.data[env], 1.0);
        let xi = goal_features(world_to_body(s.layout.spawn, s.layout.goal));
        assert_eq!(&first.obs.data[env * 202 + 198..env * 202 + 202], &xi);
    }
    // The distillers accept them and one training step runs.
    let dcfg = DistillConfig { windows_per_batch: 4, window: 8, burn_in: 4, torch_threads: 0, ..DistillConfig::default() };
    for (variant, expect) in [(PlannerVariant::DeadReckoning, ObsVariant::DeadReckoning), (PlannerVariant::Odometry, ObsVariant::Odometry)] {
        let mut d = Distiller::new(variant, &dcfg).unwrap();
        for (_, c) in chunks.iter().filter(|(v, _)| *v == expect) {
            d.add_demo("test-actor", c).unwrap();
        }
        assert_eq!(d.replay().stats().labelled_added as usize, stats.labelled_steps);
        assert!(d.train_step().unwrap().loss.is_finite());
    }
}

#[test]
fn smoke_pipeline_writes_records_planners_and_tables() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/eval/smoke.toml");
    let cfg = PipelineConfig::load(&path).unwrap();
    let out = tempfile::tempdir().unwrap();
    let progress = MultiProgress::with_draw_target(ProgressDrawTarget::hidden());
    let outcome = lpnav_eval::pipeline::run(&cfg, out.path(), &progress).unwrap();
    // Open wall: R1, T1, 3 PP references, DR x 5 + Odom x 4 planner rows; indoor: R1, T1, DR, Odom.
    let per_seed = (5 + 9 + 4) * cfg.episodes_per_seed as usize;
    assert_eq!(outcome.records.len(), per_seed * cfg.seeds.len());
    let back = lpnav_report::read_records_jsonl(out.path().join("episodes.jsonl")).unwrap();
    assert_eq!(back, outcome.records, "episodes.jsonl holds every record");
    let resolved = PipelineConfig::load(&out.path().join("config.toml")).unwrap();
    assert_eq!(resolved, cfg, "the resolved config reproduces the run");
    for name in ["planner-dr-full", "planner-odom-full", "planner-dr-no_teacher_forcing", "planner-odom-key_goal_only"] {
        let p = out.path().join("planners/seed_0").join(format!("{name}.safetensors"));
        assert!(p.is_file(), "{}", p.display());
    }
    let report = outcome.report.expect("report written");
    assert!(report.table2_markdown.contains("Ours (DR) NoPP") && report.table2_markdown.contains("Indoor"));
    assert!(report.table3_markdown.contains("No teacher forcing"));
    let tables = std::fs::read_to_string(out.path().join("tables.md")).unwrap();
    assert!(tables.contains(&report.table2_markdown));
    assert!(out.path().join("pipeline.md").is_file() && out.path().join("episodes.csv").is_file());
    assert!(outcome.summary_markdown.contains("DAgger round 0"));
}
