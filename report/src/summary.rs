//! Per-stream summaries and their seed aggregates: one [`EvalSummary`] per
//! (task, condition, seed), judged against that task and seed's T1 budget;
//! mean +- std over seeds per (task, condition); and the PP-NoPP gap of
//! every planner condition. [`Summaries`] is also what `summary.json`
//! holds, so anyone can recompute a table without the episode log.
//!
//! ```
//! use lpnav_report::summary::Summaries;
//! use lpnav_report::synthetic::{self, SyntheticConfig};
//! use lpnav_report::{Condition, PlannerMode, Task, Variant};
//!
//! let records = synthetic::evaluation(&SyntheticConfig { episodes: 10, ..Default::default() });
//! let s = Summaries::compute(&records, 0.98).unwrap();
//! let ours = Condition::Planner { mode: PlannerMode::Odom, variant: Variant::Full };
//! let agg = s.aggregate(Task::OpenWall, ours).unwrap();
//! assert_eq!(agg.aggregate.seeds, 3);
//! assert!(s.gap(Task::OpenWall, ours).is_some());
//! ```
use std::collections::{BTreeMap, BTreeSet};

use lpnav_nav::metrics::{mean_std, EpisodeResult, EvalSummary, MeanStd, SeedAggregate};
use serde::{Deserialize, Serialize};

use crate::calibration::{calibrate, Calibration};
use crate::error::ReportError;
use crate::record::{Condition, EpisodeRecord, Task};

/// One condition on one task and seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedSummary {
    pub task: Task,
    pub condition: Condition,
    /// [`Condition::display`], for people reading the JSON.
    pub condition_name: String,
    pub seed: u64,
    pub summary: EvalSummary,
}

/// One condition on one task, mean +- std over its seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConditionAggregate {
    pub task: Task,
    pub condition: Condition,
    pub condition_name: String,
    pub seeds: Vec<u64>,
    pub aggregate: SeedAggregate,
}

/// The PP-NoPP gap on one seed: how much completion the planner loses
/// against the teacher it was distilled from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SeedGap {
    pub seed: u64,
    /// Completion share of [`crate::Variant::pp_reference`].
    pub reference_completion: f32,
    /// Completion share of the planner condition.
    pub planner_completion: f32,
    /// `reference_completion - planner_completion`, a fraction in [-1, 1].
    pub gap: f32,
}

/// The PP-NoPP gap of one planner condition on one task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AblationGap {
    pub task: Task,
    pub planner: Condition,
    pub reference: Condition,
    /// Seeds where both the planner and its reference ran.
    pub per_seed: Vec<SeedGap>,
    /// Mean +- std of the gap over those seeds; `None` when the reference
    /// never ran on a seed the planner ran on (the table shows "n/a").
    pub gap: Option<MeanStd>,
}

/// Everything the tables and figures are computed from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summaries {
    pub budget_quantile: f32,
    /// One per (task, seed), sorted.
    pub calibration: Vec<Calibration>,
    /// One per (task, condition, seed), sorted.
    pub per_seed: Vec<SeedSummary>,
    /// One per (task, condition), sorted.
    pub aggregates: Vec<ConditionAggregate>,
    /// One per (task, planner condition), sorted.
    pub gaps: Vec<AblationGap>,
}

/// Records grouped by (task, condition, seed), each group in episode order.
pub type Streams<'a> = BTreeMap<(Task, Condition, u64), Vec<&'a EpisodeRecord>>;

/// Groups `records` into streams, rejecting a repeated (task, condition,
/// seed, episode): counting an episode twice would bias every share.
pub fn group_streams(records: &[EpisodeRecord]) -> Result<Streams<'_>, ReportError> {
    if records.is_empty() {
        return Err(ReportError::NoRecords);
    }
    let mut seen = BTreeSet::new();
    let mut streams: Streams = BTreeMap::new();
    for r in records {
        if !seen.insert((r.task, r.condition, r.seed, r.episode)) {
            return Err(ReportError::DuplicateEpisode {
                task: r.task,
                condition: r.condition.display(),
                seed: r.seed,
                episode: r.episode,
            });
        }
        streams.entry((r.task, r.condition, r.seed)).or_default().push(r);
    }
    for stream in streams.values_mut() {
        stream.sort_by_key(|r| r.episode);
    }
    Ok(streams)
}

/// The PP-NoPP gap of `planner` on `task`: per seed, the completion share of
/// its teacher reference minus its own, then mean +- std over the seeds that
/// have both. `None` for a non-planner condition.
pub fn pp_nopp_gap(per_seed: &[SeedSummary], task: Task, planner: Condition) -> Option<AblationGap> {
    let Condition::Planner { variant, .. } = planner else { return None };
    let reference = variant.pp_reference();
    let completion = |condition: Condition, seed: u64| {
        per_seed
            .iter()
            .find(|s| s.task == task && s.condition == condition && s.seed == seed)
            .map(|s| s.summary.completion_share)
    };
    let per_seed: Vec<SeedGap> = per_seed
        .iter()
        .filter(|s| s.task == task && s.condition == planner)
        .filter_map(|s| {
            let reference_completion = completion(reference, s.seed)?;
            let planner_completion = s.summary.completion_share;
            Some(SeedGap {
                seed: s.seed,
                reference_completion,
                planner_completion,
                gap: reference_completion - planner_completion,
            })
        })
        .collect();
    let gap = mean_std(&per_seed.iter().map(|g| g.gap).collect::<Vec<_>>()).ok();
    Some(AblationGap { task, planner, reference, per_seed, gap })
}

