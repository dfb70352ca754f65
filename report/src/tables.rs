//! The paper's tables as markdown: Table II (main conditions per task,
//! mean ± std over seeds, plus SPL and the BARN score), the T1 calibration
//! table, and Table III (open-wall route-control ablations with the PP–NoPP
//! gap). Bold marks the best *displayed* mean of each column within a block,
//! as in the paper: values that print the same tie, and all tied cells are
//! bold.
//!
//! ```
//! use lpnav_report::summary::Summaries;
//! use lpnav_report::synthetic::{self, SyntheticConfig};
//! use lpnav_report::tables::{table2_markdown, table3_markdown};
//!
//! let records = synthetic::evaluation(&SyntheticConfig { episodes: 10, ..Default::default() });
//! let s = Summaries::compute(&records, 0.98).unwrap();
//! assert!(table2_markdown(&s).contains("| Open wall | R1 Backbone-only |"));
//! assert!(table3_markdown(&s).contains("Key-goal-only control"));
//! ```
use std::fmt::Write;

use lpnav_nav::metrics::MeanStd;

use crate::record::{Condition, PlannerMode, Task, Variant};
use crate::summary::Summaries;

/// The method rows of Table II, in order (T1 is calibration only).
pub const TABLE2_CONDITIONS: [Condition; 3] = [
    Condition::R1,
    Condition::Planner { mode: PlannerMode::Dr, variant: Variant::Full },
    Condition::Planner { mode: PlannerMode::Odom, variant: Variant::Full },
];

/// The task Table III is evaluated on (paper III-C: the open wall, where
/// avoidance and goal recovery are easiest to tell apart).
pub const TABLE3_TASK: Task = Task::OpenWall;

/// Which direction of a column is better.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Better {
    Higher,
    Lower,
}

/// One table cell: its text and the displayed mean it is ranked by (None:
/// "n/a", never best).
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    pub text: String,
    pub rank: Option<f64>,
}

impl Cell {
    fn na() -> Cell {
        Cell { text: "n/a".into(), rank: None }
    }
    /// A cell whose rank is the number its text starts with, so ranking
    /// uses exactly the rounding the reader sees.
    fn ranked(text: String) -> Cell {
        let lead: String =
            text.chars().take_while(|c| c.is_ascii_digit() || *c == '.' || *c == '-' || *c == '+').collect();
        Cell { rank: lead.parse().ok(), text }
    }
}

/// For each row, whether it holds the best rank of the column (ties all
/// marked). A column with fewer than two ranked rows marks nothing: with
/// nothing to compare against, bold would claim more than it shows.
pub fn best_rows(ranks: &[Option<f64>], better: Better) -> Vec<bool> {
    let ranked: Vec<f64> = ranks.iter().flatten().copied().collect();
    if ranked.len() < 2 {
        return vec![false; ranks.len()];
    }
    let best = match better {
        Better::Higher => ranked.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        Better::Lower => ranked.iter().copied().fold(f64::INFINITY, f64::min),
    };
    ranks.iter().map(|r| *r == Some(best)).collect()
}

