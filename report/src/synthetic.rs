//! Synthetic evaluation records: plausible layouts, paths and results for
//! every condition of the paper, generated from a seed without any
//! simulator. They exist for documentation examples, tests of the report
//! plumbing and preview figures; their numbers mean nothing about any
//! planner. The behaviour of each condition is a caricature of the paper's
//! description: R1 heads at the goal and scrapes along the wall, the teacher
//! and the distilled planners bypass it (the planners with more wobble),
//! key-goal-only control behaves like R1, no teacher forcing brushes more.
//!
//! ```
//! use lpnav_report::synthetic::{self, SyntheticConfig};
//! use lpnav_report::Condition;
//!
//! let records = synthetic::evaluation(&SyntheticConfig { episodes: 4, ..Default::default() });
//! assert!(records.iter().any(|r| r.condition == Condition::T1));
//! // Same seed and episode index: same layout for every condition.
//! let same: Vec<_> = records.iter().filter(|r| r.seed == 1 && r.episode == 2 && r.task == lpnav_report::Task::Indoor).collect();
//! assert!(same.windows(2).all(|w| w[0].layout == w[1].layout));
//! ```
use lpnav_nav::metrics::EpisodeResult;
use lpnav_proto::layout::{BoxObstacle, LayoutFamily, LayoutSpec, Pose2};

use crate::record::{Condition, EpisodeRecord, LabelControl, PlannerMode, Task, Variant};

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticConfig {
    /// Episodes per (task, condition, seed).
    pub episodes: u32,
    pub seeds: Vec<u64>,
    /// Also generate the Table III ablation conditions (open wall only).
    pub ablations: bool,
    /// The `body` field of every record.
    pub body: String,
}

impl Default for SyntheticConfig {
    fn default() -> Self {
        Self { episodes: 50, seeds: vec![0, 1, 2], ablations: true, body: "synthetic".into() }
    }
}

/// A small deterministic generator (SplitMix64): no `rand` dependency for
/// a crate that only needs a few draws per episode.
struct Rng(u64);

impl Rng {
    fn new(parts: &[u64]) -> Self {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        for &p in parts {
            state = (state ^ p).wrapping_mul(0xbf58_476d_1ce4_e5b9).rotate_left(17);
        }
        Rng(state)
    }
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }
    fn chance(&mut self, p: f32) -> bool {
        self.unit() < p
    }
}

/// How a condition behaves in the caricature.
#[derive(Debug, Clone, Copy)]
struct Profile {
    /// Plans a bypass (otherwise heads at the goal and scrapes along the obstacle).
    bypass: bool,
    /// Extra clearance of the bypass beyond the teacher's, m (a memorised
    /// template swings wide).
    extra_clearance: f32,
    /// Mean fraction of v_cmd actually made good.
    efficiency: f32,
    /// Amplitude of lateral wobble, m.
    wobble: f32,
    /// Seconds lost to turning and slowing near the obstacle, uniform range.
    delay_s: [f32; 2],
    p_braking: f32,
    p_contact: f32,
    p_hard: f32,
    /// Never arrives (stalls at the obstacle until the time limit).
    p_stall: f32,
    /// Overshoots and circles back (arrives, but not on the first approach).
    p_second_approach: f32,
}

