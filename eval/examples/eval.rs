//! `cargo run -p lpnav-eval --example eval -- --config configs/eval/proxy.toml --out runs/eval`:
//! the pipeline without the lpnav binary (until `lpnav eval` is wired in).
use clap::Parser;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: lpnav_eval::cli::EvalArgs,
}

fn main() -> anyhow::Result<()> {
    lpnav_model::runtime::enable_flush_to_zero();
    lpnav_eval::cli::run(&Cli::parse().args)
}
