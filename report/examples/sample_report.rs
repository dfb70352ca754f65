//! Writes a full report from synthetic records, to preview the tables and
//! figures without running an evaluation:
//! `cargo run -p lpnav-report --example sample_report -- /tmp/report_samples [episodes] [width_px]`.
//! The numbers are synthetic and mean nothing about any planner.
use std::path::PathBuf;

use lpnav_report::synthetic::{self, SyntheticConfig};
use lpnav_report::{write_records_jsonl, write_reports, FigureOptions, ReportOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(args.next().unwrap_or_else(|| "report_samples".into()));
    let episodes = match args.next() {
        Some(n) => n.parse()?,
        None => 100,
    };
    let width = match args.next() {
        Some(w) => w.parse()?,
        None => 1200,
    };
    let records = synthetic::evaluation(&SyntheticConfig { episodes, ..Default::default() });
    std::fs::create_dir_all(&out)?;
    write_records_jsonl(out.join("episodes.jsonl"), &records)?;
    let report = write_reports(
        &records,
        &out,
        &ReportOptions { figures: FigureOptions { width, ..Default::default() }, ..Default::default() },
    )?;
    println!("{}\n{}\n{}", report.table2_markdown, report.calibration_markdown, report.table3_markdown);
    for f in &report.files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
