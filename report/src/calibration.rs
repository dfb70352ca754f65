//! The T1 on-time calibration (paper III-B): per task and seed, the budget
//! is a quantile (98%) of d_eff = T_ep v_cmd over the *successful* T1
//! (teacher, planner-present) episodes of that same task and seed. Every
//! other condition on that task and seed is then judged against it, so a
//! seed with harder layouts gets a longer budget instead of penalising every
//! method on it.
//!
//! ```
//! use lpnav_report::calibration::calibrate;
//! use lpnav_report::synthetic::{self, SyntheticConfig};
//!
//! let records = synthetic::evaluation(&SyntheticConfig { episodes: 10, ..Default::default() });
//! let cal = calibrate(&records, 0.98).unwrap();
//! let c = &cal[&(lpnav_report::Task::OpenWall, 0)];
//! assert!(c.budget_m > 0.0 && c.budget_s > 0.0);
//! ```
use std::collections::BTreeMap;

use lpnav_nav::metrics::{on_time_budget, EpisodeResult};
use serde::{Deserialize, Serialize};

use crate::error::ReportError;
use crate::record::{Condition, EpisodeRecord, Task};

/// The on-time budget of one task and seed and what it was derived from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub task: Task,
    pub seed: u64,
    /// The quantile of d_eff the budget is.
    pub quantile: f32,
    /// The budget as an effective distance, m.
    pub budget_m: f32,
    /// Mean v_cmd over the T1 episodes, m/s.
    pub mean_commanded_speed_mps: f32,
    /// The budget as a time at the mean v_cmd, s (the paper quotes the
    /// window this way: "about 25-26 s for the open-wall task").
    pub budget_s: f32,
    /// Mean T0 = L_obj / v_cmd over the T1 episodes, s: the nominal
    /// best-path time the budget is compared with.
    pub mean_t0_s: f32,
    pub t1_episodes: usize,
    pub t1_successes: usize,
}

impl Calibration {
    /// Share of T1 episodes that succeeded, in [0, 1].
    pub fn t1_success_share(&self) -> f32 {
        if self.t1_episodes == 0 {
            0.0
        } else {
            self.t1_successes as f32 / self.t1_episodes as f32
        }
    }

    /// Calibrates one task and seed from its T1 episodes' results.
    pub fn from_t1(task: Task, seed: u64, t1: &[EpisodeResult], quantile: f32) -> Result<Calibration, ReportError> {
        if !(0.0..=1.0).contains(&quantile) {
            return Err(ReportError::BadQuantile(quantile));
        }
        if t1.is_empty() {
            return Err(ReportError::MissingCalibration { task, seed });
        }
        let successes = t1.iter().filter(|r| r.success()).count();
        // No T1 success (a body that cannot walk the route, e.g. a G1 under
        // an undertrained backbone): there is no budget to be on time
        // within, so the budget is 0 m and every T-rel on-time is 0. The
        // calibration table says so rather than the report failing.
        let budget_m = if successes == 0 {
            0.0
        } else {
            on_time_budget(t1, quantile).map_err(ReportError::metrics(format!(
                "on-time budget of T1 Teacher (PP) on task {} seed {seed}",
                task.display()
            )))?
        };
        let n = t1.len() as f64;
        let mean = |f: fn(&EpisodeResult) -> f32| (t1.iter().map(|r| f64::from(f(r))).sum::<f64>() / n) as f32;
        let v = mean(|r| r.commanded_speed_mps);
        Ok(Calibration {
            task,
            seed,
            quantile,
            budget_m,
            mean_commanded_speed_mps: v,
            budget_s: if v > 0.0 { budget_m / v } else { f32::NAN },
            mean_t0_s: mean(|r| r.t0_s),
            t1_episodes: t1.len(),
            t1_successes: successes,
        })
    }
}