/// A fixed-decimals number without a "-0.0" (a tiny negative gap that
/// rounds to zero is zero to the reader).
fn fixed(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

/// A share as a percentage with one decimal and its spread: "91.9±2.1".
pub fn percent_pm(m: &MeanStd) -> String {
    format!("{}±{}", fixed(f64::from(m.mean) * 100.0, 1), fixed(f64::from(m.std) * 100.0, 1))
}

/// A share as a percentage with one decimal: "91.9".
pub fn percent(share: f32) -> String {
    fixed(f64::from(share) * 100.0, 1)
}

/// A mean overhead with its sign: "+6.1s".
pub fn overhead(seconds: f32) -> String {
    let s = fixed(f64::from(seconds), 1);
    if s.starts_with('-') {
        format!("{s}s")
    } else {
        format!("+{s}s")
    }
}

/// A [0, 1] score with three decimals and its spread: "0.812±0.010".
pub fn fraction_pm(m: &MeanStd) -> String {
    format!("{}±{}", fixed(f64::from(m.mean), 3), fixed(f64::from(m.std), 3))
}

/// Renders one block of rows, bolding the best cell of each column.
fn push_block(out: &mut String, lead: &[String], rows: &[Vec<Cell>], better: &[Better]) {
    let bold: Vec<Vec<bool>> =
        (0..better.len()).map(|c| best_rows(&rows.iter().map(|r| r[c].rank).collect::<Vec<_>>(), better[c])).collect();
    for (i, row) in rows.iter().enumerate() {
        out.push('|');
        out.push_str(&format!(" {} |", lead[i]));
        for (c, cell) in row.iter().enumerate() {
            if bold[c][i] {
                let _ = write!(out, " **{}** |", cell.text);
            } else {
                let _ = write!(out, " {} |", cell.text);
            }
        }
        out.push('\n');
    }
}

fn header(out: &mut String, names: &[&str], text_columns: usize) {
    let _ = writeln!(out, "| {} |", names.join(" | "));
    let rules: Vec<&str> = (0..names.len()).map(|i| if i < text_columns { ":---" } else { ":---:" }).collect();
    let _ = writeln!(out, "|{}|", rules.join("|"));
}

fn seed_list(seeds: &[u64]) -> String {
    seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(", ")
}

/// "500 episodes per seed", or a range when streams differ in length.
fn episodes_note(s: &Summaries, keep: impl Fn(Task, Condition) -> bool) -> String {
    let n: Vec<usize> = s.per_seed.iter().filter(|p| keep(p.task, p.condition)).map(|p| p.summary.episodes).collect();
    match (n.iter().min(), n.iter().max()) {
        (Some(lo), Some(hi)) if lo == hi => format!("{lo} episodes per seed"),
        (Some(lo), Some(hi)) => format!("{lo}–{hi} episodes per seed"),
        _ => "no episodes".into(),
    }
}

/// Table II: per task block, the method rows present; T-rel. on-time / Δt,
/// any brush, contact brush, hard collision (percent, mean ± std over
/// seeds), SPL and BARN score (fractions).
pub fn table2_markdown(s: &Summaries) -> String {
    let mut out = String::new();
    let seeds: Vec<u64> = {
        let mut v: Vec<u64> = s.calibration.iter().map(|c| c.seed).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let _ = writeln!(
        out,
        "**Table II.** Navigation quality per task. Percentage columns are mean ± std over seeds {{{}}} ({}); \
         the timing column reports T-rel. on-time arrival (first approach within the task/seed T1-calibrated \
         budget, {:.0}% quantile of d_eff) with the mean overhead Δt = T_ep − T0 of the episodes that reached \
         the goal. SPL and BARN score are fractions (BARN ≤ 0.5). Bold marks the best displayed mean within \
         each task block.\n",
        seed_list(&seeds),
        episodes_note(s, |_, c| TABLE2_CONDITIONS.contains(&c)),
        s.budget_quantile * 100.0,
    );
    header(
        &mut out,
        &["Task", "Method", "T-rel. on-time / Δt", "Any brush", "Contact brush", "Hard coll.", "SPL", "BARN score"],
        2,
    );
    let better = [Better::Higher, Better::Lower, Better::Lower, Better::Lower, Better::Higher, Better::Higher];
    let mut any = false;
    for task in Task::ALL {
        let rows: Vec<(Condition, Vec<Cell>)> = TABLE2_CONDITIONS
            .iter()
            .filter_map(|&c| s.aggregate(task, c).map(|a| (c, &a.aggregate)))
            .map(|(c, a)| {
                let dt = a.mean_overhead_s.map_or_else(|| "n/a".to_string(), |m| overhead(m.mean));
                let cells = vec![
                    Cell::ranked(format!("{} / {dt}", percent_pm(&a.on_time_share))),
                    Cell::ranked(percent_pm(&a.any_brush_share)),
                    Cell::ranked(percent_pm(&a.contact_brush_share)),
                    Cell::ranked(percent_pm(&a.hard_collision_share)),
                    Cell::ranked(fraction_pm(&a.mean_spl)),
                    Cell::ranked(fraction_pm(&a.mean_barn_score)),
                ];
                (c, cells)
            })
            .collect();
        if rows.is_empty() {
            continue;
        }
        any = true;
        let lead: Vec<String> = rows
            .iter()
            .enumerate()
            .map(|(i, (c, _))| format!("{} | {}", if i == 0 { task.display() } else { "" }, c.display()))
            .collect();
        let cells: Vec<Vec<Cell>> = rows.into_iter().map(|(_, cells)| cells).collect();
        push_block(&mut out, &lead, &cells, &better);
    }
    if !any {
        out.push_str("\n_No R1 or planner (Full) episodes were evaluated._\n");
    }
    out
}

/// The T1 calibration: per task and seed, the on-time budget in metres and
/// in seconds at the mean commanded speed, next to the nominal T0 and the
/// T1 success share.
pub fn calibration_markdown(s: &Summaries) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "**T1 calibration.** On-time budget = {:.0}% quantile of d_eff = T_ep · v_cmd over the successful \
         T1 Teacher (PP) episodes of each task and seed; in seconds at the mean v_cmd of those episodes.\n",
        s.budget_quantile * 100.0
    );
    header(
        &mut out,
        &["Task", "Seed", "T1 episodes", "T1 success", "Budget (m)", "Budget (s)", "Mean v_cmd (m/s)", "Mean T0 (s)"],
        2,
    );
    for c in &s.calibration {
        if c.t1_successes == 0 {
            let _ = writeln!(
                out,
                "| {} | {} | {} | 0% | n/a: T1 never succeeded, so no episode counts as on time | n/a | {:.2} | {:.1} |",
                c.task.display(),
                c.seed,
                c.t1_episodes,
                c.mean_commanded_speed_mps,
                c.mean_t0_s
            );
            continue;
        }
        let _ = writeln!(
            out,
            "| {} | {} | {} | {}% | {:.2} | {:.1} | {:.2} | {:.1} |",
            c.task.display(),
            c.seed,
            c.t1_episodes,
            percent(c.t1_success_share()),
            c.budget_m,
            c.budget_s,
            c.mean_commanded_speed_mps,
            c.mean_t0_s
        );
    }
    out
}

