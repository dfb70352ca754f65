//! Development probe: R1 and T1 on the proxy (not part of the pipeline).
use lpnav_eval::episodes::{episode_set, ScenarioSpec, Stream};
use lpnav_eval::{evaluate_condition, ProxyFleet, RolloutConfig};
use lpnav_nav::metrics::on_time_budget;
use lpnav_nav::proxy::GaitConfig;
use lpnav_nav::NavConfig;
use lpnav_report::{Condition, LabelControl, Task};
use std::time::Instant;

fn main() -> anyhow::Result<()> {
    let n: u32 = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(40);
    let nav = NavConfig::default();
    let layouts = lpnav_sim::layouts::LayoutConfig::default();
    let teacher = match std::env::var("TEACHER_TOML") {
        Ok(t) => lpnav_teacher::TeacherConfig::from_toml_str(&t, std::path::Path::new("<env>"))?,
        Err(_) => lpnav_teacher::TeacherConfig::default(),
    };
    let spec = ScenarioSpec { layouts: &layouts, teacher: &teacher, speed_range_mps: [0.5, 1.2] };
    let cfg = RolloutConfig {
        metrics: nav.metrics.clone(),
        goal_radius_m: 0.5,
        time_limit_s: 40.0,
        path_every_steps: 5,
        teacher: teacher.clone(),
    };
    let mut fleet = ProxyFleet::new(32, &nav, &GaitConfig::default(), 0.02)?;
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
            let steps: f32 = res.iter().map(|r| r.episode_time_s / 0.02).sum();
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