impl Summaries {
    /// Calibrates, summarises every stream against its task and seed's
    /// budget, aggregates over seeds and computes the PP-NoPP gaps.
    pub fn compute(records: &[EpisodeRecord], budget_quantile: f32) -> Result<Summaries, ReportError> {
        let streams = group_streams(records)?;
        let calibration = calibrate(records, budget_quantile)?;
        let mut per_seed = Vec::with_capacity(streams.len());
        for (&(task, condition, seed), stream) in &streams {
            // calibrate() covers every (task, seed) present, so this only
            // fails if the two disagree about what is present.
            let cal = calibration.get(&(task, seed)).ok_or(ReportError::MissingCalibration { task, seed })?;
            let results: Vec<EpisodeResult> = stream.iter().map(|r| r.result).collect();
            let summary = EvalSummary::from_results(&results, cal.budget_m).map_err(ReportError::metrics(format!(
                "summary of {} on task {} seed {seed}",
                condition.display(),
                task.display()
            )))?;
            per_seed.push(SeedSummary { task, condition, condition_name: condition.display(), seed, summary });
        }
        let mut by_condition: BTreeMap<(Task, Condition), Vec<&SeedSummary>> = BTreeMap::new();
        for s in &per_seed {
            by_condition.entry((s.task, s.condition)).or_default().push(s);
        }
        let mut aggregates = Vec::with_capacity(by_condition.len());
        for ((task, condition), seeds) in by_condition {
            let summaries: Vec<EvalSummary> = seeds.iter().map(|s| s.summary).collect();
            let aggregate = SeedAggregate::from_seeds(&summaries).map_err(ReportError::metrics(format!(
                "seed aggregate of {} on task {}",
                condition.display(),
                task.display()
            )))?;
            aggregates.push(ConditionAggregate {
                task,
                condition,
                condition_name: condition.display(),
                seeds: seeds.iter().map(|s| s.seed).collect(),
                aggregate,
            });
        }
        let gaps = aggregates.iter().filter_map(|a| pp_nopp_gap(&per_seed, a.task, a.condition)).collect();
        Ok(Summaries { budget_quantile, calibration: calibration.into_values().collect(), per_seed, aggregates, gaps })
    }

    pub fn aggregate(&self, task: Task, condition: Condition) -> Option<&ConditionAggregate> {
        self.aggregates.iter().find(|a| a.task == task && a.condition == condition)
    }

    pub fn seed_summary(&self, task: Task, condition: Condition, seed: u64) -> Option<&SeedSummary> {
        self.per_seed.iter().find(|s| s.task == task && s.condition == condition && s.seed == seed)
    }

    pub fn calibration(&self, task: Task, seed: u64) -> Option<&Calibration> {
        self.calibration.iter().find(|c| c.task == task && c.seed == seed)
    }

    /// The PP-NoPP gap of a planner condition (None for other conditions or
    /// a planner that did not run on `task`).
    pub fn gap(&self, task: Task, planner: Condition) -> Option<&AblationGap> {
        self.gaps.iter().find(|g| g.task == task && g.planner == planner)
    }

    /// The tasks that have any record, in [`Task::ALL`] order.
    pub fn tasks(&self) -> Vec<Task> {
        Task::ALL.into_iter().filter(|&t| self.aggregates.iter().any(|a| a.task == t)).collect()
    }

