//! Evaluation records to the paper's tables and figures: Table II (main
//! conditions per task, mean ± std over seeds, best in bold, plus SPL and
//! the BARN score), the T1 calibration table, Table III (route-control
//! ablations with the PP–NoPP gap), a CSV of every episode, a JSON of every
//! summary, and PNGs of representative trajectories and aggregate metrics.
//! Knows nothing about how the episodes were produced: the evaluator hands
//! it [`EpisodeRecord`]s, directly or as a JSON-lines file.
//!
//! ```
//! use lpnav_report::synthetic::{self, SyntheticConfig};
//! use lpnav_report::{write_reports, ReportOptions};
//!
//! let records = synthetic::evaluation(&SyntheticConfig { episodes: 8, ..Default::default() });
//! let out = tempfile::tempdir().unwrap();
//! let report = write_reports(&records, out.path(), &ReportOptions::default()).unwrap();
//! assert!(report.table2_markdown.contains("Ours (Odom) NoPP"));
//! assert!(out.path().join("tables.md").is_file());
//! assert!(report.files.iter().any(|f| f.ends_with("trajectories_open_wall.png")));
//! ```
//!
//! Pipeline: [`calibration`] sets the per task/seed on-time budget from T1,
//! [`summary`] scores every (task, condition, seed) stream against it and
//! aggregates over seeds, [`tables`], [`csv`] and [`figures`] render.

pub mod calibration;
pub mod csv;
pub mod error;
pub mod figures;
pub mod jsonl;
pub mod record;
pub mod summary;
pub mod synthetic;
pub mod tables;
#[cfg(test)]
mod testutil;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub use error::ReportError;
pub use figures::FigureOptions;
pub use jsonl::{read_records_jsonl, write_records_jsonl};
pub use record::{Condition, EpisodeRecord, LabelControl, PlannerMode, Task, Variant};
pub use summary::Summaries;

/// How the report is computed and drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportOptions {
    /// Quantile of successful T1 d_eff that sets the on-time budget (the
    /// paper's 98%).
    pub budget_quantile: f32,
    pub figures: FigureOptions,
}

impl Default for ReportOptions {
    fn default() -> Self {
        Self { budget_quantile: 0.98, figures: FigureOptions::default() }
    }
}

/// What [`write_reports`] produced.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportOutput {
    pub table2_markdown: String,
    pub table3_markdown: String,
    pub calibration_markdown: String,
    /// Every file written, in writing order.
    pub files: Vec<PathBuf>,
}

fn write_text(path: PathBuf, text: &str, files: &mut Vec<PathBuf>) -> Result<(), ReportError> {
    std::fs::write(&path, text).map_err(ReportError::io("write", &path))?;
    files.push(path);
    Ok(())
}

fn write_png(
    path: PathBuf,
    canvas: Result<Option<lpnav_plot::Canvas>, lpnav_plot::PlotError>,
    files: &mut Vec<PathBuf>,
) -> Result<(), ReportError> {
    let canvas = canvas.map_err(|source| ReportError::Plot { path: path.clone(), source })?;
    if let Some(canvas) = canvas {
        canvas.save_png(&path).map_err(|source| ReportError::Plot { path: path.clone(), source })?;
        files.push(path);
    }
    Ok(())
}

