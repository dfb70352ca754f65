//! Seeded obstacle layouts for the paper's task families, and their
//! placement into the model's pre-allocated box pool.
use lpnav_mujoco::{Data, Model, ObjType};
use lpnav_proto::layout::{BoxObstacle, LayoutFamily, LayoutSpec, Pose2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Knobs of the layout generators. Distances in metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LayoutConfig {
    /// Open wall: distance from spawn to the wall's near face. 2.5-4 m gives
    /// the ToF groups (4 m range) time to see the wall while walking at up to 1.2 m/s.
    pub wall_distance: [f32; 2],
    /// Open wall: wall length across the route. Long enough (2-4 m) that
    /// walking straight always collides, short enough to bypass in a few metres.
    pub wall_length: [f32; 2],
    /// Open wall: lateral offset of the wall centre from the direct route.
    pub wall_offset: [f32; 2],
    /// Open wall: distance from spawn to the goal, along the route.
    pub goal_distance: [f32; 2],
    /// Indoor: room side lengths (x, y).
    pub room_size: [f32; 2],
    /// Indoor: number of free-standing boxes.
    pub indoor_boxes: [u32; 2],
    /// Obstacle height; 1.5 m is above the torso-mounted sensors.
    pub obstacle_height: f32,
    /// Wall thickness.
    pub wall_thickness: f32,
    /// No obstacle within this distance of the spawn point or the goal.
    pub keep_clear: f32,
}

impl Default for LayoutConfig {
    fn default() -> Self {
        Self {
            wall_distance: [2.5, 4.0],
            wall_length: [2.0, 4.0],
            wall_offset: [-0.6, 0.6],
            goal_distance: [7.0, 9.0],
            room_size: [10.0, 8.0],
            indoor_boxes: [3, 6],
            obstacle_height: 1.5,
            wall_thickness: 0.1,
            keep_clear: 1.0,
        }
    }
}

fn range(rng: &mut ChaCha8Rng, r: [f32; 2]) -> f32 {
    if r[1] > r[0] {
        rng.random_range(r[0]..r[1])
    } else {
        r[0]
    }
}

/// Generates the layout of `family` for `seed`: same seed, same layout.
pub fn generate(cfg: &LayoutConfig, family: LayoutFamily, seed: u64) -> LayoutSpec {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x1a70_u64.rotate_left(32));
    let h = cfg.obstacle_height;
    match family {
        LayoutFamily::Flat | LayoutFamily::Rough => {
            let mut obstacles = Vec::new();
            if family == LayoutFamily::Rough {
                // Low steps the feet must clear; the ToF groups look over them.
                for _ in 0..12 {
                    let c: [f32; 2] = [rng.random_range(-8.0..8.0), rng.random_range(-8.0..8.0)];
                    if (c[0] * c[0] + c[1] * c[1]).sqrt() < cfg.keep_clear + 0.5 {
                        continue;
                    }
                    obstacles.push(BoxObstacle {
                        center: c,
                        half_extents: [rng.random_range(0.2..0.6), rng.random_range(0.2..0.6)],
                        yaw: rng.random_range(-1.5..1.5),
                        height: rng.random_range(0.02..0.06),
                    });
                }
            }
            LayoutSpec {
                family,
                seed,
                bounds: [-10.0, -10.0, 10.0, 10.0],
                obstacles,
                spawn: Pose2::default(),
                goal: [5.0, 0.0],
            }
        }
        LayoutFamily::OpenWall => {
            let d = range(&mut rng, cfg.wall_distance);
            let len = range(&mut rng, cfg.wall_length);
            let off = range(&mut rng, cfg.wall_offset);
            let goal = range(&mut rng, cfg.goal_distance).max(d + cfg.keep_clear + 1.0);
            let t = cfg.wall_thickness;
            LayoutSpec {
                family,
                seed,
                bounds: [-2.0, -6.0, goal + 2.0, 6.0],
                obstacles: vec![BoxObstacle::aabb([d + 0.5 * t, off], [0.5 * t, 0.5 * len], h)],
                spawn: Pose2::default(),
                goal: [goal, 0.0],
            }
        }
        LayoutFamily::Indoor => {
            let [sx, sy] = cfg.room_size;
            let t = cfg.wall_thickness;
            let (hx, hy) = (0.5 * sx, 0.5 * sy);
            let mut obstacles = vec![
                BoxObstacle::aabb([0.0, hy + 0.5 * t], [hx + t, 0.5 * t], h),
                BoxObstacle::aabb([0.0, -hy - 0.5 * t], [hx + t, 0.5 * t], h),
                BoxObstacle::aabb([hx + 0.5 * t, 0.0], [0.5 * t, hy + t], h),
                BoxObstacle::aabb([-hx - 0.5 * t, 0.0], [0.5 * t, hy + t], h),
            ];
            let spawn = Pose2 { x: -hx + 1.0, y: rng.random_range(-0.3 * hy..0.3 * hy), yaw: 0.0 };
            let goal = [hx - 1.0, rng.random_range(-0.3 * hy..0.3 * hy)];
            // Central wall from one side, leaving a passage on the other.
            let from_top = rng.random_bool(0.5);
            let wall_len = rng.random_range(0.45 * sy..0.65 * sy);
            let cy = if from_top { hy - 0.5 * wall_len } else { -hy + 0.5 * wall_len };
            obstacles.push(BoxObstacle::aabb([rng.random_range(-0.5..0.5), cy], [0.5 * t, 0.5 * wall_len], h));
            let n = rng.random_range(cfg.indoor_boxes[0]..=cfg.indoor_boxes[1].max(cfg.indoor_boxes[0]));
            let mut placed = 0;
            let mut tries = 0;
            while placed < n && tries < 200 {
                tries += 1;
                let b = BoxObstacle {
                    center: [rng.random_range(-hx + 0.8..hx - 0.8), rng.random_range(-hy + 0.8..hy - 0.8)],
                    half_extents: [rng.random_range(0.2..0.5), rng.random_range(0.2..0.5)],
                    yaw: rng.random_range(-0.8..0.8),
                    height: h,
                };
                let clear = |p: [f32; 2]| b.signed_distance(p) > cfg.keep_clear;
                if clear([spawn.x, spawn.y]) && clear(goal) {
                    obstacles.push(b);
                    placed += 1;
                }
            }
            LayoutSpec { family, seed, bounds: [-hx - 0.5, -hy - 0.5, hx + 0.5, hy + 0.5], obstacles, spawn, goal }
        }
    }
}

