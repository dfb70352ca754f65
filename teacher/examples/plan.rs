//! Stand-in for `lpnav plan` until the CLI wires it up:
//! `cargo run -p lpnav-teacher --example plan -- configs/layouts/indoor.toml indoor.png`.

use std::path::PathBuf;
use std::process::ExitCode;

use lpnav_teacher::{run_plan_command, PlanCommandOptions};

fn main() -> ExitCode {
    let mut args = std::env::args().skip(1);
    let (Some(layout), Some(png)) = (args.next(), args.next()) else {
        eprintln!("usage: plan <layout.toml|layout.json> <out.png>");
        return ExitCode::from(2);
    };
    match run_plan_command(&PathBuf::from(layout), &PathBuf::from(png), &PlanCommandOptions::default()) {
        Ok(report) => {
            println!("{report}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("plan failed: {e}");
            ExitCode::FAILURE
        }
    }
}
