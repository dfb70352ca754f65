//! Navigation-quality metrics of the paper (III-B): a per-episode
//! accumulator ([`EpisodeMetrics`]) fed once per step, its
//! [`EpisodeResult`] (first-approach arrival, T_ep, T0, d_eff, overhead,
//! brush flags, SPL, BARN score), and the evaluation-level aggregation: the
//! T1-calibrated on-time budget, T-rel on-time / late shares and mean +- std
//! over seeds. Nothing here depends on the simulator, so the evaluator, the
//! env and the real-robot log analysis compute identical numbers.
use crate::angles::distance;
use crate::error::{check, ConfigError, InputError, MetricsError};
use crate::safety::{BrushTracker, BrushTrackerConfig};
use serde::{Deserialize, Serialize};

/// Definitions behind the metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MetricsConfig {
    /// What counts as sustained safety-envelope braking.
    pub brush: BrushTrackerConfig,
    /// First approach, Y: the approach starts once the robot has been within
    /// this distance of the goal, m. 1.5 m: three footprint diameters, close
    /// enough that a deliberate bypass of an obstacle between robot and goal
    /// is over.
    pub first_approach_near_m: f32,
    /// First approach, X: once the approach has started, the distance to the
    /// goal rising more than this above its running minimum ends the first
    /// approach (the robot overshot or turned away and must come back), m.
    /// 1.0 m: more than a gait's sway and a last-moment sidestep, less than
    /// a circle back.
    pub first_approach_retreat_m: f32,
    /// Quantile of the T1 calibration episodes' d_eff that sets the on-time
    /// budget (the paper's 98%).
    pub on_time_quantile: f32,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        Self {
            brush: BrushTrackerConfig::default(),
            first_approach_near_m: 1.5,
            first_approach_retreat_m: 1.0,
            on_time_quantile: 0.98,
        }
    }
}

impl MetricsConfig {
    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        self.brush.validate(&format!("{prefix}.brush"))?;
        check::non_negative(&format!("{prefix}.first_approach_near_m"), self.first_approach_near_m)?;
        check::non_negative(&format!("{prefix}.first_approach_retreat_m"), self.first_approach_retreat_m)?;
        check::unit_interval(&format!("{prefix}.on_time_quantile"), self.on_time_quantile)
    }
}

/// What is known about an episode at its start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeSpec {
    /// Spawn position, world, m.
    pub start: [f32; 2],
    /// The key goal, world, m.
    pub goal: [f32; 2],
    /// Commanded speed v_cmd, m/s (> 0).
    pub commanded_speed_mps: f32,
    /// Nominal obstacle-aware route length, m; `None` uses the straight line.
    pub route_length_m: Option<f32>,
}

/// One step of an episode, as the metrics see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeStep {
    /// Time since the episode started, s.
    pub time_s: f32,
    /// Base position, world, m.
    pub pos: [f32; 2],
    /// Distance to the key goal, m.
    pub goal_distance_m: f32,
    /// The safety filter braked this step.
    pub braking: bool,
    /// Body or foot touched an obstacle below hard-collision level.
    pub contact_brush: bool,
    /// Termination-level collision.
    pub hard_collision: bool,
    /// The goal counts as reached this step.
    pub reached: bool,
}

/// The metrics of one finished episode. Serialisable so eval runs can store
/// them and recompute aggregates later.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// The goal was reached at all.
    pub reached: bool,
    /// The goal was reached on the first approach (see [`MetricsConfig`]).
    pub reached_first_approach: bool,
    /// T_ep: time of arrival, or of the last step when not reached, s.
    pub episode_time_s: f32,
    /// Distance travelled, m.
    pub path_length_m: f32,
    /// L_obj, m.
    pub objective_length_m: f32,
    /// v_cmd, m/s.
    pub commanded_speed_mps: f32,
    /// T0 = L_obj / v_cmd, s.
    pub t0_s: f32,
    /// d_eff = T_ep v_cmd, m.
    pub d_eff_m: f32,
    /// Delta t = T_ep - T0, s.
    pub overhead_s: f32,
    /// Sustained safety-envelope braking happened.
    pub sustained_braking: bool,
    /// Body or foot obstacle contact below hard collision happened.
    pub contact_brush: bool,
    /// Any brush: sustained braking or contact brush.
    pub any_brush: bool,
    /// A termination-level collision happened.
    pub hard_collision: bool,
    /// Success weighted by path length: S L_obj / max(path, L_obj).
    pub spl: f32,
}

