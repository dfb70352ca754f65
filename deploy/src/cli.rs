//! `lpnav deploy` (the runtime on the sim robot or on a real G1 over DDS)
//! and `lpnav goal` (an operator's goal stream).
use crate::config::DeployConfig;
use crate::goal::GoalSource;
use crate::runtime::{JointTable, RunOptions, Runtime, RuntimeIo};
use crate::robot::Robot;
use crate::sim_robot::SimRobot;
use crate::unitree_robot::UnitreeRobot;
use crate::weights::load_backbone;
use anyhow::{anyhow, bail, Context};
use lpnav_proto::keys::Keys;
use lpnav_proto::layout::{LayoutFamily, LayoutSpec};
use lpnav_proto::messages::{NavGoal, Telemetry, WeightsUpdate};
use lpnav_telemetry::cli::{stop_on_signals, BusArgs};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

fn pair(s: &str) -> Result<[f32; 2], String> {
    let parts: Vec<&str> = s.split(',').collect();
    let [x, y] = parts.as_slice() else { return Err(format!("`{s}` is not X,Y (metres, body frame)")) };
    let num = |v: &str| v.trim().parse::<f32>().map_err(|e| format!("`{v}` in `{s}`: {e}")).and_then(|v| {
        if v.is_finite() { Ok(v) } else { Err(format!("`{s}` is not finite")) }
    });
    Ok([num(x)?, num(y)?])
}

fn family(s: &str) -> Result<LayoutFamily, String> {
    serde_json::from_value(serde_json::Value::String(s.into()))
        .map_err(|_| format!("`{s}` is not a layout family (flat, open_wall, indoor, rough)"))
}

/// Which robot `lpnav deploy` drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RobotKind {
    /// The MuJoCo G1 in this process (sim2sim).
    Sim,
    /// A real G1 (or a stand-in) over Unitree SDK2's DDS: `rt/lowstate` in,
    /// `rt/lowcmd` out; settings in the config's `[unitree]`.
    Unitree,
}

/// Which MuJoCo model the `sim` robot runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SimModel {
    /// The training model (primitive colliders, no meshes): what the
    /// backbone was trained on.
    Training,
    /// The menagerie's `g1.xml` with its mesh colliders in the same scene:
    /// sim2sim off the training model.
    Mesh,
}

/// `lpnav deploy`: the runtime on the simulated G1 or a real one.
#[derive(Debug, Clone, clap::Args)]
pub struct DeployArgs {
    /// The robot: `sim` (MuJoCo here) or `unitree` (a G1 over DDS).
    #[arg(long, value_enum, default_value = "sim")]
    pub robot: RobotKind,
    /// The `sim` robot's MuJoCo model: `training` or `mesh`.
    #[arg(long, value_enum, default_value = "training")]
    pub model: SimModel,
    /// Deploy settings (TOML, e.g. configs/deploy.toml); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Backbone weights: a weights file or a PPO checkpoint (runs/<name>/checkpoints/ckpt-*.safetensors).
    #[arg(long, conflicts_with = "follow")]
    pub weights: Option<PathBuf>,
    /// A distilled local planner (planner weights file): it then sets the
    /// heading (NoPP) instead of R1's straight line to the goal.
    #[arg(long)]
    pub planner: Option<PathBuf>,
    /// Follow the backbone weights a training run broadcasts (its run name).
    #[arg(long, value_name = "RUN")]
    pub follow: Option<String>,
    /// A fixed body-frame goal X,Y in metres. Without it, goals come from
    /// `lpnav/<source>/goal` and must keep arriving (see `lpnav goal`).
    #[arg(long, value_parser = pair, allow_hyphen_values = true)]
    pub goal: Option<[f32; 2]>,
    /// Commanded speed for a fixed goal, m/s.
    #[arg(long, default_value_t = 0.8)]
    pub speed: f32,
    /// Scene: a layout file (TOML/JSON) ...
    #[arg(long, conflicts_with = "family")]
    pub layout: Option<PathBuf>,
    /// ... or a generated family (flat, open_wall, indoor) with --seed.
    #[arg(long, value_parser = family, default_value = "flat")]
    pub family: LayoutFamily,
    /// Seeds the generated layout and the sim robot's draws (its start
    /// pose and ToF noise, added to the config's `[sim] seed`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Source segment of the keys: telemetry on lpnav/<source>/telemetry/<stream>, goals on lpnav/<source>/goal.
    #[arg(long, default_value = "sim")]
    pub source: String,
    #[arg(long, default_value = "state")]
    pub stream: String,
    /// Robot seconds to run (default: until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Step as fast as possible instead of at the wall-clock rate.
    #[arg(long)]
    pub no_realtime: bool,
    /// Wait up to this many seconds for a telemetry subscriber (a recorder) before starting.
    #[arg(long, default_value_t = 0.0)]
    pub wait_subscribers: f64,
    /// Write the resolved config and the run summary here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub bus: BusArgs,
}

