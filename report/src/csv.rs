//! `episodes.csv`: one row per episode record with every field of its
//! [`EpisodeResult`] and what the report derived from it (success, the
//! task/seed budget, on-time, late, BARN score), so a spreadsheet or pandas
//! can recompute any table. Rows are [`EpisodeRow`]s written by the `csv`
//! crate (RFC 4180 quoting); the header is the row's field names.
//!
//! ```
//! use lpnav_report::csv::{episode_csv_header, EPISODE_CSV_COLUMNS};
//!
//! assert_eq!(episode_csv_header(), EPISODE_CSV_COLUMNS);
//! ```
use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::calibration::Calibration;
use crate::error::ReportError;
use crate::record::{EpisodeRecord, Task};

/// The header, in the stable column order of every row (the fields of
/// [`EpisodeRow`]; a test keeps the two equal).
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

/// One line of `episodes.csv`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct EpisodeRow {
    pub task: String,
    pub condition: String,
    pub condition_key: String,
    pub seed: u64,
    pub episode: u32,
    pub body: String,
    pub reached: bool,
    pub reached_first_approach: bool,
    pub episode_time_s: f32,
    pub path_length_m: f32,
    pub objective_length_m: f32,
    pub commanded_speed_mps: f32,
    pub t0_s: f32,
    pub d_eff_m: f32,
    pub overhead_s: f32,
    pub sustained_braking: bool,
    pub contact_brush: bool,
    pub any_brush: bool,
    pub hard_collision: bool,
    pub spl: f32,
    pub success: bool,
    pub budget_m: f32,
    pub on_time: bool,
    pub late: bool,
    pub barn_score: f32,
}

impl EpisodeRow {
    /// The row of `r` under its task/seed's on-time budget.
    pub fn new(r: &EpisodeRecord, budget_m: f32) -> Self {
        let e = &r.result;
        let on_time = e.on_time(budget_m);
        Self {
            task: r.task.key().to_string(),
            condition: r.condition.display(),
            condition_key: r.condition.key(),
            seed: r.seed,
            episode: r.episode,
            body: r.body.clone(),
            reached: e.reached,
            reached_first_approach: e.reached_first_approach,
            episode_time_s: e.episode_time_s,
            path_length_m: e.path_length_m,
            objective_length_m: e.objective_length_m,
            commanded_speed_mps: e.commanded_speed_mps,
            t0_s: e.t0_s,
            d_eff_m: e.d_eff_m,
            overhead_s: e.overhead_s,
            sustained_braking: e.sustained_braking,
            contact_brush: e.contact_brush,
            any_brush: e.any_brush,
            hard_collision: e.hard_collision,
            spl: e.spl,
            success: e.success(),
            budget_m,
            on_time,
            // Late as T-rel late counts it: reached, but not on time.
            late: e.reached && !on_time,
            barn_score: e.barn_score(),
        }
    }
}

/// The header the `csv` crate writes for [`EpisodeRow`] (its field names).
pub fn episode_csv_header() -> Vec<String> {
    let mut w = ::csv::Writer::from_writer(Vec::new());
    if w.serialize(EpisodeRow::default()).is_err() {
        return Vec::new();
    }
    let bytes = w.into_inner().unwrap_or_default();
    let mut reader = ::csv::Reader::from_reader(bytes.as_slice());
    reader.headers().map(|h| h.iter().map(str::to_string).collect()).unwrap_or_default()
}

/// The CSV text: a header and one row per record, in record order. Every
/// record's task and seed must be calibrated.
pub fn episodes_csv(
    records: &[EpisodeRecord],
    calibration: &BTreeMap<(Task, u64), Calibration>,
) -> Result<String, ReportError> {
    let mut w = ::csv::Writer::from_writer(Vec::with_capacity(records.len() * 200));
    let csv_error = |e: ::csv::Error| ReportError::Csv { reason: e.to_string() };
    if records.is_empty() {
        w.write_record(EPISODE_CSV_COLUMNS).map_err(csv_error)?;
    }
    for r in records {
        let cal =
            calibration.get(&(r.task, r.seed)).ok_or(ReportError::MissingCalibration { task: r.task, seed: r.seed })?;
        w.serialize(EpisodeRow::new(r, cal.budget_m)).map_err(csv_error)?;
    }
    let bytes = w.into_inner().map_err(|e| ReportError::Csv { reason: e.to_string() })?;
    String::from_utf8(bytes).map_err(|e| ReportError::Csv { reason: e.to_string() })
}

