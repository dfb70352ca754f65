//! The three ToF groups cast with MuJoCo rays against the obstacle group.
//!
//! Not `mj_multiRay`: measured here, MuJoCo 4.0.0's `mj_multiRay` misses
//! geoms of mocap bodies (our obstacle pool) entirely. The rays see only the
//! pool's boxes, and the layout says where they are, so each group
//! intersects its rays with MuJoCo's own ray-geom routine (`mju_rayGeom`)
//! on just the boxes within range: the same distances `mj_ray` returns for
//! the obstacle group, without testing all 44 geoms of the model per ray.
use crate::scene::OBSTACLE_GROUP;
use crate::state::rotation_of;
use lpnav_mujoco::{Data, Model, NGROUP};
use lpnav_proto::layout::BoxObstacle;
use nalgebra::Vector3;

/// One mounted 8x8 group: origin and ray directions in the base frame.
#[derive(Debug, Clone)]
pub struct MountedGrid {
    pub origin_base: Vector3<f64>,
    /// 64 unit directions in the base frame, row-major.
    pub dirs_base: Vec<Vector3<f64>>,
}

/// Casts every zone of every group against the obstacle geom group.
pub struct TofCaster {
    pub grids: Vec<MountedGrid>,
    pub range: f64,
    /// Rays also return from the ground plane z = 0 (the training scene's
    /// floor), analytically: cheaper than `mj_ray` and exact for a plane.
    pub floor: bool,
    mask: [bool; NGROUP],
}

impl TofCaster {
    pub fn new(grids: Vec<MountedGrid>, range: f64) -> Self {
        let mut mask = [false; NGROUP];
        mask[OBSTACLE_GROUP as usize] = true;
        Self { grids, range, floor: false, mask }
    }

    /// Writes the distance of each zone in metres into `out` (len = 64 per
    /// group), `f32::INFINITY` where nothing is within range. `obstacles`
    /// are the layout's boxes (the only geoms the rays see): a group whose
    /// origin is farther than the range from every box footprint cannot hit
    /// anything, and is not cast at all (exact, and the common case on the
    /// flat stage and in open space).
    /// `pool_geoms[i]` is the geom of `obstacles[i]`.
    /// The three groups of `geometry` (the config's mounts) out to `range_m`.
    pub fn from_geometry(geometry: &lpnav_nav::raygrid::RayGeometry, range_m: f32) -> Self {
        let zones = geometry.dirs_base.len() / geometry.origins_base.len().max(1);
        let grids = (0..geometry.origins_base.len())
            .map(|g| MountedGrid {
                origin_base: geometry.origins_base[g].cast::<f64>(),
                dirs_base: geometry.dirs_base[zones * g..zones * (g + 1)].iter().map(|d| d.cast::<f64>()).collect(),
            })
            .collect();
        Self::new(grids, range_m as f64)
    }

    /// The same caster with ground returns on or off.
    pub fn with_floor(mut self, floor: bool) -> Self {
        self.floor = floor;
        if floor {
            self.mask[crate::scene::FLOOR_GROUP as usize] = true;
        }
        self
    }

    #[allow(clippy::too_many_arguments)]
    pub fn cast(
        &self,
        model: &Model,
        data: &Data,
        base_pos: [f64; 3],
        base_rot: &[f64; 9],
        obstacles: &[BoxObstacle],
        pool_geoms: &[usize],
        out: &mut [f32],
    ) {
        let mut k = 0;
        let mut near: Vec<usize> = Vec::with_capacity(obstacles.len());
        let (rot, base) = (rotation_of(base_rot), Vector3::from(base_pos));
        for g in &self.grids {
            let origin: [f64; 3] = (base + rot * g.origin_base).into();
            let reach = self.range as f32 + 0.01;
            near.clear();
            near.extend(
                obstacles
                    .iter()
                    .zip(pool_geoms)
                    .filter(|(b, _)| b.signed_distance([origin[0] as f32, origin[1] as f32]) <= reach)
                    .map(|(_, &geom)| geom),
            );
            for d in &g.dirs_base {
                let w: [f64; 3] = (rot * d).into();
                let mut hit = near.iter().filter_map(|&geom| data.ray_geom(model, geom, origin, w)).fold(f64::INFINITY, f64::min);
                if self.floor && origin[2] > 0.0 && w[2] < -1e-9 {
                    hit = hit.min(-origin[2] / w[2]);
                }
                out[k] = if hit <= self.range { hit as f32 } else { f32::INFINITY };
                k += 1;
            }
        }
    }

    /// The same cast with `mj_ray` over the whole obstacle group: the
    /// reference the fast path is tested against.
    pub fn cast_reference(&self, model: &Model, data: &Data, base_pos: [f64; 3], base_rot: &[f64; 9], out: &mut [f32]) {
        let mut k = 0;
        let (rot, base) = (rotation_of(base_rot), Vector3::from(base_pos));
        for g in &self.grids {
            let origin: [f64; 3] = (base + rot * g.origin_base).into();
            for d in &g.dirs_base {
                let w: [f64; 3] = (rot * d).into();
                out[k] = match data.ray(model, origin, w, Some(&self.mask), true, -1) {
                    Some(hit) if hit.dist <= self.range => hit.dist as f32,
                    _ => f32::INFINITY,
                };
                k += 1;
            }
        }
    }
}