fn profile(c: Condition) -> Profile {
    let base = Profile {
        bypass: true,
        extra_clearance: 0.0,
        efficiency: 0.93,
        wobble: 0.04,
        delay_s: [0.5, 6.0],
        p_braking: 0.06,
        p_contact: 0.03,
        p_hard: 0.002,
        p_stall: 0.005,
        p_second_approach: 0.01,
    };
    let scraper = Profile {
        bypass: false,
        efficiency: 0.8,
        wobble: 0.05,
        delay_s: [2.0, 14.0],
        p_braking: 0.25,
        p_contact: 0.68,
        p_hard: 0.004,
        p_stall: 0.25,
        p_second_approach: 0.08,
        ..base
    };
    match c {
        Condition::R1 => scraper,
        Condition::Teacher { control: LabelControl::KeyGoalOnly, .. } => scraper,
        Condition::Teacher { safety_filter: false, .. } => Profile { p_braking: 0.0, p_hard: 0.006, ..base },
        Condition::Teacher { .. } => base,
        Condition::Planner { mode, variant } => {
            let dr = mode == PlannerMode::Dr;
            let full = Profile {
                efficiency: if dr { 0.85 } else { 0.88 },
                wobble: if dr { 0.18 } else { 0.12 },
                delay_s: if dr { [0.5, 6.5] } else { [0.5, 6.0] },
                p_braking: 0.16,
                p_contact: if dr { 0.10 } else { 0.08 },
                p_hard: 0.002,
                p_stall: if dr { 0.05 } else { 0.03 },
                p_second_approach: 0.04,
                ..base
            };
            match variant {
                Variant::Full => full,
                Variant::WaypointOnly => Profile { extra_clearance: 0.6, efficiency: 0.82, p_braking: 0.22, ..full },
                Variant::KeyGoalOnly => Profile { p_stall: 0.3, ..scraper },
                Variant::NoTeacherForcing => {
                    Profile { wobble: 0.3, efficiency: 0.8, p_braking: 0.4, p_contact: 0.2, ..full }
                }
                Variant::NoSafetyFilter => {
                    Profile { p_braking: 0.0, p_contact: 0.14, p_hard: 0.006, efficiency: 0.9, ..full }
                }
            }
        }
    }
}

/// The conditions generated for `task`.
pub fn conditions(task: Task, ablations: bool) -> Vec<Condition> {
    let mut c = vec![
        Condition::R1,
        Condition::T1,
        Condition::Planner { mode: PlannerMode::Dr, variant: Variant::Full },
        Condition::Planner { mode: PlannerMode::Odom, variant: Variant::Full },
    ];
    if ablations && task == Task::OpenWall {
        for mode in [PlannerMode::Dr, PlannerMode::Odom] {
            for variant in &Variant::ALL[1..] {
                // The paper has no Odom no-teacher-forcing row.
                if mode == PlannerMode::Odom && *variant == Variant::NoTeacherForcing {
                    continue;
                }
                c.push(Condition::Planner { mode, variant: *variant });
            }
        }
        c.push(Condition::Teacher { control: LabelControl::WaypointOnly, safety_filter: true });
        c.push(Condition::Teacher { control: LabelControl::KeyGoalOnly, safety_filter: true });
        c.push(Condition::Teacher { control: LabelControl::Dynamic, safety_filter: false });
    }
    c
}

