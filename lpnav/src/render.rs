//! `lpnav render`: a top-down PNG of a layout with the robot's path, goal,
//! waypoints and the latest ray returns.
use anyhow::{Context, Result};
use lpnav_nav::angles::{body_bearing, distance};
use lpnav_nav::proxy::ProxyBody;
use lpnav_nav::raygrid::RayGeometry;
use lpnav_proto::layout::LayoutFamily;
use lpnav_proto::messages::Command;
use lpnav_sim::env::{Driver, EnvConfig, G1Env};
use lpnav_sim::layouts;
use lpnav_sim::render::{save_scene, SceneOverlay};
use lpnav_sim::robot::GainPreset;
use lpnav_sim::scene;
use std::path::PathBuf;

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Body {
    /// The planar proxy body, driven straight at the goal (R1).
    Proxy,
    /// The MuJoCo G1 holding its pose under stiff PD gains (no policy yet).
    G1,
}

#[derive(clap::Args)]
pub struct RenderArgs {
    /// Layout family.
    #[arg(long, value_parser = parse_family, default_value = "open_wall")]
    family: LayoutFamily,
    /// Layout seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Which body to roll out.
    #[arg(long, value_enum, default_value = "proxy")]
    body: Body,
    /// Seconds to roll out before drawing.
    #[arg(long, default_value_t = 15.0)]
    seconds: f32,
    /// Output PNG.
    #[arg(long, default_value = "render.png")]
    png: PathBuf,
}

pub fn parse_family(s: &str) -> Result<LayoutFamily, String> {
    match s {
        "flat" => Ok(LayoutFamily::Flat),
        "open_wall" => Ok(LayoutFamily::OpenWall),
        "indoor" => Ok(LayoutFamily::Indoor),
        "rough" => Ok(LayoutFamily::Rough),
        other => Err(format!("unknown layout family `{other}` (flat, open_wall, indoor, rough)")),
    }
}

pub fn run(args: RenderArgs) -> Result<()> {
    let mut cfg = EnvConfig { family: args.family, seed: args.seed, driver: Driver::GoalSeeking, ..Default::default() };
    let geometry = RayGeometry::new(&cfg.nav.sensors.grid, &cfg.nav.sensors.mounts);
    let range = cfg.nav.sensors.grid.range_m;
    let (layout, path, pose, frame, title) = match args.body {
        Body::Proxy => {
            let layout = layouts::generate(&cfg.layouts, args.family, args.seed);
            let mut body = ProxyBody::new(&cfg.nav)?;
            body.reset(layout.spawn);
            let mut path = vec![[layout.spawn.x, layout.spawn.y]];
            let mut frame = [1.0; 192];
            let steps = (args.seconds / 0.02) as usize;
            for _ in 0..steps {
                let cmd = Command { dpsi: body_bearing(body.pose(), layout.goal), speed: 1.0 };
                let s = body.step(cmd, &layout, 0.02);
                path.push([s.pose.x, s.pose.y]);
                frame = s.rays;
                if distance([s.pose.x, s.pose.y], layout.goal) < 0.5 || s.hard_collision {
                    break;
                }
            }
            let title = format!("{:?} seed {} - proxy body, R1 (straight at the goal)", args.family, args.seed);
            (layout, path, body.pose(), frame, title)
        }
        Body::G1 => {
            cfg.robot.gains = GainPreset::Uniform { kp: 500.0, kd: 10.0 };
            let base = scene::load_training_model(cfg.obstacle_pool, &scene::default_cache_dir()).context("loading the G1")?;
            let mut env = G1Env::new(&base, &cfg, 0)?;
            let mut path = vec![];
            for _ in 0..(args.seconds / 0.02) as usize {
                env.step(&[0.0; 29])?;
                path.push([env.pose().x, env.pose().y]);
            }
            let title = format!("{:?} seed {} - MuJoCo G1 (stiff PD, no policy)", args.family, args.seed);
            (env.layout().clone(), path, env.pose(), *env.rays(), title)
        }
    };
    let overlay = SceneOverlay {
        path: &path,
        pose: Some(pose),
        footprint_m: cfg.nav.proxy.footprint_radius_m,
        waypoints: &[],
        rays: Some((&geometry, 0.78, &frame, range)),
        title: &title,
    };
    save_scene(&args.png, &layout, &overlay, 900).with_context(|| format!("writing {}", args.png.display()))?;
    println!("wrote {} ({} path points)", args.png.display(), path.len());
    println!("MuJoCo offscreen frame: skipped (the mujoco-core wheel's libmujoco is built without a GL context here)");
    Ok(())
}