    /// The seeds evaluated on `task`, ascending.
    pub fn seeds(&self, task: Task) -> Vec<u64> {
        self.calibration.iter().filter(|c| c.task == task).map(|c| c.seed).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{LabelControl, PlannerMode, Variant};
    use crate::testutil::{record, result};

    const DR: Condition = Condition::Planner { mode: PlannerMode::Dr, variant: Variant::Full };

    /// T1 on `seed` with successful d_eff 20..=29 (budget 28.82 at 98%).
    fn t1(seed: u64) -> Vec<EpisodeRecord> {
        (0..10).map(|i| record(Task::OpenWall, Condition::T1, seed, i, result(20.0 + i as f32, true))).collect()
    }

    #[test]
    fn on_time_and_late_shares_use_the_seed_budget() {
        // Budget on seed 0: h = 9 * 0.98 = 8.82 -> 28.82 m.
        let mut recs = t1(0);
        let planner = [
            result(25.0, true),  // on time
            result(28.8, true),  // on time, just inside
            result(28.9, true),  // late: just over the budget
            result(40.0, true),  // late
            result(40.0, false), // not reached
        ];
        for (i, r) in planner.into_iter().enumerate() {
            recs.push(record(Task::OpenWall, DR, 0, i as u32, r));
        }
        // Reached only after a failed first approach: completed but late.
        let mut second = result(22.0, true);
        second.reached_first_approach = false;
        recs.push(record(Task::OpenWall, DR, 0, 5, second));
        let s = Summaries::compute(&recs, 0.98).unwrap();
        let dr = s.seed_summary(Task::OpenWall, DR, 0).unwrap().summary;
        assert!((dr.budget_m - 28.82).abs() < 1e-4);
        assert_eq!(dr.episodes, 6);
        assert!((dr.on_time_share - 2.0 / 6.0).abs() < 1e-6, "{}", dr.on_time_share);
        // Completed: 5 of 6; late among them: 28.9, 40, second approach.
        assert!((dr.late_share.unwrap() - 3.0 / 5.0).abs() < 1e-6);
        assert!((dr.completion_share - 5.0 / 6.0).abs() < 1e-6);
    }

    #[test]
    fn aggregates_average_over_seeds() {
        let mut recs = t1(0);
        recs.extend(t1(1));
        // Seed 0: 1 of 2 on time; seed 1: 2 of 2.
        recs.push(record(Task::OpenWall, DR, 0, 0, result(21.0, true)));
        recs.push(record(Task::OpenWall, DR, 0, 1, result(21.0, false)));
        recs.push(record(Task::OpenWall, DR, 1, 0, result(21.0, true)));
        recs.push(record(Task::OpenWall, DR, 1, 1, result(22.0, true)));
        let s = Summaries::compute(&recs, 0.98).unwrap();
        let agg = &s.aggregate(Task::OpenWall, DR).unwrap();
        assert_eq!(agg.seeds, vec![0, 1]);
        assert!((agg.aggregate.on_time_share.mean - 0.75).abs() < 1e-6);
        assert!((agg.aggregate.on_time_share.std - 0.25).abs() < 1e-6);
        assert_eq!(s.tasks(), vec![Task::OpenWall]);
        assert_eq!(s.seeds(Task::OpenWall), vec![0, 1]);
    }

    #[test]
    fn pp_nopp_gap_is_reference_minus_planner_completion_per_seed() {
        let wp = Condition::Planner { mode: PlannerMode::Dr, variant: Variant::WaypointOnly };
        let wp_ref = Condition::Teacher { control: LabelControl::WaypointOnly, safety_filter: true };
        assert_eq!(Variant::WaypointOnly.pp_reference(), wp_ref);
        let mut recs = t1(0);
        recs.extend(t1(1));
        // Reference completes 4/4 on seed 0 and 3/4 on seed 1.
        for i in 0..4 {
            recs.push(record(Task::OpenWall, wp_ref, 0, i, result(22.0, true)));
            recs.push(record(Task::OpenWall, wp_ref, 1, i, result(22.0, i != 3)));
        }
        // Planner completes 2/4 on seed 0 and 3/4 on seed 1.
        for i in 0..4 {
            recs.push(record(Task::OpenWall, wp, 0, i, result(22.0, i < 2)));
            recs.push(record(Task::OpenWall, wp, 1, i, result(22.0, i < 3)));
        }
        // DR Full has no reference run (T1 is its reference: present).
        recs.push(record(Task::OpenWall, DR, 0, 0, result(22.0, false)));
        let s = Summaries::compute(&recs, 0.98).unwrap();
        let g = s.gap(Task::OpenWall, wp).unwrap();
        assert_eq!(g.reference, wp_ref);
        assert_eq!(g.per_seed.len(), 2);
        assert!((g.per_seed[0].gap - 0.5).abs() < 1e-6);
        assert!(g.per_seed[1].gap.abs() < 1e-6);
        let gap = g.gap.unwrap();
        assert!((gap.mean - 0.25).abs() < 1e-6 && (gap.std - 0.25).abs() < 1e-6);
        // The Full reference is T1 itself: 100% completion vs 0% on seed 0.
        assert!((s.gap(Task::OpenWall, DR).unwrap().gap.unwrap().mean - 1.0).abs() < 1e-6);
        assert!(s.gap(Task::OpenWall, Condition::R1).is_none());

        // No safety filter: its reference (teacher without filter) is absent.
        let nsf = Condition::Planner { mode: PlannerMode::Dr, variant: Variant::NoSafetyFilter };
        recs.push(record(Task::OpenWall, nsf, 0, 0, result(22.0, true)));
        let s = Summaries::compute(&recs, 0.98).unwrap();
        let g = s.gap(Task::OpenWall, nsf).unwrap();
        assert!(g.per_seed.is_empty() && g.gap.is_none());
    }

    #[test]
    fn duplicate_episodes_are_rejected_by_name() {
        let mut recs = t1(0);
        recs.push(recs[3].clone());
        let err = Summaries::compute(&recs, 0.98).unwrap_err();
        assert!(matches!(err, ReportError::DuplicateEpisode { episode: 3, seed: 0, .. }), "{err:?}");
        assert!(err.to_string().contains("T1 Teacher (PP)"));
        assert!(matches!(Summaries::compute(&[], 0.98), Err(ReportError::NoRecords)));
    }
}
