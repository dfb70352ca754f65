//! Time of one distiller step with the default config (64 windows x
//! (16 + 32) steps) on one libtorch thread, on synthetic dead-reckoning
//! demos: `cargo run -p lpnav-distill --example train_step_bench [--release]`.
use lpnav_distill::replay::synthetic_chunk;
use lpnav_distill::{DistillConfig, Distiller};
use lpnav_model::PlannerVariant;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    for variant in [PlannerVariant::DeadReckoning, PlannerVariant::Odometry] {
        let cfg = DistillConfig::default();
        let mut distiller = Distiller::new(variant, &cfg)?;
        let d = distiller.planner().obs_dim();
        // 64 envs x 256 steps: more distinct windows than one batch draws.
        for i in 0..4 {
            distiller.add_demo("bench", &synthetic_chunk(variant, d, 64, 64, i))?;
        }
        distiller.train(3, None)?; // warm-up (allocator, first-touch)
        let steps = 20;
        let started = Instant::now();
        let summary = distiller.train(steps, None)?;
        let s = started.elapsed().as_secs_f64();
        let per_step = s / steps as f64;
        let samples = (cfg.windows_per_batch * cfg.sequence_len()) as f64;
        println!(
            "{variant:?}: {:.1} ms/step on {} thread(s): {:.0} window samples/s ({:.0} labelled samples/s, {} per step incl. burn-in), loss {:.4}",
            per_step * 1e3,
            tch::get_num_threads(),
            samples / per_step,
            summary.samples_per_s(),
            samples,
            summary.last_loss,
        );
    }
    Ok(())
}
