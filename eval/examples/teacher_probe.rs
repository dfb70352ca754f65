//! Teacher probe: R1 and the teacher conditions on the proxy, with quick
//! shares, to compare route-shaping gate settings before a full run (how
//! the `[teacher.gate]` values of `configs/eval/proxy.toml` were chosen).
//!
//! `TEACHER_TOML='[gate]
//! d_block = 1.2' cargo run -p lpnav-eval --example teacher_probe -- 60`
//! runs 60 seed-0 episodes per task and condition with the bodies, layouts
//! and metrics of `EVAL_CONFIG` (default `configs/eval/proxy.toml`) and the
//! teacher of `TEACHER_TOML` (default: the config's).
use lpnav_eval::episodes::{episode_set, ScenarioSpec, Stream};
use lpnav_eval::pipeline::rollout_config;
use lpnav_eval::{evaluate_condition, PipelineConfig, ProxyFleet};
use lpnav_nav::metrics::on_time_budget;
use lpnav_report::{Condition, LabelControl, Task};
use std::time::Instant;

fn main() -> anyhow::Result<()> {
    let n: u32 = match std::env::args().nth(1) {
        Some(s) => s.parse().map_err(|e| anyhow::anyhow!("episode count `{s}`: {e}"))?,
        None => 40,
    };
    // The pipeline config's bodies, layouts and metrics; TEACHER_TOML
    // replaces its teacher section.
    let path = std::env::var("EVAL_CONFIG").unwrap_or_else(|_| "configs/eval/proxy.toml".into());
    let mut pc = PipelineConfig::load(std::path::Path::new(&path))?;
    if let Ok(t) = std::env::var("TEACHER_TOML") {
        pc.teacher = lpnav_teacher::TeacherConfig::from_toml_str(&t, std::path::Path::new("<TEACHER_TOML>"))?;
    }
    let spec = ScenarioSpec { layouts: &pc.layouts, teacher: &pc.teacher, speed_range_mps: pc.speed_range_mps };
    let cfg = rollout_config(&pc);
    let mut fleet = ProxyFleet::new(32, &pc.nav, &pc.gait, pc.policy_dt_s)?;
    for task in Task::ALL {
        let t = Instant::now();
        let setups = episode_set(&spec, task, 0, Stream::Eval, 0, n)?;
        println!("{:?}: {} setups in {:.2}s", task, setups.len(), t.elapsed().as_secs_f32());
        let mut budget = None;
        for cond in [
            Condition::T1,
            Condition::R1,
            Condition::Teacher { control: LabelControl::WaypointOnly, safety_filter: true },
            Condition::Teacher { control: LabelControl::KeyGoalOnly, safety_filter: true },
            Condition::Teacher { control: LabelControl::Dynamic, safety_filter: false },
        ] {
            let t = Instant::now();
            let recs = evaluate_condition(&mut fleet, cond, &setups, None, &cfg, None)?;
            let res: Vec<_> = recs.iter().map(|r| r.result).collect();
            if cond == Condition::T1 {
                budget = on_time_budget(&res, 0.98).ok();
            }
            let b = budget.unwrap_or(f32::INFINITY);
            let k = res.len() as f32;
            let share = |f: &dyn Fn(&lpnav_nav::metrics::EpisodeResult) -> bool| 100.0 * res.iter().filter(|r| f(r)).count() as f32 / k;
            let steps: f32 = res.iter().map(|r| r.episode_time_s / pc.policy_dt_s).sum();
            let el = t.elapsed().as_secs_f32();
            println!(
                "  {:<34} succ {:5.1} ontime {:5.1} reached {:5.1} anybrush {:5.1} brake {:5.1} contact {:5.1} hard {:5.1} ovh {:5.1}s  [{:.2}s, {:.1} us/step]",
                cond.display(),
                share(&|r| r.success()),
                share(&|r| r.on_time(b)),
                share(&|r| r.reached),
                share(&|r| r.any_brush),
                share(&|r| r.sustained_braking),
                share(&|r| r.contact_brush),
                share(&|r| r.hard_collision),
                res.iter().filter(|r| r.reached).map(|r| r.overhead_s).sum::<f32>() / res.iter().filter(|r| r.reached).count().max(1) as f32,
                el,
                1e6 * el / steps
            );
        }
    }
    Ok(())
}