/// Computes everything and writes, into `out_dir` (created if missing):
/// `tables.md` (Table II, the T1 calibration and Table III), `episodes.csv`,
/// `summary.json` ([`Summaries`]), `trajectories_<task>.png` and
/// `metrics_<task>.png` per task present, and `ablation_open_wall.png` when
/// open-wall planner variants ran.
pub fn write_reports(
    records: &[EpisodeRecord],
    out_dir: &Path,
    opts: &ReportOptions,
) -> Result<ReportOutput, ReportError> {
    let summaries = Summaries::compute(records, opts.budget_quantile)?;
    std::fs::create_dir_all(out_dir).map_err(ReportError::io("create directory", out_dir))?;
    let calibration: BTreeMap<(Task, u64), calibration::Calibration> =
        summaries.calibration.iter().map(|c| ((c.task, c.seed), *c)).collect();
    let table2_markdown = tables::table2_markdown(&summaries);
    let calibration_markdown = tables::calibration_markdown(&summaries);
    let table3_markdown = tables::table3_markdown(&summaries);
    let mut files = Vec::new();

    let tables_md = format!(
        "# lpnav evaluation report\n\n{table2_markdown}\n{calibration_markdown}\n{table3_markdown}\n\
         Per-episode data: `episodes.csv`; per-seed summaries and seed aggregates: `summary.json`.\n"
    );
    write_text(out_dir.join("tables.md"), &tables_md, &mut files)?;
    write_text(out_dir.join("episodes.csv"), &csv::episodes_csv(records, &calibration)?, &mut files)?;
    let json_path = out_dir.join("summary.json");
    let json = serde_json::to_string_pretty(&summaries).map_err(|source| ReportError::Serialize {
        what: "the summaries",
        path: json_path.clone(),
        source,
    })?;
    write_text(json_path, &json, &mut files)?;

    for task in summaries.tasks() {
        let traj = figures::trajectory_figure(records, &calibration, task, &opts.figures);
        write_png(out_dir.join(format!("trajectories_{}.png", task.key())), Ok(traj), &mut files)?;
        let agg = figures::aggregate_figure(&summaries, task, &opts.figures);
        write_png(out_dir.join(format!("metrics_{}.png", task.key())), agg, &mut files)?;
    }
    let ablation = figures::ablation_figure(&summaries, &opts.figures);
    write_png(out_dir.join(format!("ablation_{}.png", tables::TABLE3_TASK.key())), ablation, &mut files)?;

    Ok(ReportOutput { table2_markdown, table3_markdown, calibration_markdown, files })
}

