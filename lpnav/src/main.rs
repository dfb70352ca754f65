//! `lpnav`: the command line of the limited-perception navigation stack.
use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

mod bench;
mod demo;
mod render;

#[derive(Parser)]
#[command(name = "lpnav", version, about = "Limited-perception humanoid navigation: train, deploy, observe")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The G1 training model standing and stepping under PD control (a smoke
    /// check of MuJoCo, the model and the box pool; prints a timing summary).
    Demo(demo::DemoArgs),
    /// Benchmarks that print a table (`sim`).
    Bench(bench::BenchArgs),
    /// Print observation layouts (named terms with sizes and offsets).
    Describe {
        /// What to describe: `obs`.
        what: String,
    },
    /// Top-down PNG of a layout with the robot's path, goal and ray returns.
    Render(render::RenderArgs),
    /// Plan a layout with the A-star teacher and draw it to a PNG.
    Plan {
        /// Layout spec, TOML or JSON (see configs/layouts/).
        #[arg(long)]
        layout: PathBuf,
        /// Output PNG.
        #[arg(long, default_value = "plan.png")]
        png: PathBuf,
    },
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Demo(args) => demo::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Render(args) => render::run(args),
        Command::Describe { what } => match what.as_str() {
            "obs" => {
                for layout in lpnav_sim::obs::all() {
                    println!("{}", layout.describe());
                    println!("  fingerprint: {}\n", layout.fingerprint());
                }
                Ok(())
            }
            other => anyhow::bail!("nothing called `{other}` to describe; try `lpnav describe obs`"),
        },
        Command::Plan { layout, png } => plan(&layout, &png),
    }
}

// PLAN-WIRING: replaced once the teacher crate exposes its plan command.
fn plan(layout: &std::path::Path, _png: &std::path::Path) -> Result<()> {
    anyhow::bail!("planning {} is not wired yet", layout.display())
}