/// `lpnav goal`: publishes a body-frame goal for a deployed robot at a
/// fixed rate (a robot stops when the stream ends).
#[derive(Debug, Clone, clap::Args)]
pub struct GoalArgs {
    /// Body-frame target X,Y, metres.
    #[arg(long, value_parser = pair, allow_hyphen_values = true)]
    pub goal: [f32; 2],
    #[arg(long, default_value_t = 0.8)]
    pub speed: f32,
    #[arg(long, default_value = "sim")]
    pub source: String,
    /// Messages per second.
    #[arg(long, default_value_t = 10.0)]
    pub rate: f64,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    #[command(flatten)]
    pub bus: BusArgs,
}

fn scene(args: &DeployArgs) -> anyhow::Result<LayoutSpec> {
    match &args.layout {
        Some(path) => lpnav_teacher::load_layout(path).with_context(|| format!("layout {}", path.display())),
        None => Ok(lpnav_sim::layouts::generate(&Default::default(), args.family, args.seed)),
    }
}

/// Runs the deploy runtime on the chosen robot until the duration or Ctrl-C.
pub fn run_deploy(args: &DeployArgs) -> anyhow::Result<()> {
    let cfg = match &args.config {
        Some(p) => DeployConfig::load(p)?,
        None => DeployConfig::default(),
    };
    cfg.validate()?;
    anyhow::ensure!(
        args.robot == RobotKind::Sim || args.model == SimModel::Training,
        "--model {:?} picks the sim robot's MuJoCo model; it does not apply to --robot unitree",
        args.model
    );
    let model = lpnav_sim::scene::load_training_model(16, &lpnav_sim::scene::default_cache_dir())?;
    match args.robot {
        RobotKind::Sim => {
            let layout = scene(args)?;
            let sim_cfg = crate::sim_robot::SimRobotConfig { seed: cfg.sim.seed.wrapping_add(args.seed), ..cfg.sim.clone() };
            let robot = match args.model {
                SimModel::Training => SimRobot::new(&model, &cfg.robot, &cfg.nav.sensors, &layout, sim_cfg)?,
                SimModel::Mesh => {
                    let mesh = lpnav_sim::scene::load_mesh_model(16).context("loading the mesh G1")?;
                    let mut robot = SimRobot::new(&mesh, &cfg.robot, &cfg.nav.sensors, &layout, sim_cfg)?;
                    let mut training = model.try_clone().ok_or_else(|| anyhow!("copying the G1 model failed"))?;
                    robot.use_joint_table_of(&lpnav_sim::robot::G1::configure(&mut training, &cfg.robot)?)?;
                    robot
                }
            };
            let joints = JointTable::from_g1(robot.g1());
            let label = format!("sim G1 ({:?} model) on a {:?} scene", args.model, layout.family);
            if let Some(out) = &args.out {
                std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
                // For `lpnav record --layout`: the obstacles as a Foxglove scene.
                std::fs::write(out.join("layout.json"), serde_json::to_string_pretty(&layout)?)?;
            }
            drive(args, &cfg, robot, joints, &label, |_| String::new())
        }
        RobotKind::Unitree => {
            // The joint table (nominal pose, gains, action scale) is the
            // training robot's; its actuators must be in Unitree motor order.
            let mut model = model.try_clone().ok_or_else(|| anyhow!("copying the G1 model failed"))?;
            let g1 = lpnav_sim::robot::G1::configure(&mut model, &cfg.robot)?;
            crate::unitree::check_motor_order(&g1.joint_names)
                .map_err(|e| anyhow!("the training G1's actuators are not in Unitree motor order: {e}"))?;
            let joints = JointTable::from_g1(&g1);
            eprintln!(
                "lpnav deploy: waiting for rt/lowstate on DDS domain {} (up to {} s) ...",
                cfg.unitree.domain_id, cfg.unitree.connect_timeout_s
            );
            let robot = UnitreeRobot::connect(&cfg.unitree, &cfg.nav.sensors)?;
            let label = format!("G1 over DDS (domain {}, mode_machine {})", cfg.unitree.domain_id, robot.mode_machine());
            drive(args, &cfg, robot, joints, &label, |r| {
                let c = r.counters();
                let l = crate::timing::Quantiles::of(r.latencies_us());
                format!(
                    "  DDS link: {} LowStates ({} bad CRC, {} undecodable), {} LowCmds ({} damping stops), {} ToF frames, {} odometry\n  \
                     LowState received -> LowCmd written: median {:.0} us, p99 {:.0} us, worst {:.0} us\n",
                    c.states, c.bad_crc_states, c.malformed, c.commands, c.damping_commands, c.tof_frames, c.odometry,
                    l.median, l.p99, l.worst
                )
            })
        }
    }
}

