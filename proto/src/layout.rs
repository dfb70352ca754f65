//! Obstacle layouts as data: what the simulator places, the teacher
//! rasterises and the pictures draw. Every obstacle is an oriented box on the
//! ground plane (walls, room boundaries and clutter alike), which keeps the
//! simulator's pre-allocated box pool, the occupancy grid and the renderer in
//! agreement by construction.
use serde::{Deserialize, Serialize};

/// Layout families of the paper (III-B) plus the curriculum's flat stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LayoutFamily {
    /// No obstacles: circular-command locomotion.
    Flat,
    /// One straight wall across the direct route; the robot must bypass it.
    OpenWall,
    /// Room boundaries, a central wall and box obstacles.
    Indoor,
    /// Flat ground with rough patches (optional final curriculum stage).
    Rough,
}

/// An oriented box standing on the ground.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BoxObstacle {
    /// Centre on the ground plane, world frame, m.
    pub center: [f32; 2],
    /// Half sizes along the box's own x and y axes, m.
    pub half_extents: [f32; 2],
    /// Rotation about world z, rad.
    pub yaw: f32,
    /// Height, m.
    pub height: f32,
}

impl BoxObstacle {
    /// Axis-aligned box.
    pub fn aabb(center: [f32; 2], half_extents: [f32; 2], height: f32) -> Self {
        Self { center, half_extents, yaw: 0.0, height }
    }
    /// Signed distance from a ground-plane point to the box footprint
    /// (negative inside).
    pub fn signed_distance(&self, p: [f32; 2]) -> f32 {
        let (s, c) = self.yaw.sin_cos();
        let dx = p[0] - self.center[0];
        let dy = p[1] - self.center[1];
        // Into the box frame.
        let lx = c * dx + s * dy;
        let ly = -s * dx + c * dy;
        let qx = lx.abs() - self.half_extents[0];
        let qy = ly.abs() - self.half_extents[1];
        let outside = (qx.max(0.0).powi(2) + qy.max(0.0).powi(2)).sqrt();
        outside + qx.max(qy).min(0.0)
    }
    /// The four footprint corners, counter-clockwise.
    pub fn corners(&self) -> [[f32; 2]; 4] {
        let (s, c) = self.yaw.sin_cos();
        let [hx, hy] = self.half_extents;
        [[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]
            .map(|[x, y]| [self.center[0] + c * x - s * y, self.center[1] + s * x + c * y])
    }
}

/// A planar pose, world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    pub x: f32,
    pub y: f32,
    pub yaw: f32,
}

/// A complete, reproducible scene: obstacles, spawn and sparse goal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LayoutSpec {
    pub family: LayoutFamily,
    /// Seed the layout was generated from (informational; the spec itself is
    /// the source of truth).
    pub seed: u64,
    /// World region of interest, [min_x, min_y, max_x, max_y], m: the extent
    /// an occupancy grid or a picture covers.
    pub bounds: [f32; 4],
    pub obstacles: Vec<BoxObstacle>,
    pub spawn: Pose2,
    /// The sparse key goal, world frame, m.
    pub goal: [f32; 2],
}

impl LayoutSpec {
    /// Distance from `p` to the nearest obstacle footprint (infinity if none).
    pub fn clearance(&self, p: [f32; 2]) -> f32 {
        self.obstacles.iter().map(|o| o.signed_distance(p)).fold(f32::INFINITY, f32::min)
    }
}

/// Most obstacles a layout may hold: the simulator's box pool and the
/// teacher's grid are sized for tens; this only bounds a corrupt file.
pub const MAX_OBSTACLES: usize = 4096;

impl LayoutSpec {
    /// Refuses a layout no consumer can use: a non-finite number, inverted
    /// bounds, a negative size, or an absurd obstacle count. The error names
    /// the field (and obstacle index).
    pub fn validate(&self) -> Result<(), crate::ValidationError> {
        use crate::ValidationError;
        let finite = |field: &'static str, vals: &[f32]| match crate::array::first_non_finite(vals) {
            Some(index) => Err(ValidationError::NonFinite { field, index, value: vals[index] }),
            None => Ok(()),
        };
        finite("bounds", &self.bounds)?;
        finite("spawn", &[self.spawn.x, self.spawn.y, self.spawn.yaw])?;
        finite("goal", &self.goal)?;
        let [x0, y0, x1, y1] = self.bounds;
        if !(x0 < x1 && y0 < y1) {
            return Err(ValidationError::Inconsistent {
                field: "bounds",
                reason: format!("[{x0}, {y0}, {x1}, {y1}] is not [min_x, min_y, max_x, max_y] with min < max"),
            });
        }
        if self.obstacles.len() > MAX_OBSTACLES {
            return Err(ValidationError::Inconsistent {
                field: "obstacles",
                reason: format!("{} obstacles, at most {MAX_OBSTACLES}", self.obstacles.len()),
            });
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            let vals = [o.center[0], o.center[1], o.half_extents[0], o.half_extents[1], o.yaw, o.height];
            if let Some(k) = crate::array::first_non_finite(&vals) {
                return Err(ValidationError::NonFinite { field: "obstacles", index: i, value: vals[k] });
            }
            if o.half_extents.iter().any(|&h| h < 0.0) || o.height < 0.0 {
                return Err(ValidationError::Inconsistent {
                    field: "obstacles",
                    reason: format!("obstacle {i}: negative size (half extents {:?}, height {})", o.half_extents, o.height),
                });
            }
        }
        Ok(())
    }
}
