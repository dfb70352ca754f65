//! `lpnav demo`: N G1 envs on the training model, PD holding the nominal pose
//! in an open-wall scene, stepped for a few simulated seconds.
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use lpnav_mujoco::{ffi, Data};
use lpnav_proto::layout::LayoutFamily;
use lpnav_sim::layouts::{generate, LayoutConfig, ObstaclePool};
use lpnav_sim::robot::{GainPreset, RobotConfig, G1};
use lpnav_sim::scene;
use std::time::Instant;

#[derive(clap::Args)]
pub struct DemoArgs {
    /// Number of envs (each owns a model copy with its own layout).
    #[arg(long, default_value_t = 4)]
    envs: usize,
    /// Simulated seconds per env.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Layout seed of the first env.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(args: DemoArgs) -> Result<()> {
    lpnav_mujoco::enable_timers();
    let t_load = Instant::now();
    let base = scene::load_training_model(16, &scene::default_cache_dir()).context("loading the G1 training model")?;
    let load_s = t_load.elapsed().as_secs_f64();
    // The menagerie's stiff position gains hold the pose without a policy.
    let cfg = RobotConfig { gains: GainPreset::Uniform { kp: 500.0, kd: 10.0 }, ..Default::default() };
    let layout_cfg = LayoutConfig::default();
    let mut envs = Vec::new();
    for i in 0..args.envs {
        let mut model = base.try_clone().context("copying the model")?;
        model.set_timestep(0.005);
        let g1 = G1::configure(&mut model, &cfg)?;
        let layout = generate(&layout_cfg, LayoutFamily::OpenWall, args.seed + i as u64);
        let mut data = Data::new(&model);
        g1.reset_pose(&model, &mut data, layout.spawn.x as f64, layout.spawn.y as f64, layout.spawn.yaw as f64);
        ObstaclePool::find(&model).apply(&mut model, &mut data, &layout)?;
        data.forward(&model);
        envs.push((model, data, g1, layout));
    }
    let steps = (args.seconds / 0.005).round() as u64;
    let bar = ProgressBar::new(steps);
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} physics steps  {per_sec}  eta {eta}")?);
    let start = Instant::now();
    let mut min_z = f64::INFINITY;
    for s in 0..steps {
        for (model, data, g1, _) in envs.iter_mut() {
            let q0 = g1.q0.clone();
            data.ctrl_mut().copy_from_slice(&q0);
            data.step(model);
            min_z = min_z.min(data.xpos(g1.pelvis)[2]);
        }
        if s % 50 == 0 {
            bar.set_position(s);
        }
    }
    bar.finish_and_clear();
    let wall = start.elapsed().as_secs_f64();
    let total = steps as f64 * envs.len() as f64;
    println!("lpnav demo: {} G1 envs x {:.1} s simulated (open-wall layouts, seeds {}..)", envs.len(), args.seconds, args.seed);
    println!("  model load            {:.3} s ({} geoms, {} bytes)", load_s, base.ngeom(), base.size_bytes());
    println!("  physics steps         {:.0} in {:.2} s = {:.0} mj_step/s (single thread)", total, wall, total / wall);
    println!("  realtime factor       {:.1}x per env", args.seconds * envs.len() as f64 / wall / envs.len() as f64);
    println!("  lowest pelvis height  {:.3} m ({})", min_z, if min_z > 0.7 { "stood" } else { "FELL" });
    let (_, data, _, _) = &envs[0];
    let t = data.timers();
    let per = |k: u32| {
        let (d, n) = t[k as usize];
        if n > 0 { 1e6 * d / n as f64 } else { 0.0 }
    };
    println!(
        "  MuJoCo timers (env 0) step {:.1} us = position {:.1} + collision {:.1} + constraint {:.1} us",
        per(ffi::mjtTimer_mjTIMER_STEP),
        per(ffi::mjtTimer_mjTIMER_POSITION),
        per(ffi::mjtTimer_mjTIMER_POS_COLLISION),
        per(ffi::mjtTimer_mjTIMER_CONSTRAINT)
    );
    if min_z <= 0.7 {
        anyhow::bail!("the G1 fell during the demo (pelvis at {min_z:.3} m)");
    }
    Ok(())
}