/// [`write_reports`] from a JSONL file of saved episode records.
pub fn report_from_file(
    jsonl: impl AsRef<Path>,
    out_dir: &Path,
    opts: &ReportOptions,
) -> Result<ReportOutput, ReportError> {
    let records = read_records_jsonl(jsonl)?;
    write_reports(&records, out_dir, opts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::SyntheticConfig;
    use lpnav_plot::{Canvas, Rgba};

    fn small() -> Vec<EpisodeRecord> {
        synthetic::evaluation(&SyntheticConfig { episodes: 12, ..Default::default() })
    }

    #[test]
    fn writes_every_output_and_the_pngs_decode() {
        let dir = tempfile::tempdir().unwrap();
        let opts = ReportOptions { figures: FigureOptions { width: 900, ..Default::default() }, ..Default::default() };
        let recs = small();
        let out = write_reports(&recs, dir.path(), &opts).unwrap();
        let names: Vec<String> =
            out.files.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
        for expected in [
            "tables.md",
            "episodes.csv",
            "summary.json",
            "trajectories_open_wall.png",
            "metrics_open_wall.png",
            "trajectories_indoor.png",
            "metrics_indoor.png",
            "ablation_open_wall.png",
        ] {
            assert!(names.iter().any(|n| n == expected), "{expected} missing from {names:?}");
        }
        let tables = std::fs::read_to_string(dir.path().join("tables.md")).unwrap();
        assert!(tables.contains(&out.table2_markdown) && tables.contains(&out.table3_markdown));
        assert!(tables.contains(&out.calibration_markdown));
        let text = std::fs::read_to_string(dir.path().join("episodes.csv")).unwrap();
        assert_eq!(csv::read_episodes_csv(&text).unwrap().len(), recs.len());

        for png in out.files.iter().filter(|p| p.extension().is_some_and(|e| e == "png")) {
            let bytes = std::fs::read(png).unwrap();
            assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{}", png.display());
            let c = Canvas::load_png(png).unwrap();
            assert_eq!(c.width(), 900, "{}", png.display());
            assert!(c.height() > 200, "{}", png.display());
            let inked = c.pixels().filter(|p| *p != Rgba::WHITE).count();
            let share = inked as f32 / (c.width() * c.height()) as f32;
            assert!(share > 0.03, "{} is nearly blank ({share})", png.display());
        }
        // Bar charts have the documented size.
        let m = Canvas::load_png(dir.path().join("metrics_indoor.png")).unwrap();
        assert_eq!((m.width(), m.height()), (900, (900.0f32 * 0.55) as u32));
        let a = Canvas::load_png(dir.path().join("ablation_open_wall.png")).unwrap();
        assert_eq!(a.height(), 2 * 450, "DR and Odom panels");
    }

    #[test]
    fn trajectory_figure_draws_every_condition_colour() {
        let recs = small();
        let s = Summaries::compute(&recs, 0.98).unwrap();
        let cal = s.calibration.iter().map(|c| ((c.task, c.seed), *c)).collect();
        let opts = FigureOptions::default();
        let c = figures::trajectory_figure(&recs, &cal, Task::OpenWall, &opts).unwrap();
        assert_eq!(c.width(), opts.width);
        for style in &figures::FIGURE_CONDITIONS {
            let n = c.pixels().filter(|p| *p == style.color).count();
            assert!(n > 200, "{} drawn with only {n} px", style.condition.display());
        }
        // The same episode indices for every condition, from the lowest seed.
        let (seed, picked) = figures::pick_trajectory_episodes(&recs, Task::OpenWall, None, 3).unwrap();
        assert_eq!(seed, 0);
        assert_eq!(picked.iter().map(|(e, _)| *e).collect::<Vec<_>>(), vec![0, 1, 2]);
        assert!(picked.iter().all(|(e, rs)| rs.len() == 4 && rs.iter().all(|(_, r)| r.episode == *e)));
        assert!(figures::trajectory_figure(
            &recs,
            &cal,
            Task::OpenWall,
            &FigureOptions { trajectory_seed: Some(9), ..opts }
        )
        .is_none());
    }

    #[test]
    fn report_from_file_matches_in_memory_and_summary_json_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let recs = synthetic::evaluation(&SyntheticConfig { episodes: 6, ablations: false, ..Default::default() });
        let jsonl = dir.path().join("run.jsonl");
        write_records_jsonl(&jsonl, &recs).unwrap();
        let opts = ReportOptions { figures: FigureOptions { width: 400, ..Default::default() }, ..Default::default() };
        let a = write_reports(&recs, &dir.path().join("a"), &opts).unwrap();
        let b = report_from_file(&jsonl, &dir.path().join("b"), &opts).unwrap();
        assert_eq!(a.table2_markdown, b.table2_markdown);
        assert_eq!(a.table3_markdown, b.table3_markdown);
        // Without ablation runs Table III keeps only the Full rows.
        assert!(b.table3_markdown.contains("| DR | Full |") && b.table3_markdown.contains("| Odom | Full |"));
        assert!(!b.table3_markdown.contains("Waypoint-only control"));
        let text = std::fs::read_to_string(dir.path().join("b").join("summary.json")).unwrap();
        let back: Summaries = serde_json::from_str(&text).unwrap();
        assert_eq!(back, Summaries::compute(&recs, 0.98).unwrap());
    }

    #[test]
    fn errors_name_their_place() {
        let dir = tempfile::tempdir().unwrap();
        let recs: Vec<EpisodeRecord> = small()
            .into_iter()
            .filter(|r| !(r.condition == Condition::T1 && r.task == Task::Indoor && r.seed == 1))
            .collect();
        let err = write_reports(&recs, dir.path(), &ReportOptions::default()).unwrap_err();
        assert!(matches!(err, ReportError::MissingCalibration { task: Task::Indoor, seed: 1 }), "{err}");
        // An out_dir that is a file cannot be created.
        let file = dir.path().join("plain-file");
        std::fs::write(&file, "x").unwrap();
        let err = write_reports(&small(), &file, &ReportOptions::default()).unwrap_err();
        assert!(matches!(err, ReportError::Io { .. }) && err.to_string().contains("plain-file"), "{err}");
        assert!(matches!(write_reports(&[], dir.path(), &ReportOptions::default()), Err(ReportError::NoRecords)));
    }
}