/// [`generate`], then drops clutter boxes (last placed first) until the
/// teacher's A-star finds a route from spawn to goal. Returns the layout and
/// the nominal route length L_obj (None for obstacle-free layouts, whose
/// route is the straight line). Room walls and the open wall are never
/// dropped: a layout whose structure blocks the goal is a generator bug and
/// is returned with `None`.
pub fn generate_reachable(cfg: &LayoutConfig, family: LayoutFamily, seed: u64, teacher: &lpnav_teacher::TeacherConfig) -> (LayoutSpec, Option<f32>) {
    let mut layout = generate(cfg, family, seed);
    if layout.obstacles.is_empty() || family == LayoutFamily::Rough {
        return (layout, None);
    }
    // Indoor: 4 room walls and the central wall are structure.
    let structure = if family == LayoutFamily::Indoor { 5 } else { layout.obstacles.len() };
    loop {
        match lpnav_teacher::Teacher::new(teacher.clone(), &layout) {
            Ok(t) => return (layout, Some(t.route_length())),
            Err(_) if layout.obstacles.len() > structure => {
                layout.obstacles.pop();
            }
            Err(_) => return (layout, None),
        }
    }
}

/// The pooled obstacles of a model (a mocap body with one box geom each), in name order.
#[derive(Debug, Clone)]
pub struct ObstaclePool {
    pub geoms: Vec<usize>,
    pub bodies: Vec<usize>,
}

#[derive(Debug, thiserror::Error)]
#[error("layout has {needed} obstacles but the model's pool holds {capacity}; raise `obstacle_pool` in the env config")]
pub struct PoolTooSmall {
    pub needed: usize,
    pub capacity: usize,
}

impl ObstaclePool {
    pub fn find(model: &Model) -> Self {
        let name = |i: usize| format!("{}{i:02}", crate::scene::OBSTACLE_PREFIX);
        let (geoms, bodies) = (0..)
            .map_while(|i| Some((model.id(ObjType::Geom, &name(i))?, model.id(ObjType::Body, &name(i))?)))
            .unzip();
        Self { geoms, bodies }
    }

    /// Moves the pool's boxes to the layout's obstacles and parks the rest,
    /// in the model (sizes, default poses) and in `data` (live mocap poses;
    /// takes effect at its next forward/step).
    pub fn apply(&self, model: &mut Model, data: &mut Data, layout: &LayoutSpec) -> Result<(), PoolTooSmall> {
        if layout.obstacles.len() > self.geoms.len() {
            return Err(PoolTooSmall { needed: layout.obstacles.len(), capacity: self.geoms.len() });
        }
        for (i, (&g, &b)) in self.geoms.iter().zip(&self.bodies).enumerate() {
            match layout.obstacles.get(i) {
                Some(o) => model.set_mocap_box(
                    b,
                    g,
                    [o.center[0] as f64, o.center[1] as f64, 0.5 * o.height as f64],
                    o.yaw as f64,
                    [o.half_extents[0] as f64, o.half_extents[1] as f64, 0.5 * o.height as f64],
                ),
                None => model.set_mocap_box(b, g, [500.0 + 2.0 * i as f64, 500.0, -5.0], 0.0, [0.01, 0.01, 0.01]),
            }
            let mut pos = [0.0; 3];
            pos.copy_from_slice(&model.body_pos()[3 * b..3 * b + 3]);
            let mut quat = [0.0; 4];
            quat.copy_from_slice(&model.body_quat()[4 * b..4 * b + 4]);
            data.set_mocap_pose(model, b, pos, quat);
        }
        Ok(())
    }
}
