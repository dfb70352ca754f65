//! The three ToF groups cast with MuJoCo rays against the obstacle group.
//!
//! One `mj_ray` per zone rather than `mj_multiRay`: measured here, MuJoCo
//! 4.0.0's `mj_multiRay` misses geoms of mocap bodies (our obstacle pool)
//! entirely, and per the shared baselines it is no faster than 192 single
//! rays anyway.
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

/// Casts every zone of every group against the obstacle geom group.
pub struct TofCaster {
    pub grids: Vec<MountedGrid>,
    pub range: f64,
    mask: [bool; NGROUP],
}

impl TofCaster {
    pub fn new(grids: Vec<MountedGrid>, range: f64) -> Self {
        let mut mask = [false; NGROUP];
        mask[OBSTACLE_GROUP as usize] = true;
        Self { grids, range, mask }
    }

    /// Writes the distance of each zone in metres into `out` (len = 64 per
    /// group), `f32::INFINITY` where nothing is within range.
    pub fn cast(&self, model: &Model, data: &Data, base_pos: [f64; 3], base_rot: &[f64; 9], out: &mut [f32]) {
        let mut k = 0;
        for g in &self.grids {
            let o = body_to_world(base_rot, g.origin_base);
            let origin = [base_pos[0] + o[0], base_pos[1] + o[1], base_pos[2] + o[2]];
            for d in &g.dirs_base {
                let w = body_to_world(base_rot, *d);
                out[k] = match data.ray(model, origin, w, Some(&self.mask), true, -1) {
                    Some(hit) if hit.dist <= self.range => hit.dist as f32,
                    _ => f32::INFINITY,
                };
                k += 1;
            }
        }
    }
}