impl EpisodeResult {
    /// Success as the paper counts it: the goal reached on the first approach
    /// (a hard collision ends the episode, so it excludes arrival).
    pub fn success(&self) -> bool {
        self.reached_first_approach && !self.hard_collision
    }

    /// Arrival within the on-time budget (d_eff <= budget) on the first approach.
    pub fn on_time(&self, budget_m: f32) -> bool {
        self.success() && self.d_eff_m <= budget_m
    }

    /// BARN-style score success * OT / clip(AT, 2 OT, 8 OT) with OT = T0 and
    /// AT = T_ep (formula as specified; at most 0.5).
    pub fn barn_score(&self) -> f32 {
        let ot = self.t0_s;
        if !self.success() || ot.is_nan() || ot <= 0.0 {
            return 0.0;
        }
        ot / self.episode_time_s.clamp(2.0 * ot, 8.0 * ot)
    }
}

/// Accumulates one episode's metrics step by step. Steps after arrival or a
/// hard collision are ignored: the episode is over for the metrics.
#[derive(Debug, Clone)]
pub struct EpisodeMetrics {
    near_m: f32,
    retreat_m: f32,
    spec: EpisodeSpec,
    objective_length_m: f32,
    brush: BrushTracker,
    last_pos: [f32; 2],
    path_length_m: f32,
    time_s: f32,
    min_goal_distance_m: f32,
    approaching: bool,
    left_goal_area: bool,
    contact_brush: bool,
    hard_collision: bool,
    reached: bool,
    reached_first_approach: bool,
    over: bool,
}

impl EpisodeMetrics {
    /// Starts an episode. `cfg` is assumed validated (as part of the
    /// `NavConfig`); the spec is checked here.
    pub fn new(cfg: &MetricsConfig, spec: EpisodeSpec) -> Result<Self, InputError> {
        if !(spec.commanded_speed_mps.is_finite() && spec.commanded_speed_mps > 0.0) {
            return Err(InputError::OutOfRange {
                field: "commanded_speed_mps",
                requirement: "finite and > 0",
                value: spec.commanded_speed_mps,
            });
        }
        for v in spec.start.iter().chain(&spec.goal) {
            if !v.is_finite() {
                return Err(InputError::NonFinite { field: "start/goal", value: *v });
            }
        }
        let objective_length_m = match spec.route_length_m {
            Some(l) if l.is_finite() && l >= 0.0 => l,
            Some(l) => {
                return Err(InputError::OutOfRange {
                    field: "route_length_m",
                    requirement: "finite and >= 0",
                    value: l,
                })
            }
            None => distance(spec.start, spec.goal),
        };
        let brush = BrushTracker::with_steps(cfg.brush.sustained_braking_steps);
        Ok(Self {
            near_m: cfg.first_approach_near_m,
            retreat_m: cfg.first_approach_retreat_m,
            spec,
            objective_length_m,
            brush,
            last_pos: spec.start,
            path_length_m: 0.0,
            time_s: 0.0,
            min_goal_distance_m: f32::INFINITY,
            approaching: false,
            left_goal_area: false,
            contact_brush: false,
            hard_collision: false,
            reached: false,
            reached_first_approach: false,
            over: false,
        })
    }

