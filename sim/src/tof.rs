//! The three ToF groups cast with MuJoCo rays against the obstacle group.
use crate::scene::OBSTACLE_GROUP;
use crate::state::body_to_world;
use lpnav_mujoco::{Data, Model, NGROUP};

/// One mounted 8x8 group: origin and ray directions in the base frame.
#[derive(Debug, Clone)]
pub struct MountedGrid {
    pub origin_base: [f64; 3],
    /// 64 unit directions in the base frame, row-major.
    pub dirs_base: Vec<[f64; 3]>,
}

/// Casts every zone of every group; writes normalised returns (1 = none)
/// into `out` (len = 64 * groups) and raw distances into `dist_scratch`.
pub struct TofCaster {
    pub grids: Vec<MountedGrid>,
    pub range: f64,
    mask: [bool; NGROUP],
    dirs_world: Vec<f64>,
    dist: Vec<f64>,
    geom: Vec<i32>,
}

impl TofCaster {
    pub fn new(grids: Vec<MountedGrid>, range: f64) -> Self {
        let mut mask = [false; NGROUP];
        mask[OBSTACLE_GROUP as usize] = true;
        let n = grids.iter().map(|g| g.dirs_base.len()).max().unwrap_or(0);
        Self { grids, range, mask, dirs_world: vec![0.0; 3 * n], dist: vec![0.0; n], geom: vec![0; n] }
    }

    pub fn cast(&mut self, model: &Model, data: &mut Data, base_pos: [f64; 3], base_rot: &[f64; 9], out: &mut [f32]) {
        let mut k = 0;
        for g in &self.grids {
            let o = body_to_world(base_rot, g.origin_base);
            let origin = [base_pos[0] + o[0], base_pos[1] + o[1], base_pos[2] + o[2]];
            for (i, d) in g.dirs_base.iter().enumerate() {
                let w = body_to_world(base_rot, *d);
                self.dirs_world[3 * i..3 * i + 3].copy_from_slice(&w);
            }
            let n = g.dirs_base.len();
            data.multi_ray(
                model,
                origin,
                &self.dirs_world[..3 * n],
                Some(&self.mask),
                true,
                -1,
                self.range,
                &mut self.dist[..n],
                &mut self.geom[..n],
            );
            for i in 0..n {
                out[k] = if self.dist[i] < 0.0 { 1.0 } else { (self.dist[i] / self.range).clamp(0.0, 1.0) as f32 };
                k += 1;
            }
        }
    }
}