/// Reads `episodes.csv` text back into rows, naming the line that does not
/// parse.
pub fn read_episodes_csv(text: &str) -> Result<Vec<EpisodeRow>, ReportError> {
    let mut reader = ::csv::Reader::from_reader(text.as_bytes());
    reader
        .deserialize()
        .map(|row| row.map_err(|e| ReportError::Csv { reason: e.to_string() }))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::calibrate;
    use crate::record::{Condition, PlannerMode, Variant};
    use crate::testutil::{record, result};

    #[test]
    fn the_header_is_the_row_struct() {
        assert_eq!(episode_csv_header(), EPISODE_CSV_COLUMNS);
    }

    #[test]
    fn quoting_follows_rfc_4180() {
        let mut recs = vec![record(Task::Indoor, Condition::T1, 0, 0, result(20.0, true))];
        let cal = calibrate(&recs, 0.98).unwrap();
        for (body, quoted) in [
            ("plain", "plain"),
            ("a,b", "\"a,b\""),
            ("say \"hi\"", "\"say \"\"hi\"\"\""),
            ("two\nlines", "\"two\nlines\""),
            ("", ""),
        ] {
            recs[0].body = body.into();
            let text = episodes_csv(&recs, &cal).unwrap();
            assert!(text.contains(&format!(",{quoted},")), "{body:?} -> {text}");
            assert_eq!(read_episodes_csv(&text).unwrap()[0].body, body, "round trip of {body:?}");
        }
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
        let mut reader = ::csv::Reader::from_reader(text.as_bytes());
        let header: Vec<String> = reader.headers().unwrap().iter().map(str::to_string).collect();
        assert_eq!(header, EPISODE_CSV_COLUMNS.to_vec());
        let lines: Vec<::csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
        assert_eq!(lines.len(), recs.len());
        // Every serialised EpisodeResult field has a column, so a new field
        // in the contract cannot silently go missing from the CSV.
        let json = serde_json::to_value(recs[0].result).unwrap();
        for key in json.as_object().unwrap().keys() {
            assert!(header.contains(key), "EpisodeResult field {key} is not in the CSV");
        }
        for line in &lines {
            assert_eq!(line.len(), header.len(), "{line:?}");
        }
        let last = &lines[5];
        let col = |name: &str| last[header.iter().position(|h| h == name).unwrap()].to_string();
        assert_eq!(col("body"), "g1, \"lab\"");
        assert_eq!(col("condition"), "Ours (DR) NoPP");
        assert_eq!(col("condition_key"), "planner/dr/full");
        assert_eq!(col("task"), "indoor");
        // Budget: h = 4 * 0.98 = 3.92 -> 23 + 0.92 = 23.92; d_eff 30 is late.
        assert!((col("budget_m").parse::<f32>().unwrap() - 23.92).abs() < 1e-4);
        assert_eq!((col("on_time").as_str(), col("late").as_str(), col("success").as_str()), ("false", "true", "true"));
        assert_eq!(col("d_eff_m").parse::<f32>().unwrap(), 30.0);
        // And the rows read back as written.
        let rows = read_episodes_csv(&text).unwrap();
        assert_eq!(rows, recs.iter().map(|r| EpisodeRow::new(r, rows[0].budget_m)).collect::<Vec<_>>());
    }

    #[test]
    fn uncalibrated_record_is_an_error() {
        let recs = vec![record(Task::Indoor, Condition::R1, 4, 0, result(20.0, true))];
        let err = episodes_csv(&recs, &BTreeMap::new()).unwrap_err();
        assert!(err.to_string().contains("Indoor") && err.to_string().contains("seed 4"), "{err}");
    }

    #[test]
    fn a_bad_row_names_its_line() {
        let mut w = ::csv::WriterBuilder::new().flexible(true).from_writer(Vec::new());
        w.write_record(EPISODE_CSV_COLUMNS).unwrap();
        w.write_record(["indoor", "R1", "r1", "zero", "0"]).unwrap();
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        let err = read_episodes_csv(&text).unwrap_err().to_string();
        assert!(err.contains("line 2") || err.contains("record 1"), "{err}");
    }
}