/// The loop on any robot: backbone, bus, goals, telemetry, then run.
/// `link_report` adds robot-specific lines to the summary.
fn drive<R: Robot>(
    args: &DeployArgs,
    cfg: &DeployConfig,
    robot: R,
    joints: JointTable,
    label: &str,
    link_report: impl Fn(&R) -> String,
) -> anyhow::Result<()> {
    let cfg = cfg.clone();
    let bus = args.bus.open(&args.source, "deploy").map_err(|e| anyhow!("{e}"))?;
    let follow_keys = args.follow.as_deref().map(Keys::new).transpose().map_err(|e| anyhow!("--follow: {e}"))?;
    let (backbone, version, weights_sub) = match (&args.weights, &follow_keys) {
        (Some(path), _) => {
            let (b, v) = load_backbone(path)?;
            (b, v, None)
        }
        (None, Some(keys)) => {
            let key = keys.weights("backbone");
            let sub = bus.subscribe::<WeightsUpdate>(&key)?;
            eprintln!("lpnav deploy: waiting for backbone weights on {key} ...");
            let latest = bus
                .fetch_latest::<WeightsUpdate>(&key, Duration::from_secs(10))?
                .ok_or_else(|| anyhow!("no weights on {key} within 10 s: is the learner of run `{}` running?", keys.run()))?;
            let fresh = lpnav_model::BackboneConfig {
                obs_layout: crate::weights::runtime_layout(),
                ..Default::default()
            };
            let mut b = lpnav_model::BackboneActorCritic::new(fresh, tch::Device::Cpu)?;
            crate::weights::check_layout(&key, &latest.message.obs_layout)?;
            use lpnav_model::NamedState;
            let v = b.load_weights_update(&latest.message)?;
            (b, v, Some(sub))
        }
        (None, None) => bail!("give the backbone with --weights FILE or --follow RUN"),
    };
    let keys = bus.keys().clone();
    let telemetry = bus.publisher::<Telemetry>(&keys.telemetry(&args.stream))?;
    if args.wait_subscribers > 0.0 && !telemetry.wait_for_subscribers(Duration::from_secs_f64(args.wait_subscribers))? {
        eprintln!("lpnav deploy: no telemetry subscriber after {} s; starting anyway", args.wait_subscribers);
    }
    let (goal, goals) = match args.goal {
        Some(goal_body) => (GoalSource::Fixed { goal_body, speed: args.speed }, None),
        None => {
            eprintln!("lpnav deploy: taking goals from {} (a goal older than {} s stops the robot)", keys.goal(), cfg.command_timeout_s);
            (GoalSource::Bus, Some(bus.subscribe::<NavGoal>(&keys.goal())?))
        }
    };
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        std::fs::write(out.join("deploy_config.toml"), toml::to_string_pretty(&cfg)?)?;
    }
    let io = RuntimeIo { telemetry: Some(telemetry), goals, weights: weights_sub };
    let joint_names = robot.joint_names().to_vec();
    let mut runtime = Runtime::new(cfg.clone(), robot, joints, backbone, version, goal, io)?;
    if let Some(path) = &args.planner {
        let planner = crate::planner::PlannerDriver::load(path, &joint_names)?;
        eprintln!("lpnav deploy: local planner {:?} v{} from {}", planner.variant(), planner.version(), path.display());
        runtime = runtime.with_planner(planner);
    }
    let stop = stop_on_signals();
    let steps = args.duration.map(|d| (d * cfg.control_hz).round() as u64);
    let pb = match steps {
        Some(n) => indicatif::ProgressBar::new(n),
        None => indicatif::ProgressBar::new_spinner(),
    };
    pb.set_style(
        indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] {pos}/{len} steps {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    if !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        pb.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    eprintln!("lpnav deploy: {label}, backbone v{version}, telemetry on {}", keys.telemetry(&args.stream));
    let opts = RunOptions { duration_s: args.duration, realtime: !args.no_realtime };
    let started = Instant::now();
    let result = runtime.run(&opts, &stop, Some(&pb));
    pb.finish_and_clear();
    let link = link_report(runtime.robot());
    let summary = match result {
        Ok(summary) => summary,
        Err(e) => {
            eprint!("{link}");
            return Err(e.into());
        }
    };
    println!("{summary}");
    print!("{link}");
    println!("  wall time {:.1} s", started.elapsed().as_secs_f64());
    if let Some(out) = &args.out {
        std::fs::write(out.join("summary.txt"), format!("{summary}\n{link}"))?;
    }
    drop(runtime);
    bus.close()?;
    Ok(())
}