/// Table III: open wall only; per mode block (DR, Odom) the variants
/// present, with T-rel. on-time, T-rel. late, any brush, hard collision and
/// the PP–NoPP gap, means over seeds in percent.
pub fn table3_markdown(s: &Summaries) -> String {
    let task = TABLE3_TASK;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "**Table III.** {} route-control ablation over seeds {{{}}} ({}). T-rel. on-time uses the budget of \
         Table II; T-rel. late is the share of completed episodes that did not arrive on time; PP–NoPP gap \
         is the completion share of the variant's teacher (PP) reference minus the planner-free (NoPP) \
         completion, same seed, in percentage points (n/a: reference not evaluated). Means over seeds; bold \
         marks the best mean within each mode block.\n",
        task.display(),
        seed_list(&s.seeds(task)),
        episodes_note(s, |t, c| t == task && matches!(c, Condition::Planner { .. })),
    );
    header(
        &mut out,
        &["Mode", "Variant", "T-rel. on-time", "T-rel. late", "Any brush", "Hard coll.", "PP–NoPP gap"],
        2,
    );
    let better = [Better::Higher, Better::Lower, Better::Lower, Better::Lower, Better::Lower];
    let mut any = false;
    for mode in [PlannerMode::Dr, PlannerMode::Odom] {
        let mut lead = Vec::new();
        let mut rows = Vec::new();
        for variant in Variant::ALL {
            let condition = Condition::Planner { mode, variant };
            let Some(agg) = s.aggregate(task, condition) else { continue };
            let a = &agg.aggregate;
            let gap = s.gap(task, condition).and_then(|g| g.gap);
            rows.push(vec![
                Cell::ranked(percent(a.on_time_share.mean)),
                a.late_share.map_or_else(Cell::na, |m| Cell::ranked(percent(m.mean))),
                Cell::ranked(percent(a.any_brush_share.mean)),
                Cell::ranked(percent(a.hard_collision_share.mean)),
                gap.map_or_else(Cell::na, |m| Cell::ranked(percent(m.mean))),
            ]);
            lead.push(format!("{} | {}", mode.display(), variant.display()));
        }
        if !rows.is_empty() {
            any = true;
            push_block(&mut out, &lead, &rows, &better);
        }
    }
    if !any {
        let _ = writeln!(out, "\n_No {} planner episodes were evaluated._", task.display().to_lowercase());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{EpisodeRecord, LabelControl};
    use crate::testutil::{record, result};

    const DR: Condition = Condition::Planner { mode: PlannerMode::Dr, variant: Variant::Full };
    const ODOM: Condition = Condition::Planner { mode: PlannerMode::Odom, variant: Variant::Full };

    #[test]
    fn best_rows_respects_direction_and_ties() {
        let r = [Some(38.3), Some(85.1), Some(91.9)];
        assert_eq!(best_rows(&r, Better::Higher), vec![false, false, true]);
        assert_eq!(best_rows(&r, Better::Lower), vec![true, false, false]);
        let tie = [Some(0.1), Some(0.2), Some(0.1)];
        assert_eq!(best_rows(&tie, Better::Lower), vec![true, false, true]);
        assert_eq!(best_rows(&[None, Some(1.0), Some(2.0)], Better::Lower), vec![false, true, false]);
        assert_eq!(best_rows(&[Some(1.0), None], Better::Higher), vec![false, false], "one ranked row: no bold");
    }

    #[test]
    fn number_formats() {
        let m = MeanStd { mean: 0.919, std: 0.021, n: 3 };
        assert_eq!(percent_pm(&m), "91.9±2.1");
        assert_eq!(overhead(6.12), "+6.1s");
        assert_eq!(overhead(-0.44), "-0.4s");
        assert_eq!(percent(-0.0004), "0.0", "no negative zero");
        assert_eq!(percent(-0.001), "-0.1");
        assert_eq!(fraction_pm(&MeanStd { mean: 0.8125, std: 0.0104, n: 3 }), "0.812±0.010");
        let c = Cell::ranked("91.9±2.1 / +6.1s".into());
        assert_eq!(c.rank, Some(91.9));
        assert_eq!(Cell::ranked("-0.1".into()).rank, Some(-0.1));
    }

    /// `n` episodes of `condition` on seed 0 of `task`, the first `k`
    /// flagged by `flag`.
    fn stream(
        task: Task,
        condition: Condition,
        n: u32,
        k: u32,
        flag: fn(&mut lpnav_nav::metrics::EpisodeResult),
    ) -> Vec<EpisodeRecord> {
        (0..n)
            .map(|i| {
                let mut r = result(22.0, true);
                if i < k {
                    flag(&mut r);
                }
                record(task, condition, 0, i, r)
            })
            .collect()
    }

    fn row<'a>(md: &'a str, needle: &str) -> Vec<&'a str> {
        let line = md.lines().find(|l| l.contains(needle)).unwrap_or_else(|| panic!("no row {needle} in\n{md}"));
        line.split('|').map(str::trim).collect()
    }

    #[test]
    fn table2_bolds_the_best_cell_per_column_and_block() {
        let brush = |r: &mut lpnav_nav::metrics::EpisodeResult| {
            r.any_brush = true;
            r.contact_brush = true;
        };
        let late = |r: &mut lpnav_nav::metrics::EpisodeResult| {
            r.episode_time_s = 45.0;
            r.d_eff_m = 90.0;
            r.spl = 0.5;
        };
        let mut recs = stream(Task::OpenWall, Condition::T1, 10, 0, brush);
        // R1: most brushes and the most late arrivals; DR: fewest brushes;
        // Odom: best on-time.
        recs.extend(stream(Task::OpenWall, Condition::R1, 10, 7, brush));
        recs.extend(stream(Task::OpenWall, DR, 10, 1, brush));
        recs.extend(stream(Task::OpenWall, ODOM, 10, 4, brush));
        for r in recs.iter_mut() {
            let late_count = match r.condition {
                Condition::R1 => 6,
                c if c == DR => 2,
                _ => 0,
            };
            if r.condition != Condition::T1 && r.episode >= 10 - late_count {
                late(&mut r.result);
            }
        }
        let s = Summaries::compute(&recs, 0.98).unwrap();
        let md = table2_markdown(&s);
        let r1 = row(&md, "R1 Backbone-only");
        let dr = row(&md, "Ours (DR) NoPP");
        let odom = row(&md, "Ours (Odom) NoPP");
        // Columns: "", task, method, on-time, any, contact, hard, spl, barn, "".
        assert_eq!(r1[1], "Open wall");
        assert_eq!(dr[1], "");
        assert!(odom[3].starts_with("**100.0±0.0 / "), "{md}");
        assert!(!dr[3].starts_with("**") && !r1[3].starts_with("**"));
        assert_eq!(dr[4], "**10.0±0.0**", "lower brush is better: {md}");
        assert_eq!(r1[4], "70.0±0.0");
        assert_eq!(dr[5], "**10.0±0.0**");
        // Nobody collided: all tie at 0.0 and all are bold.
        assert!(r1[6] == "**0.0±0.0**" && dr[6] == "**0.0±0.0**" && odom[6] == "**0.0±0.0**");
        assert!(odom[7].starts_with("**") && odom[8].starts_with("**"), "SPL/BARN: higher is better");
        assert!(!md.contains("T1 Teacher (PP) |"), "T1 is not a method row");
        let cal = calibration_markdown(&s);
        assert!(cal.contains("| Open wall | 0 | 10 | 100.0% | 22.00 | 11.0 | 2.00 | 10.0 |"), "{cal}");
    }

    #[test]
    fn table3_gap_and_bold_per_mode_block() {
        let kg = Condition::Planner { mode: PlannerMode::Dr, variant: Variant::KeyGoalOnly };
        let kg_ref = Condition::Teacher { control: LabelControl::KeyGoalOnly, safety_filter: true };
        let fail = |r: &mut lpnav_nav::metrics::EpisodeResult| {
            r.reached = false;
            r.reached_first_approach = false;
            r.any_brush = true;
        };
        let mut recs = stream(Task::OpenWall, Condition::T1, 10, 0, fail);
        recs.extend(stream(Task::OpenWall, DR, 10, 1, fail));
        recs.extend(stream(Task::OpenWall, kg, 10, 7, fail));
        recs.extend(stream(Task::OpenWall, kg_ref, 10, 2, fail));
        recs.extend(stream(Task::OpenWall, ODOM, 10, 0, fail));
        let s = Summaries::compute(&recs, 0.98).unwrap();
        let md = table3_markdown(&s);
        let full = row(&md, "DR | Full");
        let key = row(&md, "DR | Key-goal-only control");
        // Gap: Full 100 - 90 = 10; key-goal-only 80 - 30 = 50.
        assert_eq!(full[7], "**10.0**", "{md}");
        assert_eq!(key[7], "50.0");
        assert_eq!(full[3], "**90.0**");
        assert_eq!(key[5], "70.0");
        assert_eq!(full[5], "**10.0**");
        // Odom is its own block: a single row has nothing to beat.
        let odom = row(&md, "Odom | Full");
        assert_eq!(odom[3], "100.0");
        assert_eq!(odom[7], "0.0");
        assert!(!md.contains("Indoor"));
    }

    #[test]
    fn missing_reference_shows_na() {
        let nsf = Condition::Planner { mode: PlannerMode::Odom, variant: Variant::NoSafetyFilter };
        let mut recs = stream(Task::OpenWall, Condition::T1, 4, 0, |_| {});
        recs.extend(stream(Task::OpenWall, nsf, 4, 0, |_| {}));
        recs.extend(stream(Task::OpenWall, ODOM, 4, 0, |_| {}));
        let s = Summaries::compute(&recs, 0.98).unwrap();
        let md = table3_markdown(&s);
        assert_eq!(row(&md, "No safety filter")[7], "n/a");
        assert_eq!(row(&md, "Odom | Full")[7], "0.0");
    }
}