/// Calibrates every (task, seed) that appears anywhere in `records`: a
/// condition evaluated on a task and seed without T1 episodes cannot be
/// scored, so that is an error naming the task and seed rather than a
/// silently missing row.
pub fn calibrate(records: &[EpisodeRecord], quantile: f32) -> Result<BTreeMap<(Task, u64), Calibration>, ReportError> {
    let mut t1: BTreeMap<(Task, u64), Vec<EpisodeResult>> = BTreeMap::new();
    for r in records {
        let stream = t1.entry((r.task, r.seed)).or_default();
        if r.condition == Condition::T1 {
            stream.push(r.result);
        }
    }
    t1.into_iter()
        .map(|((task, seed), results)| Ok(((task, seed), Calibration::from_t1(task, seed, &results, quantile)?)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{record, result};

    #[test]
    fn budget_is_the_quantile_of_successful_t1_d_eff() {
        // Successful d_eff 20, 22, ..., 38 (10 values) and two failures far
        // above: h = 9 * 0.98 = 8.82, so 36 + 0.82 * (38 - 36) = 37.64.
        let mut recs: Vec<EpisodeRecord> =
            (0..10).map(|i| record(Task::OpenWall, Condition::T1, 1, i, result(20.0 + 2.0 * i as f32, true))).collect();
        recs.push(record(Task::OpenWall, Condition::T1, 1, 10, result(90.0, false)));
        recs.push(record(Task::OpenWall, Condition::T1, 1, 11, result(95.0, false)));
        // Another condition on the same task and seed must not move the budget.
        recs.push(record(Task::OpenWall, Condition::R1, 1, 0, result(60.0, true)));
        let cal = calibrate(&recs, 0.98).unwrap();
        let c = cal[&(Task::OpenWall, 1)];
        assert!((c.budget_m - 37.64).abs() < 1e-4, "{}", c.budget_m);
        assert_eq!((c.t1_episodes, c.t1_successes), (12, 10));
        assert!((c.t1_success_share() - 10.0 / 12.0).abs() < 1e-6);
        // testutil results run at v_cmd = 2 m/s with T0 = 10 s.
        assert!((c.budget_s - 37.64 / 2.0).abs() < 1e-4);
        assert!((c.mean_t0_s - 10.0).abs() < 1e-6);
    }

    #[test]
    fn each_task_and_seed_gets_its_own_budget() {
        let recs = vec![
            record(Task::OpenWall, Condition::T1, 0, 0, result(20.0, true)),
            record(Task::OpenWall, Condition::T1, 1, 0, result(30.0, true)),
            record(Task::Indoor, Condition::T1, 0, 0, result(40.0, true)),
        ];
        let cal = calibrate(&recs, 0.98).unwrap();
        assert_eq!(cal.len(), 3);
        assert_eq!(cal[&(Task::OpenWall, 0)].budget_m, 20.0);
        assert_eq!(cal[&(Task::OpenWall, 1)].budget_m, 30.0);
        assert_eq!(cal[&(Task::Indoor, 0)].budget_m, 40.0);
    }

    #[test]
    fn missing_or_failed_t1_names_task_and_seed() {
        let recs = vec![
            record(Task::OpenWall, Condition::T1, 0, 0, result(20.0, true)),
            record(Task::Indoor, Condition::R1, 2, 0, result(20.0, true)),
        ];
        let err = calibrate(&recs, 0.98).unwrap_err();
        assert!(matches!(err, ReportError::MissingCalibration { task: Task::Indoor, seed: 2 }), "{err:?}");
        let text = err.to_string();
        assert!(text.contains("Indoor") && text.contains("seed 2"), "{text}");

        // A T1 that never succeeded gives a zero budget (nothing is on time)
        // and the table reports its 0% success, instead of no report at all.
        let recs = vec![record(Task::OpenWall, Condition::T1, 1, 0, result(20.0, false))];
        let cal = calibrate(&recs, 0.98).expect("calibrates");
        let c = &cal[&(Task::OpenWall, 1)];
        assert_eq!((c.budget_m, c.t1_successes, c.t1_episodes), (0.0, 0, 1));

        assert!(matches!(calibrate(&recs, 1.5), Err(ReportError::BadQuantile(_))));
    }
}