/// Publishes a goal at a fixed rate until the duration or Ctrl-C.
pub fn run_goal(args: &GoalArgs) -> anyhow::Result<()> {
    if !(args.rate > 0.0 && args.rate.is_finite()) {
        bail!("--rate {} must be a positive number of messages per second", args.rate);
    }
    let bus = args.bus.open(&args.source, "goal").map_err(|e| anyhow!("{e}"))?;
    let key = bus.keys().goal();
    let publisher = bus.publisher::<NavGoal>(&key)?;
    let stop = stop_on_signals();
    let period = Duration::from_secs_f64(1.0 / args.rate);
    let started = Instant::now();
    let mut sent = 0u64;
    eprintln!("lpnav goal: {:?} at {} m/s on {key}, {} Hz (Ctrl-C to stop)", args.goal, args.speed, args.rate);
    while !stop.load(Ordering::Relaxed) && args.duration.is_none_or(|d| started.elapsed().as_secs_f64() < d) {
        let stamp_ns = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
        publisher.send(&NavGoal { goal_body: args.goal, speed: args.speed, stamp_ns })?;
        sent += 1;
        std::thread::sleep(period);
    }
    println!("lpnav goal: sent {sent} goals in {:.1} s", started.elapsed().as_secs_f64());
    bus.close()?;
    Ok(())
}
