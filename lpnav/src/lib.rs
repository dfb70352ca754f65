//! `lpnav`: the command line of the limited-perception navigation stack.
//!
//! The CLI lives in this library so that the `lpnav` binary and the
//! integration tests' driver binary (`tests/`) run the same code.
use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use std::path::PathBuf;

pub mod bench;
pub mod bench_chaos;
pub mod bench_e2e;
pub mod bench_stand;
pub mod bench_walk;
pub mod demo;
pub mod render;
pub mod supervise;
pub mod train;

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
    /// Benchmarks that print a table (`sim`, `deploy`, `e2e`, `chaos`, `walk`).
    Bench(bench::BenchArgs),
    /// Print observation layouts (named terms with sizes and offsets).
    Describe {
        /// What to describe: `obs` (observation layouts), `config` (every
        /// training setting with its default, as TOML) or `rays` (the ToF
        /// grids' origins and zone directions in the pelvis frame, as JSON:
        /// what a ToF driver or the G1 stand-in casts).
        what: String,
        /// For `rays`: the deploy config whose `[nav.sensors]` to use.
        #[arg(long)]
        config: Option<std::path::PathBuf>,
    },
    /// Distributed PPO on this machine: one learner and K actor processes
    /// on a local Zenoh peer network (nothing to start).
    Train(train::TrainArgs),
    /// The PPO learner process (multi-machine runs).
    Learner(train::LearnerArgs),
    /// An actor process (multi-machine runs).
    Actor(train::ActorArgs),
    /// Redraw a run's curves.png from its scalars.csv.
    Curves {
        /// The run directory, e.g. runs/smoke.
        run_dir: PathBuf,
    },
    /// Top-down PNG of a layout with the robot's path, goal and ray returns.
    Render(render::RenderArgs),
    /// Live view of telemetry from robots, actors or a replay (--json for
    /// lines, --foxglove [--port P] to serve it to the Foxglove app).
    Telemetry {
        #[command(flatten)]
        bus: lpnav_telemetry::cli::BusArgs,
        #[command(flatten)]
        args: lpnav_telemetry::cli::WatchArgs,
    },
    /// Record telemetry to MCAP (Foxglove channels + our lossless channel).
    Record {
        #[command(flatten)]
        bus: lpnav_telemetry::cli::BusArgs,
        #[command(flatten)]
        args: lpnav_telemetry::cli::RecordArgs,
    },
    /// Republish an MCAP recording at the recorded rate.
    Replay {
        #[command(flatten)]
        bus: lpnav_telemetry::cli::BusArgs,
        #[command(flatten)]
        args: lpnav_telemetry::cli::ReplayArgs,
    },
    /// The deploy runtime on the simulated G1: 50 Hz loop, safety filter,
    /// damping mode, stale-command stop, telemetry (sim2sim).
    Deploy(lpnav_deploy::cli::DeployArgs),
    /// The paper's evaluation in one command: demos under the teachers,
    /// distillation of both planners, every condition, Tables II and III.
    Eval(lpnav_eval::cli::EvalArgs),
    /// A demo-collecting actor: teacher rollouts published as demo chunks
    /// for `lpnav distill` (DAgger with --dagger P).
    Collect(lpnav_eval::collector::CollectArgs),
    /// The BC distiller process: demo chunks in, planner weights out.
    Distill(lpnav_distill::cli::DistillArgs),
    /// Export a backbone for the G1 community's deploy (unitree_rl_mjlab):
    /// policy.onnx (normaliser folded in, deterministic action) + deploy.yaml.
    Export(lpnav_export::cli::ExportArgs),
    /// Stream a body-frame goal to a deployed robot (it stops when the stream ends).
    Goal(lpnav_deploy::cli::GoalArgs),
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

/// Parses the process arguments and runs the command.
pub fn run_cli() -> Result<()> {
    lpnav_bus::init_zenoh_log_from_env();
    let cli = Cli::parse();
    match cli.command {
        Command::Demo(args) => demo::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Render(args) => render::run(args),
        Command::Train(args) => train::train(args),
        Command::Curves { run_dir } => {
            let dir = lpnav_learner::RunDir::create(&run_dir)?;
            println!("wrote {}", lpnav_learner::redraw_curves(&dir)?.display());
            Ok(())
        }
        Command::Learner(args) => train::learner(args),
        Command::Actor(args) => train::actor(args),
        Command::Describe { what, config } => match what.as_str() {
            "rays" => {
                let cfg = match config {
                    Some(p) => lpnav_deploy::DeployConfig::load(&p)?,
                    None => lpnav_deploy::DeployConfig::default(),
                };
                println!("{}", describe_rays(&cfg.nav.sensors));
                Ok(())
            }
            "obs" => {
                for layout in lpnav_sim::obs::all() {
                    println!("{}", layout.describe());
                    println!("  fingerprint: {}\n", layout.fingerprint());
                }
                Ok(())
            }
            "config" => {
                let mut f = train::TrainFile::default();
                f.resolve();
                print!("{}", f.to_toml()?);
                Ok(())
            }
            other => anyhow::bail!("nothing called `{other}` to describe; try `lpnav describe obs`, `config` or `rays`"),
        },
        Command::Plan { layout, png } => {
            let report = lpnav_teacher::run_plan_command(&layout, &png, &Default::default())
                .with_context(|| format!("planning {}", layout.display()))?;
            println!("{report}");
            println!("wrote {}", png.display());
            Ok(())
        }
        Command::Deploy(args) => lpnav_deploy::cli::run_deploy(&args),
        Command::Goal(args) => lpnav_deploy::cli::run_goal(&args),
        Command::Export(args) => Ok(lpnav_export::cli::run_export(&args)?),
        Command::Distill(args) => lpnav_distill::cli::run(&args),
        Command::Eval(args) => lpnav_eval::cli::run(&args),
        Command::Collect(args) => lpnav_eval::collector::run_collect(&args).map(|_| ()),
        Command::Telemetry { bus, args } => Ok(lpnav_telemetry::cli::run_watch(&bus, &args)?),
        Command::Record { bus, args } => Ok(lpnav_telemetry::cli::run_record(&bus, &args)?),
        Command::Replay { bus, args } => Ok(lpnav_telemetry::cli::run_replay(&bus, &args)?),
    }
}

/// The ray geometry of `sensors` as JSON: per group (front, left, right) the
/// origin and the 64 unit zone directions in the pelvis frame, row-major.
fn describe_rays(sensors: &lpnav_nav::raygrid::SensorConfig) -> String {
    let geometry = lpnav_nav::raygrid::RayGeometry::new(&sensors.grid, &sensors.mounts);
    let zones = geometry.dirs_base.len() / geometry.origins_base.len();
    let groups: Vec<serde_json::Value> = ["front", "left", "right"]
        .iter()
        .enumerate()
        .map(|(g, name)| {
            let o = geometry.origins_base[g];
            let dirs: Vec<[f32; 3]> = geometry.dirs_base[g * zones..(g + 1) * zones].iter().map(|d| [d.x, d.y, d.z]).collect();
            serde_json::json!({ "name": name, "origin_base": [o.x, o.y, o.z], "dirs_base": dirs })
        })
        .collect();
    serde_json::json!({
        "frame": "pelvis (base) body frame; distances along each direction, +inf = no return",
        "range_m": sensors.grid.range_m,
        "update_hz": sensors.grid.update_hz,
        "floor_returns": sensors.floor.returns,
        "groups": groups,
    })
    .to_string()
}