    /// Feeds one step.
    pub fn step(&mut self, s: &EpisodeStep) {
        if self.over {
            return;
        }
        if s.pos.iter().all(|v| v.is_finite()) {
            self.path_length_m += distance(self.last_pos, s.pos);
            self.last_pos = s.pos;
        }
        self.time_s = s.time_s;
        self.brush.update(s.braking);
        self.contact_brush |= s.contact_brush && !s.hard_collision;
        self.hard_collision |= s.hard_collision;
        let d = s.goal_distance_m;
        self.min_goal_distance_m = self.min_goal_distance_m.min(d);
        self.approaching |= self.min_goal_distance_m <= self.near_m;
        if self.approaching && d - self.min_goal_distance_m > self.retreat_m {
            self.left_goal_area = true;
        }
        if s.reached && !s.hard_collision {
            self.reached = true;
            self.reached_first_approach = !self.left_goal_area;
            self.over = true;
        }
        if s.hard_collision {
            self.over = true;
        }
    }

    /// The episode's metrics.
    pub fn finish(&self) -> EpisodeResult {
        let v = self.spec.commanded_speed_mps;
        let l = self.objective_length_m;
        let t0 = l / v;
        let success = self.reached_first_approach && !self.hard_collision;
        let spl = if success {
            let denom = self.path_length_m.max(l);
            if denom > 0.0 {
                l / denom
            } else {
                1.0
            }
        } else {
            0.0
        };
        EpisodeResult {
            reached: self.reached,
            reached_first_approach: self.reached_first_approach,
            episode_time_s: self.time_s,
            path_length_m: self.path_length_m,
            objective_length_m: l,
            commanded_speed_mps: v,
            t0_s: t0,
            d_eff_m: self.time_s * v,
            overhead_s: self.time_s - t0,
            sustained_braking: self.brush.any(),
            contact_brush: self.contact_brush,
            any_brush: self.brush.any() || self.contact_brush,
            hard_collision: self.hard_collision,
            spl,
        }
    }
}

fn check_finite(what: &'static str, values: &[f32]) -> Result<(), MetricsError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(MetricsError::NonFinite { what, index, value: values[index] }),
        None => Ok(()),
    }
}

/// The `q`-quantile by linear interpolation between closest ranks (NumPy's
/// default "linear" method): with the values sorted ascending as
/// x_0..x_{n-1}, h = (n - 1) q and the result is
/// x_floor(h) + (h - floor(h)) (x_floor(h)+1 - x_floor(h)).
pub fn percentile_linear(values: &[f32], q: f32) -> Result<f32, MetricsError> {
    if !(0.0..=1.0).contains(&q) {
        return Err(MetricsError::BadQuantile(q));
    }
    if values.is_empty() {
        return Err(MetricsError::Empty { what: "values", statistic: "a percentile" });
    }
    check_finite("values", values)?;
    let mut v = values.to_vec();
    v.sort_by(f32::total_cmp);
    let h = (v.len() - 1) as f64 * f64::from(q);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(v.len() - 1);
    let frac = (h - lo as f64) as f32;
    Ok(v[lo] + frac * (v[hi] - v[lo]))
}

/// The on-time budget: the `quantile` (paper: 0.98) of d_eff over the
/// successful episodes of the T1 (teacher, planner-present) calibration
/// stream of the same task and seed, m.
pub fn on_time_budget(calibration: &[EpisodeResult], quantile: f32) -> Result<f32, MetricsError> {
    let d: Vec<f32> = calibration.iter().filter(|r| r.success()).map(|r| r.d_eff_m).collect();
    if d.is_empty() {
        return Err(MetricsError::Empty { what: "successful calibration episodes", statistic: "the on-time budget" });
    }
    percentile_linear(&d, quantile)
}

/// T-rel on-time: share of all episodes arriving on the first approach
/// within the budget, in [0, 1].
pub fn t_rel_on_time_share(results: &[EpisodeResult], budget_m: f32) -> Result<f32, MetricsError> {
    if results.is_empty() {
        return Err(MetricsError::Empty { what: "episodes", statistic: "the on-time share" });
    }
    Ok(results.iter().filter(|r| r.on_time(budget_m)).count() as f32 / results.len() as f32)
}

