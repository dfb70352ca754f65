//! Hand-built records for unit tests: results whose numbers are easy to
//! compute by hand (v_cmd = 2 m/s, L_obj = 20 m, T0 = 10 s).
use lpnav_nav::metrics::EpisodeResult;
use lpnav_proto::layout::{BoxObstacle, LayoutFamily, LayoutSpec, Pose2};

use crate::record::{Condition, EpisodeRecord, Task};

/// A result with effective distance `d_eff` (T_ep = d_eff / 2 s); `success`
/// sets both reached flags.
pub fn result(d_eff: f32, success: bool) -> EpisodeResult {
    let t = d_eff / 2.0;
    EpisodeResult {
        reached: success,
        reached_first_approach: success,
        episode_time_s: t,
        path_length_m: d_eff,
        objective_length_m: 20.0,
        commanded_speed_mps: 2.0,
        t0_s: 10.0,
        d_eff_m: d_eff,
        overhead_s: t - 10.0,
        sustained_braking: false,
        contact_brush: false,
        any_brush: false,
        hard_collision: false,
        spl: if success { 20.0 / d_eff.max(20.0) } else { 0.0 },
    }
}

pub fn layout() -> LayoutSpec {
    LayoutSpec {
        family: LayoutFamily::OpenWall,
        seed: 0,
        bounds: [-2.0, -6.0, 10.0, 6.0],
        obstacles: vec![BoxObstacle::aabb([3.05, 0.2], [0.05, 1.5], 1.5)],
        spawn: Pose2::default(),
        goal: [8.0, 0.0],
    }
}

pub fn record(task: Task, condition: Condition, seed: u64, episode: u32, result: EpisodeResult) -> EpisodeRecord {
    EpisodeRecord {
        task,
        condition,
        seed,
        episode,
        body: "proxy".into(),
        layout: layout(),
        result,
        path: vec![[0.0, 0.0], [2.0, 1.0], [4.0, 2.0], [8.0, 0.0]],
    }
}
