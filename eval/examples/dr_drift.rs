//! Dead-reckoning drift probe: T1 episodes on the proxy, with the goal
//! integrated from the measured forward velocity and the yaw only (what the
//! DR planner's xi is built from), compared with the true offset at arrival.
//! Prints the error distribution per task, and how much of the distance
//! was walked sideways (which forward-only dead reckoning cannot see).
use lpnav_eval::episodes::{episode_set, ScenarioSpec, Stream};
use lpnav_eval::fleet::NavFleet;
use lpnav_eval::PipelineConfig;
use lpnav_eval::ProxyFleet;
use lpnav_nav::angles::{distance, world_to_body};
use lpnav_nav::planner_obs::GoalIntegrator;
use lpnav_proto::messages::Command;
use lpnav_report::Task;
use lpnav_teacher::{Teacher, TeacherInput};

fn main() -> anyhow::Result<()> {
    let pc = PipelineConfig::load(std::path::Path::new("configs/eval/proxy.toml"))?;
    let spec = ScenarioSpec { layouts: &pc.layouts, teacher: &pc.teacher, speed_range_mps: pc.speed_range_mps };
    let mut fleet = ProxyFleet::new(1, &pc.nav, &pc.gait, pc.policy_dt_s)?;
    for task in Task::ALL {
        let mut errs = Vec::new();
        let mut side_share = Vec::new();
        for s in episode_set(&spec, task, 0, Stream::Eval, 0, 100)? {
            let mut obs = fleet.reset(0, &s.layout, s.noise_seed)?;
            let mut teacher = Teacher::new(pc.teacher.clone(), &s.layout)?;
            let mut dr = GoalIntegrator::new();
            dr.reset(world_to_body(obs.pose, s.layout.goal), obs.pose.yaw);
            let (mut fwd, mut side) = (0.0f32, 0.0f32);
            let mut out = vec![obs.clone()];
            for _ in 0..2000 {
                let t = teacher.step(&TeacherInput::from_stacked(obs.pose, &obs.obstacle_rays, s.layout.goal, None)?)?;
                fleet.step(&[Command { dpsi: t.heading_command, speed: s.v_cmd }], &[true], &mut out)?;
                obs = out[0].clone();
                dr.step(obs.v_body[0], obs.pose.yaw, pc.policy_dt_s);
                fwd += obs.v_body[0].abs() * pc.policy_dt_s;
                side += obs.v_body[1].abs() * pc.policy_dt_s;
                if distance([obs.pose.x, obs.pose.y], s.layout.goal) < pc.nav.termination.goal_radius_m || obs.hard_collision {
                    break;
                }
            }
            let truth = world_to_body(obs.pose, s.layout.goal);
            errs.push(distance(truth, dr.goal_body()));
            side_share.push(side / (fwd + side).max(1e-6));
        }
        errs.sort_by(f32::total_cmp);
        let q = |p: f32| errs[((errs.len() - 1) as f32 * p) as usize];
        println!(
            "{:<10} DR goal error at arrival: median {:.2} m, p90 {:.2} m, max {:.2} m; > goal radius in {:.0}%; sideways share of walking {:.0}%",
            task.key(),
            q(0.5),
            q(0.9),
            q(1.0),
            100.0 * errs.iter().filter(|&&e| e > pc.nav.termination.goal_radius_m).count() as f32 / errs.len() as f32,
            100.0 * side_share.iter().sum::<f32>() / side_share.len() as f32
        );
    }
    Ok(())
}
