//! `lpnav-telemetry`: watch, record, replay and demo-publish lpnav telemetry.
use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = lpnav_telemetry::cli::Cli::parse();
    match cli.run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("lpnav-telemetry: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
