//! `episodes.csv`: one row per episode record with every field of its
//! [`EpisodeResult`] and what the report derived from it (success, the
//! task/seed budget, on-time, late, BARN score), so a spreadsheet or pandas
//! can recompute any table. Written by hand (RFC 4180 quoting) because the
//! workspace has no CSV crate and the format is small.
//!
//! ```
//! use lpnav_report::csv::csv_field;
//!
//! assert_eq!(csv_field("Ours (DR) NoPP"), "Ours (DR) NoPP");
//! assert_eq!(csv_field("g1, \"lab\""), "\"g1, \"\"lab\"\"\"");
//! ```
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fmt::Write;

use lpnav_nav::metrics::EpisodeResult;

use crate::calibration::Calibration;
use crate::error::ReportError;
use crate::record::{EpisodeRecord, Task};

/// The header, in the stable column order of every row.
pub const EPISODE_CSV_COLUMNS: [&str; 25] = [
    "task",
    "condition",
    "condition_key",
    "seed",
    "episode",
    "body",
    "reached",
    "reached_first_approach",
    "episode_time_s",
    "path_length_m",
    "objective_length_m",
    "commanded_speed_mps",
    "t0_s",
    "d_eff_m",
    "overhead_s",
    "sustained_braking",
    "contact_brush",
    "any_brush",
    "hard_collision",
    "spl",
    "success",
    "budget_m",
    "on_time",
    "late",
    "barn_score",
];

/// Quotes a field when it holds a comma, a quote, a line break or edge
/// whitespace (which some readers would trim); quotes inside are doubled.
pub fn csv_field(s: &str) -> Cow<'_, str> {
    let needs = s.contains([',', '"', '\n', '\r']) || s.starts_with(' ') || s.ends_with(' ');
    if needs {
        Cow::Owned(format!("\"{}\"", s.replace('"', "\"\"")))
    } else {
        Cow::Borrowed(s)
    }
}

/// One row's fields, in [`EPISODE_CSV_COLUMNS`] order.
fn row_fields(r: &EpisodeRecord, budget_m: f32) -> Vec<String> {
    let e: &EpisodeResult = &r.result;
    let on_time = e.on_time(budget_m);
    // Late as T-rel late counts it: reached, but not on time.
    let late = e.reached && !on_time;
    vec![
        r.task.key().to_string(),
        r.condition.display(),
        r.condition.key(),
        r.seed.to_string(),
        r.episode.to_string(),
        r.body.clone(),
        e.reached.to_string(),
        e.reached_first_approach.to_string(),
        e.episode_time_s.to_string(),
        e.path_length_m.to_string(),
        e.objective_length_m.to_string(),
        e.commanded_speed_mps.to_string(),
        e.t0_s.to_string(),
        e.d_eff_m.to_string(),
        e.overhead_s.to_string(),
        e.sustained_braking.to_string(),
        e.contact_brush.to_string(),
        e.any_brush.to_string(),
        e.hard_collision.to_string(),
        e.spl.to_string(),
        e.success().to_string(),
        budget_m.to_string(),
        on_time.to_string(),
        late.to_string(),
        e.barn_score().to_string(),
    ]
}

/// The CSV text: a header and one row per record, in record order. Every
/// record's task and seed must be calibrated.
pub fn episodes_csv(
    records: &[EpisodeRecord],
    calibration: &BTreeMap<(Task, u64), Calibration>,
) -> Result<String, ReportError> {
    let mut out = String::with_capacity(records.len() * 200);
    out.push_str(&EPISODE_CSV_COLUMNS.join(","));
    out.push('\n');
    for r in records {
        let cal =
            calibration.get(&(r.task, r.seed)).ok_or(ReportError::MissingCalibration { task: r.task, seed: r.seed })?;
        let fields = row_fields(r, cal.budget_m);
        let line: Vec<Cow<str>> = fields.iter().map(|f| csv_field(f)).collect();
        let _ = writeln!(out, "{}", line.join(","));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::calibrate;
    use crate::record::{Condition, PlannerMode, Variant};
    use crate::testutil::{record, result};

    /// Splits one CSV line, honouring quotes (enough for the test rows).
    fn split(line: &str) -> Vec<String> {
        let mut fields = vec![String::new()];
        let mut quoted = false;
        let mut chars = line.chars().peekable();
        while let Some(c) = chars.next() {
            match (c, quoted) {
                ('"', true) if chars.peek() == Some(&'"') => {
                    chars.next();
                    fields.last_mut().unwrap().push('"');
                }
                ('"', _) => quoted = !quoted,
                (',', false) => fields.push(String::new()),
                (c, _) => fields.last_mut().unwrap().push(c),
            }
        }
        fields
    }

    #[test]
    fn quoting_follows_rfc_4180() {
        assert_eq!(csv_field("plain"), "plain");
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
        assert_eq!(csv_field("two\nlines"), "\"two\nlines\"");
        assert_eq!(csv_field(" padded"), "\" padded\"");
        assert_eq!(csv_field(""), "");
    }

    #[test]
    fn one_row_per_record_with_every_result_field() {
        let dr = Condition::Planner { mode: PlannerMode::Dr, variant: Variant::Full };
        let mut recs: Vec<EpisodeRecord> =
            (0..5).map(|i| record(Task::Indoor, Condition::T1, 0, i, result(20.0 + i as f32, true))).collect();
        let mut odd = record(Task::Indoor, dr, 0, 0, result(30.0, true));
        odd.body = "g1, \"lab\"".into();
        recs.push(odd);
        let cal = calibrate(&recs, 0.98).unwrap();
        let text = episodes_csv(&recs, &cal).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), recs.len() + 1);
        let header = split(lines[0]);
        assert_eq!(header, EPISODE_CSV_COLUMNS.to_vec());
        // Every serialised EpisodeResult field has a column, so a new field
        // in the contract cannot silently go missing from the CSV.
        let json = serde_json::to_value(recs[0].result).unwrap();
        for key in json.as_object().unwrap().keys() {
            assert!(header.contains(key), "EpisodeResult field {key} is not in the CSV");
        }
        for line in &lines[1..] {
            assert_eq!(split(line).len(), header.len(), "{line}");
        }
        let last = split(lines[6]);
        let col = |name: &str| last[header.iter().position(|h| h == name).unwrap()].clone();
        assert_eq!(col("body"), "g1, \"lab\"");
        assert_eq!(col("condition"), "Ours (DR) NoPP");
        assert_eq!(col("condition_key"), "planner/dr/full");
        assert_eq!(col("task"), "indoor");
        // Budget: h = 4 * 0.98 = 3.92 -> 23 + 0.92 = 23.92; d_eff 30 is late.
        assert!((col("budget_m").parse::<f32>().unwrap() - 23.92).abs() < 1e-4);
        assert_eq!((col("on_time").as_str(), col("late").as_str(), col("success").as_str()), ("false", "true", "true"));
        assert_eq!(col("d_eff_m"), "30");
    }

    #[test]
    fn uncalibrated_record_is_an_error() {
        let recs = vec![record(Task::Indoor, Condition::R1, 4, 0, result(20.0, true))];
        let err = episodes_csv(&recs, &BTreeMap::new()).unwrap_err();
        assert!(err.to_string().contains("Indoor") && err.to_string().contains("seed 4"), "{err}");
    }
}