/// T-rel late: among completed (goal-reached) episodes, the share that did
/// not arrive on time (over budget, or only after a failed first approach).
pub fn t_rel_late_share(results: &[EpisodeResult], budget_m: f32) -> Result<f32, MetricsError> {
    let completed: Vec<_> = results.iter().filter(|r| r.reached).collect();
    if completed.is_empty() {
        return Err(MetricsError::Empty { what: "completed episodes", statistic: "the late share" });
    }
    Ok(completed.iter().filter(|r| !r.on_time(budget_m)).count() as f32 / completed.len() as f32)
}

/// Mean and standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanStd {
    pub mean: f32,
    /// Population standard deviation (divides by n, NumPy's `np.std`
    /// default), so three seeds report the spread actually observed.
    pub std: f32,
    /// Number of samples.
    pub n: usize,
}

/// Mean +- population std of `values` (e.g. one metric over seeds 0, 1, 2).
pub fn mean_std(values: &[f32]) -> Result<MeanStd, MetricsError> {
    if values.is_empty() {
        return Err(MetricsError::Empty { what: "values", statistic: "a mean" });
    }
    check_finite("values", values)?;
    let n = values.len() as f64;
    let mean = values.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = values.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / n;
    Ok(MeanStd { mean: mean as f32, std: var.sqrt() as f32, n: values.len() })
}

/// One condition's results on one task and seed, as the paper's tables
/// report them. Shares are fractions in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvalSummary {
    pub episodes: usize,
    /// The on-time budget used, m.
    pub budget_m: f32,
    pub on_time_share: f32,
    /// `None` when no episode reached the goal.
    pub late_share: Option<f32>,
    /// Goal reached at all (any approach).
    pub completion_share: f32,
    pub any_brush_share: f32,
    pub contact_brush_share: f32,
    pub hard_collision_share: f32,
    /// Mean Delta t over the episodes that reached the goal, s.
    pub mean_overhead_s: Option<f32>,
    pub mean_spl: f32,
    pub mean_barn_score: f32,
}

impl EvalSummary {
    pub fn from_results(results: &[EpisodeResult], budget_m: f32) -> Result<Self, MetricsError> {
        let n = results.len();
        if n == 0 {
            return Err(MetricsError::Empty { what: "episodes", statistic: "an evaluation summary" });
        }
        let share = |f: &dyn Fn(&EpisodeResult) -> bool| results.iter().filter(|r| f(r)).count() as f32 / n as f32;
        let mean =
            |f: &dyn Fn(&EpisodeResult) -> f32| results.iter().map(|r| f64::from(f(r))).sum::<f64>() as f32 / n as f32;
        let overheads: Vec<f32> = results.iter().filter(|r| r.reached).map(|r| r.overhead_s).collect();
        Ok(Self {
            episodes: n,
            budget_m,
            on_time_share: t_rel_on_time_share(results, budget_m)?,
            late_share: t_rel_late_share(results, budget_m).ok(),
            completion_share: share(&|r| r.reached),
            any_brush_share: share(&|r| r.any_brush),
            contact_brush_share: share(&|r| r.contact_brush),
            hard_collision_share: share(&|r| r.hard_collision),
            mean_overhead_s: mean_std(&overheads).ok().map(|m| m.mean),
            mean_spl: mean(&|r| r.spl),
            mean_barn_score: mean(&|r| r.barn_score()),
        })
    }
}

/// Mean +- std of each [`EvalSummary`] field over seeds. Optional fields
/// aggregate over the seeds that have them (`None` if none does).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SeedAggregate {
    pub seeds: usize,
    pub on_time_share: MeanStd,
    pub late_share: Option<MeanStd>,
    pub completion_share: MeanStd,
    pub any_brush_share: MeanStd,
    pub contact_brush_share: MeanStd,
    pub hard_collision_share: MeanStd,
    pub mean_overhead_s: Option<MeanStd>,
    pub mean_spl: MeanStd,
    pub mean_barn_score: MeanStd,
}

