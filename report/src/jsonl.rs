//! Episode records as JSON lines: the evaluator appends one
//! [`EpisodeRecord`] per line as episodes finish, so a crashed run keeps
//! what it had, and a report can be regenerated from the file alone.
//!
//! ```
//! use lpnav_report::jsonl::{read_records_jsonl, write_records_jsonl};
//! use lpnav_report::synthetic::{self, SyntheticConfig};
//!
//! let records = synthetic::evaluation(&SyntheticConfig { episodes: 2, ..Default::default() });
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("episodes.jsonl");
//! write_records_jsonl(&path, &records).unwrap();
//! assert_eq!(read_records_jsonl(&path).unwrap(), records);
//! ```
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::Path;

use crate::error::ReportError;
use crate::record::EpisodeRecord;

/// Reads every record of a JSONL file. Blank lines are skipped (an editor's
/// trailing newline); any other line that is not a record is an error with
/// its 1-based line number, since a silently dropped episode would bias the
/// shares.
pub fn read_records_jsonl(path: impl AsRef<Path>) -> Result<Vec<EpisodeRecord>, ReportError> {
    let path = path.as_ref();
    let file = File::open(path).map_err(ReportError::io("open", path))?;
    let mut records = Vec::new();
    for (i, line) in BufReader::new(file).lines().enumerate() {
        let line = line.map_err(ReportError::io("read", path))?;
        if line.trim().is_empty() {
            continue;
        }
        let record = serde_json::from_str(&line).map_err(|source| ReportError::Jsonl {
            path: path.to_path_buf(),
            line: i + 1,
            source,
        })?;
        records.push(record);
    }
    Ok(records)
}

/// Appends `record` to an open JSONL stream as one line.
pub fn write_record_line(out: &mut impl Write, record: &EpisodeRecord, path: &Path) -> Result<(), ReportError> {
    serde_json::to_writer(&mut *out, record).map_err(|source| ReportError::Serialize {
        what: "an episode record",
        path: path.to_path_buf(),
        source,
    })?;
    out.write_all(b"\n").map_err(ReportError::io("write", path))
}

/// Writes `records` as a JSONL file, replacing it.
pub fn write_records_jsonl(path: impl AsRef<Path>, records: &[EpisodeRecord]) -> Result<(), ReportError> {
    let path = path.as_ref();
    let file = File::create(path).map_err(ReportError::io("create", path))?;
    let mut out = BufWriter::new(file);
    for r in records {
        write_record_line(&mut out, r, path)?;
    }
    out.flush().map_err(ReportError::io("write", path))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{Condition, LabelControl, PlannerMode, Task, Variant};
    use crate::testutil::{record, result};

    fn sample() -> Vec<EpisodeRecord> {
        vec![
            record(Task::OpenWall, Condition::T1, 0, 0, result(21.5, true)),
            record(Task::Indoor, Condition::R1, 2, 7, result(40.0, false)),
            record(
                Task::OpenWall,
                Condition::Planner { mode: PlannerMode::Odom, variant: Variant::NoSafetyFilter },
                1,
                3,
                result(23.25, true),
            ),
            record(
                Task::OpenWall,
                Condition::Teacher { control: LabelControl::KeyGoalOnly, safety_filter: false },
                1,
                3,
                result(23.25, true),
            ),
        ]
    }

    #[test]
    fn round_trip_preserves_records() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("episodes.jsonl");
        let recs = sample();
        write_records_jsonl(&path, &recs).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().count(), recs.len());
        assert_eq!(read_records_jsonl(&path).unwrap(), recs);
    }

    #[test]
    fn malformed_line_names_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("broken.jsonl");
        let recs = sample();
        let mut text = String::new();
        text.push_str(&serde_json::to_string(&recs[0]).unwrap());
        text.push_str("\n\n");
        text.push_str(&serde_json::to_string(&recs[1]).unwrap());
        text.push('\n');
        text.push_str("{\"task\": \"open_wall\", \"condition\": \n");
        std::fs::write(&path, text).unwrap();
        let err = read_records_jsonl(&path).unwrap_err();
        assert!(matches!(err, ReportError::Jsonl { line: 4, .. }), "{err:?}");
        let msg = err.to_string();
        assert!(msg.contains("broken.jsonl:4"), "{msg}");
    }

    #[test]
    fn missing_file_names_the_path() {
        let err = read_records_jsonl("/nonexistent/dir/run.jsonl").unwrap_err();
        assert!(matches!(err, ReportError::Io { action: "open", .. }));
        assert!(err.to_string().contains("/nonexistent/dir/run.jsonl"));
    }
}