/// A layout and the obstacle the route must get past: (x of the near face,
/// y of the end to go round, side +1/-1).
fn layout(task: Task, seed: u64, episode: u32) -> (LayoutSpec, [f32; 2], f32) {
    let mut rng = Rng::new(&[task as u64, seed, u64::from(episode), 0x1a]);
    match task {
        Task::OpenWall => {
            let d = rng.range(2.5, 4.0);
            let len = rng.range(2.0, 4.0);
            let off = rng.range(-0.6, 0.6);
            let goal = rng.range(7.0, 9.0);
            let wall = BoxObstacle::aabb([d + 0.05, off], [0.05, 0.5 * len], 1.5);
            // Go round the end nearer the direct route.
            let (top, bottom) = (off + 0.5 * len, off - 0.5 * len);
            let (end, side) = if top.abs() < bottom.abs() { (top, 1.0) } else { (bottom, -1.0) };
            let spec = LayoutSpec {
                family: LayoutFamily::OpenWall,
                seed: seed * 10_000 + u64::from(episode),
                bounds: [-2.0, -6.0, goal + 2.0, 6.0],
                obstacles: vec![wall],
                spawn: Pose2::default(),
                goal: [goal, 0.0],
            };
            (spec, [d, end], side)
        }
        Task::Indoor => {
            let (hx, hy, t) = (5.0f32, 4.0f32, 0.1f32);
            let mut obstacles = vec![
                BoxObstacle::aabb([0.0, hy + 0.5 * t], [hx + t, 0.5 * t], 1.5),
                BoxObstacle::aabb([0.0, -hy - 0.5 * t], [hx + t, 0.5 * t], 1.5),
                BoxObstacle::aabb([hx + 0.5 * t, 0.0], [0.5 * t, hy + t], 1.5),
                BoxObstacle::aabb([-hx - 0.5 * t, 0.0], [0.5 * t, hy + t], 1.5),
            ];
            let spawn = Pose2 { x: -hx + 1.0, y: rng.range(-1.2, 1.2), yaw: 0.0 };
            let goal = [hx - 1.0, rng.range(-1.2, 1.2)];
            let from_top = rng.chance(0.5);
            let len = rng.range(0.45, 0.65) * 2.0 * hy;
            let cx = rng.range(-0.5, 0.5);
            let cy = if from_top { hy - 0.5 * len } else { -hy + 0.5 * len };
            obstacles.push(BoxObstacle::aabb([cx, cy], [0.5 * t, 0.5 * len], 1.5));
            // Clutter in the corners, clear of the route.
            for (sx, sy) in [(-1.0f32, 1.0f32), (1.0, -1.0), (1.0, 1.0)] {
                obstacles.push(BoxObstacle {
                    center: [sx * rng.range(2.2, 3.6), sy * rng.range(2.6, 3.2)],
                    half_extents: [rng.range(0.2, 0.45), rng.range(0.2, 0.4)],
                    yaw: rng.range(-0.8, 0.8),
                    height: 1.5,
                });
            }
            let end = if from_top { hy - len } else { -hy + len };
            let side = if from_top { -1.0 } else { 1.0 };
            let spec = LayoutSpec {
                family: LayoutFamily::Indoor,
                seed: seed * 10_000 + u64::from(episode),
                bounds: [-hx - 0.5, -hy - 0.5, hx + 0.5, hy + 0.5],
                obstacles,
                spawn,
                goal,
            };
            (spec, [cx - 0.05, end], side)
        }
    }
}

fn length(points: &[[f32; 2]]) -> f32 {
    points.windows(2).map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt()).sum()
}

/// Resamples a polyline every `step` m, adding a smooth lateral wobble that
/// vanishes at both ends (so start and goal stay exact).
fn resample(points: &[[f32; 2]], step: f32, wobble: f32, phase: f32) -> Vec<[f32; 2]> {
    let total = length(points).max(1e-3);
    let mut out = vec![points[0]];
    let mut travelled = 0.0f32;
    for w in points.windows(2) {
        let (a, b) = (w[0], w[1]);
        let seg = length(&[a, b]);
        if seg < 1e-6 {
            continue;
        }
        let (tx, ty) = ((b[0] - a[0]) / seg, (b[1] - a[1]) / seg);
        let mut s = step - (travelled % step);
        while s <= seg {
            let u = (travelled + s) / total;
            let envelope = (std::f32::consts::PI * u).sin();
            let lateral = wobble * envelope * (u * 9.0 + phase).sin();
            out.push([a[0] + tx * s - ty * lateral, a[1] + ty * s + tx * lateral]);
            s += step;
        }
        travelled += seg;
    }
    out.push(points[points.len() - 1]);
    out
}

/// Route waypoints past the obstacle end `end` = [x of near face, y], on
/// `side`, with `clearance` beyond the end.
fn bypass(start: [f32; 2], goal: [f32; 2], end: [f32; 2], side: f32, clearance: f32) -> Vec<[f32; 2]> {
    let y = end[1] + side * clearance;
    vec![start, [end[0] - 1.0, y - side * 0.15], [end[0] + 0.05, y], [end[0] + 1.1, y - side * 0.1], goal]
}