impl SeedAggregate {
    pub fn from_seeds(per_seed: &[EvalSummary]) -> Result<Self, MetricsError> {
        if per_seed.is_empty() {
            return Err(MetricsError::Empty { what: "seed summaries", statistic: "a seed aggregate" });
        }
        let all = |f: fn(&EvalSummary) -> f32| mean_std(&per_seed.iter().map(f).collect::<Vec<_>>());
        let some =
            |f: fn(&EvalSummary) -> Option<f32>| mean_std(&per_seed.iter().filter_map(f).collect::<Vec<_>>()).ok();
        Ok(Self {
            seeds: per_seed.len(),
            on_time_share: all(|s| s.on_time_share)?,
            late_share: some(|s| s.late_share),
            completion_share: all(|s| s.completion_share)?,
            any_brush_share: all(|s| s.any_brush_share)?,
            contact_brush_share: all(|s| s.contact_brush_share)?,
            hard_collision_share: all(|s| s.hard_collision_share)?,
            mean_overhead_s: some(|s| s.mean_overhead_s),
            mean_spl: all(|s| s.mean_spl)?,
            mean_barn_score: all(|s| s.mean_barn_score)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> EpisodeSpec {
        EpisodeSpec { start: [0.0, 0.0], goal: [10.0, 0.0], commanded_speed_mps: 1.0, route_length_m: None }
    }

    /// A straight run along x at 1 m/s, 50 Hz, until `x_end`.
    fn straight_run(m: &mut EpisodeMetrics, x_end: f32, reach_at_end: bool) {
        let steps = (x_end / 0.02).round() as usize;
        for k in 1..=steps {
            let x = k as f32 * 0.02;
            let d = 10.0 - x;
            m.step(&EpisodeStep {
                time_s: k as f32 * 0.02,
                pos: [x, 0.0],
                goal_distance_m: d,
                braking: false,
                contact_brush: false,
                hard_collision: false,
                reached: reach_at_end && k == steps,
            });
        }
    }

    fn result(d_eff: f32, success: bool) -> EpisodeResult {
        EpisodeResult {
            reached: success,
            reached_first_approach: success,
            episode_time_s: d_eff,
            path_length_m: d_eff,
            objective_length_m: 10.0,
            commanded_speed_mps: 1.0,
            t0_s: 10.0,
            d_eff_m: d_eff,
            overhead_s: d_eff - 10.0,
            sustained_braking: false,
            contact_brush: false,
            any_brush: false,
            hard_collision: false,
            spl: if success { 10.0 / d_eff.max(10.0) } else { 0.0 },
        }
    }

    #[test]
    fn straight_arrival_has_no_overhead_and_unit_spl() {
        let mut m = EpisodeMetrics::new(&MetricsConfig::default(), spec()).unwrap();
        straight_run(&mut m, 9.6, true);
        let r = m.finish();
        assert!(r.reached && r.reached_first_approach && r.success());
        assert!((r.episode_time_s - 9.6).abs() < 1e-3);
        assert!((r.path_length_m - 9.6).abs() < 1e-3);
        assert_eq!(r.objective_length_m, 10.0);
        assert_eq!(r.t0_s, 10.0);
        assert!((r.d_eff_m - 9.6).abs() < 1e-3);
        assert!((r.overhead_s + 0.4).abs() < 1e-3);
        assert_eq!(r.spl, 1.0, "path shorter than L_obj caps at 1");
        assert!(!r.any_brush && !r.hard_collision);
        // BARN: AT = 9.6 clips to 2 OT = 20.
        assert!((r.barn_score() - 0.5).abs() < 1e-6);
    }

    #[test]
    fn route_length_overrides_the_straight_line() {
        let s = EpisodeSpec { route_length_m: Some(14.0), commanded_speed_mps: 2.0, ..spec() };
        let m = EpisodeMetrics::new(&MetricsConfig::default(), s).unwrap();
        let r = m.finish();
        assert_eq!(r.objective_length_m, 14.0);
        assert_eq!(r.t0_s, 7.0);
        assert!(EpisodeMetrics::new(&MetricsConfig::default(), EpisodeSpec { commanded_speed_mps: 0.0, ..spec() })
            .unwrap_err()
            .to_string()
            .contains("commanded_speed_mps"));
    }

    #[test]
    fn overshoot_and_return_is_not_a_first_approach_arrival() {
        let mut m = EpisodeMetrics::new(&MetricsConfig::default(), spec()).unwrap();
        // Pass 1 m from the goal, drift 2.5 m away, come back and arrive.
        let track = [(9.0f32, 1.0f32), (8.0, 2.0), (7.0, 3.5), (9.5, 0.5)];
        for (k, (x, d)) in track.iter().enumerate() {
            m.step(&EpisodeStep {
                time_s: k as f32,
                pos: [*x, 0.0],
                goal_distance_m: *d,
                braking: false,
                contact_brush: false,
                hard_collision: false,
                reached: k == 3,
            });
        }
        let r = m.finish();
        assert!(r.reached && !r.reached_first_approach && !r.success());
        assert_eq!(r.spl, 0.0);
        assert_eq!(r.barn_score(), 0.0);
    }

    #[test]
    fn a_detour_before_getting_near_still_counts_as_first_approach() {
        let mut m = EpisodeMetrics::new(&MetricsConfig::default(), spec()).unwrap();
        // Distance rises by 3 m while still far (a bypass), then arrival.
        for (k, d) in [8.0f32, 11.0, 6.0, 1.0, 0.4].iter().enumerate() {
            m.step(&EpisodeStep {
                time_s: k as f32,
                pos: [10.0 - d, 0.0],
                goal_distance_m: *d,
                braking: false,
                contact_brush: false,
                hard_collision: false,
                reached: k == 4,
            });
        }
        assert!(m.finish().reached_first_approach);
    }

    #[test]
    fn brush_flags_combine_sustained_braking_and_contact() {
        let cfg = MetricsConfig { brush: BrushTrackerConfig { sustained_braking_steps: 3 }, ..Default::default() };
        let step = |k: usize, braking, contact_brush| EpisodeStep {
            time_s: k as f32 * 0.02,
            pos: [0.0, 0.0],
            goal_distance_m: 10.0,
            braking,
            contact_brush,
            hard_collision: false,
            reached: false,
        };
        let mut m = EpisodeMetrics::new(&cfg, spec()).unwrap();
        for k in 0..2 {
            m.step(&step(k, true, false));
        }
        let r = m.finish();
        assert!(!r.any_brush, "two steps are not sustained");
        m.step(&step(2, true, false));
        let r = m.finish();
        assert!(r.any_brush && r.sustained_braking && !r.contact_brush);
        let mut m = EpisodeMetrics::new(&cfg, spec()).unwrap();
        m.step(&step(0, false, true));
        let r = m.finish();
        assert!(r.any_brush && r.contact_brush && !r.sustained_braking);
    }

    #[test]
    fn hard_collision_ends_the_metrics() {
        let mut m = EpisodeMetrics::new(&MetricsConfig::default(), spec()).unwrap();
        let mut s = EpisodeStep {
            time_s: 1.0,
            pos: [1.0, 0.0],
            goal_distance_m: 9.0,
            braking: false,
            contact_brush: true,
            hard_collision: true,
            reached: false,
        };
        m.step(&s);
        s.time_s = 2.0;
        s.hard_collision = false;
        s.reached = true;
        m.step(&s);
        let r = m.finish();
        assert!(r.hard_collision && !r.reached && !r.contact_brush);
        assert_eq!(r.episode_time_s, 1.0);
    }

    #[test]
    fn linear_percentile_matches_hand_computation() {
        // h = (5 - 1) * 0.98 = 3.92: 40 + 0.92 * (50 - 40) = 49.2.
        let p = percentile_linear(&[30.0, 10.0, 50.0, 20.0, 40.0], 0.98).unwrap();
        assert!((p - 49.2).abs() < 1e-4, "{p}");
        assert_eq!(percentile_linear(&[7.0], 0.98).unwrap(), 7.0);
        assert_eq!(percentile_linear(&[1.0, 2.0], 0.0).unwrap(), 1.0);
        assert_eq!(percentile_linear(&[1.0, 2.0], 1.0).unwrap(), 2.0);
        assert_eq!(percentile_linear(&[1.0], 1.5), Err(MetricsError::BadQuantile(1.5)));
        assert!(percentile_linear(&[], 0.5).is_err());
        assert!(matches!(percentile_linear(&[1.0, f32::NAN], 0.5), Err(MetricsError::NonFinite { index: 1, .. })));
    }

    #[test]
    fn calibration_uses_only_successful_teacher_episodes() {
        // Successful d_eff 12..=21 (10 values) plus two failures at 40 m.
        let mut cal: Vec<EpisodeResult> = (12..=21).map(|d| result(d as f32, true)).collect();
        cal.push(result(40.0, false));
        cal.push(result(40.0, false));
        // h = 9 * 0.98 = 8.82: 20 + 0.82 * (21 - 20) = 20.82.
        let budget = on_time_budget(&cal, 0.98).unwrap();
        assert!((budget - 20.82).abs() < 1e-4, "{budget}");
        assert!(on_time_budget(&[result(30.0, false)], 0.98).is_err());
    }

    #[test]
    fn on_time_and_late_shares() {
        let budget = 20.0;
        let results = [
            result(15.0, true), // on time
            result(19.0, true), // on time
            result(25.0, true), // late
            result(30.0, false),
            {
                // reached only after a failed first approach: late
                let mut r = result(18.0, true);
                r.reached_first_approach = false;
                r
            },
        ];
        assert!((t_rel_on_time_share(&results, budget).unwrap() - 0.4).abs() < 1e-6);
        assert!((t_rel_late_share(&results, budget).unwrap() - 0.5).abs() < 1e-6);
        let s = EvalSummary::from_results(&results, budget).unwrap();
        assert_eq!(s.episodes, 5);
        assert!((s.completion_share - 0.8).abs() < 1e-6);
        // Overheads of the reached ones: 5, 9, 15, 8 -> 9.25.
        assert!((s.mean_overhead_s.unwrap() - 9.25).abs() < 1e-5);
        assert!(t_rel_late_share(&[result(30.0, false)], budget).is_err());
    }

    #[test]
    fn mean_and_population_std_over_seeds() {
        let m = mean_std(&[0.851, 0.838, 0.864]).unwrap();
        assert!((m.mean - 0.851).abs() < 1e-6);
        // Deviations -0, -0.013, +0.013: sqrt(2 * 0.013^2 / 3).
        assert!((m.std - (2.0f32 * 0.013 * 0.013 / 3.0).sqrt()).abs() < 1e-6);
        assert_eq!(mean_std(&[2.0]).unwrap().std, 0.0);
        assert!(mean_std(&[]).is_err());
    }

    #[test]
    fn seed_aggregate_combines_summaries() {
        let a = EvalSummary::from_results(&[result(15.0, true), result(30.0, false)], 20.0).unwrap();
        let b = EvalSummary::from_results(&[result(15.0, true), result(16.0, true)], 20.0).unwrap();
        let c = EvalSummary::from_results(&[result(30.0, false)], 20.0).unwrap();
        let agg = SeedAggregate::from_seeds(&[a, b, c]).unwrap();
        assert_eq!(agg.seeds, 3);
        assert!((agg.on_time_share.mean - 0.5).abs() < 1e-6, "(0.5 + 1 + 0) / 3");
        let late = agg.late_share.unwrap();
        assert_eq!(late.n, 2, "seed c completed nothing");
        assert_eq!(late.mean, 0.0);
    }
}