/// Heads at the goal, meets the obstacle, slides along its face to the end
/// and goes round it close.
fn scrape(start: [f32; 2], goal: [f32; 2], end: [f32; 2], side: f32) -> Vec<[f32; 2]> {
    let x = end[0] - 0.35;
    let t = ((x - start[0]) / (goal[0] - start[0])).clamp(0.0, 1.0);
    let hit = [x, start[1] + t * (goal[1] - start[1])];
    let corner = end[1] + side * 0.35;
    // Already past the end: a graze rather than a slide.
    let slide = if (hit[1] - end[1]) * side > 0.0 { hit } else { [x, corner] };
    vec![start, hit, slide, [end[0] + 0.45, corner], goal]
}

fn episode(cfg: &SyntheticConfig, task: Task, condition: Condition, seed: u64, index: u32) -> EpisodeRecord {
    let (layout, end, side) = layout(task, seed, index);
    let p = profile(condition);
    let key = condition.key().bytes().fold(0u64, |h, b| h.wrapping_mul(131).wrapping_add(u64::from(b)));
    let mut rng = Rng::new(&[task as u64, seed, u64::from(index), key]);
    let start = [layout.spawn.x, layout.spawn.y];
    let goal = layout.goal;
    let v = Rng::new(&[task as u64, seed, u64::from(index), 7]).range(0.5, 1.2);
    let nominal = bypass(start, goal, end, side, 0.55);
    let l_obj = length(&nominal);

    let mut route = if p.bypass {
        bypass(start, goal, end, side, 0.55 + p.extra_clearance + rng.range(0.0, 0.25))
    } else {
        scrape(start, goal, end, side)
    };
    let stall = rng.chance(p.p_stall);
    let hard = !stall && rng.chance(p.p_hard);
    let second = !stall && !hard && rng.chance(p.p_second_approach);
    if stall || hard {
        // Stops at (or hits) the obstacle: keep the route up to its second point.
        route.truncate(2);
    } else if second {
        // Overshoots the goal by a couple of metres and circles back.
        route.pop();
        route.push([goal[0] + 1.6, goal[1] + side * 1.2]);
        route.push([goal[0] + 0.4, goal[1] + side * 2.0]);
        route.push(goal);
    }
    let path = resample(&route, v * 0.1, p.wobble * rng.range(0.5, 1.5), rng.range(0.0, 6.0));
    let path_length = length(&path);
    let efficiency = (p.efficiency + rng.range(-0.06, 0.06)).clamp(0.3, 1.0);
    let delay = rng.range(p.delay_s[0], p.delay_s[1]);
    let reached = !stall && !hard;
    let t_limit = 3.0 * l_obj / v + 10.0;
    let t_ep = if reached {
        path_length / (v * efficiency) + delay
    } else if hard {
        path_length / v
    } else {
        t_limit
    };
    let braking = rng.chance(p.p_braking) || (!p.bypass && rng.chance(0.5)) || stall;
    let contact = rng.chance(p.p_contact);
    let success = reached && !second;
    let t0 = l_obj / v;
    let result = EpisodeResult {
        reached,
        reached_first_approach: success,
        episode_time_s: t_ep,
        path_length_m: path_length,
        objective_length_m: l_obj,
        commanded_speed_mps: v,
        t0_s: t0,
        d_eff_m: t_ep * v,
        overhead_s: t_ep - t0,
        sustained_braking: braking,
        contact_brush: contact,
        any_brush: braking || contact,
        hard_collision: hard,
        spl: if success { l_obj / path_length.max(l_obj) } else { 0.0 },
    };
    EpisodeRecord { task, condition, seed, episode: index, body: cfg.body.clone(), layout, result, path }
}

/// Records for every task, condition, seed and episode of `cfg`.
pub fn evaluation(cfg: &SyntheticConfig) -> Vec<EpisodeRecord> {
    let mut out = Vec::new();
    for task in Task::ALL {
        for condition in conditions(task, cfg.ablations) {
            for &seed in &cfg.seeds {
                for i in 0..cfg.episodes {
                    out.push(episode(cfg, task, condition, seed, i));
                }
            }
        }
    }
    out
}
