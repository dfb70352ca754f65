//! Geometry and timing of the three VL53L8CX-style time-of-flight groups
//! (front, left, right; 8x8 zones each). This module owns where the zones
//! point, where the sensors sit on the robot, how ranges become the
//! normalised `[0, 1]` grids the policy sees, the 12 Hz sample-and-hold
//! against the 50 Hz policy, an optional noise/dropout model, and an analytic
//! ray-versus-box caster for the physics-free proxy body. The MuJoCo env casts
//! the same base-frame rays with `mj_ray`, so both agree by construction.
use crate::error::{check, ConfigError, InputError};
use crate::NavRng;
use lpnav_proto::layout::BoxObstacle;
use lpnav_proto::messages::{RAY_GROUPS, RAY_ZONES};
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// One observation of all three groups: front, left, right, each 8x8
/// row-major (the layout of `Telemetry::rays`).
pub type RayFrame = [f32; RAY_GROUPS * RAY_ZONES];

/// Index of the front group in a [`RayFrame`].
pub const FRONT: usize = 0;
/// Index of the left group in a [`RayFrame`].
pub const LEFT: usize = 1;
/// Index of the right group in a [`RayFrame`].
pub const RIGHT: usize = 2;

/// The zones of one group within a frame.
pub fn group(frame: &RayFrame, index: usize) -> &[f32] {
    &frame[index * RAY_ZONES..(index + 1) * RAY_ZONES]
}

/// Zone layout, field of view, range and rate of one ToF group.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RaycastGrid {
    /// Zone rows. rows x cols must equal 64: the wire format fixes 3 x 64 rays.
    pub rows: usize,
    /// Zone columns.
    pub cols: usize,
    /// Full field of view of each axis, deg (square). 45 deg is the VL53L8CX's.
    pub fov_deg: f32,
    /// Maximum range, m; beyond it a zone reads "no return" (normalised 1).
    /// 4 m is the paper's d_max.
    pub range_m: f32,
    /// Sensor update rate, Hz; the policy sees each reading held until the next.
    pub update_hz: f32,
}

impl Default for RaycastGrid {
    fn default() -> Self {
        Self { rows: 8, cols: 8, fov_deg: 45.0, range_m: 4.0, update_hz: 12.0 }
    }
}

impl RaycastGrid {
    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        if self.rows * self.cols != RAY_ZONES {
            return Err(ConfigError::Inconsistent {
                field: format!("{prefix}.rows/cols"),
                reason: format!(
                    "{} x {} = {} zones, but the ray frame carries exactly {RAY_ZONES} per group",
                    self.rows,
                    self.cols,
                    self.rows * self.cols
                ),
            });
        }
        check::positive(&format!("{prefix}.fov_deg"), self.fov_deg)?;
        check::at_most(&format!("{prefix}.fov_deg"), self.fov_deg, 179.0, "below 180 deg")?;
        check::positive(&format!("{prefix}.range_m"), self.range_m)?;
        check::positive(&format!("{prefix}.update_hz"), self.update_hz)
    }

    /// Flat index of a zone: row-major, row 0 at the top.
    pub fn zone_index(&self, row: usize, col: usize) -> usize {
        row * self.cols + col
    }

    /// Horizontal angle of a column's centre, rad, positive to the left.
    /// Column 0 is the leftmost seen from behind the sensor.
    pub fn column_azimuth(&self, col: usize) -> f32 {
        (0.5 - (col as f32 + 0.5) / self.cols as f32) * self.fov_deg.to_radians()
    }

    /// Vertical angle of a row's centre, rad, positive up. Row 0 is the top.
    pub fn row_elevation(&self, row: usize) -> f32 {
        (0.5 - (row as f32 + 0.5) / self.rows as f32) * self.fov_deg.to_radians()
    }

    /// Unit direction of every zone centre in the sensor frame (x forward,
    /// y left, z up), row-major.
    ///
    /// The zones are a flat SPAD array behind a lens, so each row lies in one
    /// plane through the sensor and so does each column: the direction is
    /// `normalise([1, tan(az), tan(el)])`, whose horizontal angle
    /// `atan2(y, x)` is exactly the column angle and whose vertical angle
    /// `atan2(z, x)` is exactly the row angle.
    pub fn zone_directions(&self) -> Vec<Vector3<f32>> {
        let mut dirs = Vec::with_capacity(self.rows * self.cols);
        for r in 0..self.rows {
            let tz = self.row_elevation(r).tan();
            for c in 0..self.cols {
                let ty = self.column_azimuth(c).tan();
                let n = (1.0 + ty * ty + tz * tz).sqrt();
                dirs.push(Vector3::new(1.0 / n, ty / n, tz / n));
            }
        }
        dirs
    }

    /// Range in metres to the normalised reading: `dist / range` in `[0, 1]`,
    /// 1 = no return or beyond range. A negative value (MuJoCo's "no hit" is
    /// -1), NaN or infinity all mean no return.
    pub fn normalise(&self, dist_m: f32) -> f32 {
        if dist_m.is_finite() && dist_m >= 0.0 {
            (dist_m / self.range_m).min(1.0)
        } else {
            1.0
        }
    }

    /// Normalised reading back to metres; a NaN reads as no return (range).
    pub fn denormalise(&self, rho: f32) -> f32 {
        if rho.is_nan() {
            self.range_m
        } else {
            rho.clamp(0.0, 1.0) * self.range_m
        }
    }
}

/// Where one ToF group sits on the robot, in the base (pelvis) frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorMount {
    /// Label used in logs.
    pub name: String,
    /// Sensor origin in the base frame (x forward, y left, z up), m.
    pub pos: Vector3<f32>,
    /// Rotation of the sensor's forward axis about base z, deg, CCW positive.
    pub yaw_deg: f32,
    /// Tilt about the sensor's y axis after the yaw, deg; positive tilts the
    /// forward axis down (right-hand rule about a y axis pointing left).
    pub pitch_deg: f32,
}

impl Default for SensorMount {
    fn default() -> Self {
        RayMounts::default().front
    }
}

impl SensorMount {
    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        for (i, v) in self.pos.iter().enumerate() {
            check::finite(&format!("{prefix}.pos[{i}]"), *v)?;
        }
        check::finite(&format!("{prefix}.yaw_deg"), self.yaw_deg)?;
        check::finite(&format!("{prefix}.pitch_deg"), self.pitch_deg)?;
        check::at_most(&format!("{prefix}.pitch_deg"), self.pitch_deg.abs(), 90.0, "within +-90 deg")
    }

    /// Rotation taking sensor-frame vectors into the base frame:
    /// `Rz(yaw) * Ry(pitch)`.
    pub fn rotation(&self) -> Rotation3<f32> {
        Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw_deg.to_radians())
            * Rotation3::from_axis_angle(&Vector3::y_axis(), self.pitch_deg.to_radians())
    }
}

/// The three groups of the paper: front, left and right.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RayMounts {
    /// Forward-looking group. Default 0.10 m ahead of and 0.20 m above the
    /// pelvis, on the chest: about 1 m above the ground standing, which keeps
    /// the legs and the swinging arms out of its cone and, at zero pitch
    /// ("base-aligned" in the paper), the floor out of its upper rows.
    pub front: SensorMount,
    /// Left-looking group (yaw +90 deg), on the left chest side 0.10 m off the
    /// centreline at the same height, so it sees the wall a bypass runs along.
    pub left: SensorMount,
    /// Right-looking group (yaw -90 deg), mirror of the left one.
    pub right: SensorMount,
}

impl Default for RayMounts {
    fn default() -> Self {
        let mount =
            |name: &str, [x, y, z]: [f32; 3], yaw_deg: f32| SensorMount {
                name: name.to_owned(),
                pos: Vector3::new(x, y, z),
                yaw_deg,
                pitch_deg: 0.0,
            };
        Self {
            front: mount("front", [0.10, 0.0, 0.20], 0.0),
            // The side groups sit at the chest's front corners: 10 cm
            // further back they look into the upper arms (30 of 64 zones
            // at the nominal pose, sim/tests/ray_view.rs).
            left: mount("left", [0.10, 0.10, 0.20], 90.0),
            right: mount("right", [0.10, -0.10, 0.20], -90.0),
        }
    }
}

impl RayMounts {
    /// The mounts in frame order (front, left, right).
    pub fn in_frame_order(&self) -> [&SensorMount; RAY_GROUPS] {
        [&self.front, &self.left, &self.right]
    }

    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        self.front.validate(&format!("{prefix}.front"))?;
        self.left.validate(&format!("{prefix}.left"))?;
        self.right.validate(&format!("{prefix}.right"))
    }
}

/// Optional range noise and zone dropout, off by default so that the
/// benchmark's sensors are ideal unless a run asks otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RayNoise {
    /// Apply the model at all.
    pub enabled: bool,
    /// Gaussian range noise, absolute part, m. 0.015 m is roughly the
    /// VL53L8CX's short-range accuracy.
    pub std_m: f32,
    /// Gaussian range noise, part proportional to the range. 0.03 reflects the
    /// few-percent accuracy the sensor has at long range indoors.
    pub std_fraction: f32,
    /// Probability that a zone with a return reads "no return" instead (an
    /// invalid target status on the real sensor). 0.02: a few zones per frame.
    pub dropout_prob: f32,
}

impl Default for RayNoise {
    fn default() -> Self {
        Self { enabled: false, std_m: 0.015, std_fraction: 0.03, dropout_prob: 0.02 }
    }
}

impl RayNoise {
    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check::non_negative(&format!("{prefix}.std_m"), self.std_m)?;
        check::non_negative(&format!("{prefix}.std_fraction"), self.std_fraction)?;
        check::unit_interval(&format!("{prefix}.dropout_prob"), self.dropout_prob)
    }

    /// Perturbs ranges in metres in place. Zones without a return stay
    /// without one; noisy ranges are clipped at zero.
    pub fn apply(&self, dists_m: &mut [f32], range_m: f32, rng: &mut NavRng) {
        if !self.enabled {
            return;
        }
        for d in dists_m.iter_mut() {
            if !(d.is_finite() && *d >= 0.0 && *d < range_m) {
                continue;
            }
            if rng.random::<f32>() < self.dropout_prob {
                *d = f32::INFINITY;
                continue;
            }
            let std = self.std_m + self.std_fraction * *d;
            *d = (*d + std * standard_normal(rng)).max(0.0);
        }
    }
}

/// One draw from N(0, 1) by Box-Muller (keeps the crate off `rand_distr`).
pub(crate) fn standard_normal(rng: &mut NavRng) -> f32 {
    let u1 = 1.0 - rng.random::<f32>(); // (0, 1]: ln stays finite
    let u2 = rng.random::<f32>();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// What the sensors make of the ground.
///
/// A base-aligned group ~1 m up with a 45 deg field of view meets the floor
/// with its lower rows: the bottom row (19.7 deg down) at ~2.9 m, inside the
/// 4 m range. A real ToF reports those returns, so training casts against
/// the ground plane too and the backbone and planner learn on what the
/// robot will see. The safety filter and the route gate must not brake for
/// the floor: they read [`obstacle_frame`], where a zone whose return lies
/// at (or beyond) the range its ray meets the ground at, given the base
/// height and attitude of the reading, reads "no return".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FloorConfig {
    /// Rays return from the ground plane z = 0. Off: only obstacles return
    /// (an idealised sensor that no real robot has).
    pub returns: bool,
    /// A return at least `(1 - this)` times the zone's predicted ground
    /// range counts as the floor in the obstacle view. 0.1: absorbs a few
    /// centimetres of base-height and attitude error at the bottom row's
    /// 2.9 m, while a 0.8 m box stays an obstacle until ~0.1 m before the
    /// floor line would be.
    pub tolerance_fraction: f32,
}

impl Default for FloorConfig {
    fn default() -> Self {
        Self { returns: true, tolerance_fraction: 0.1 }
    }
}

impl FloorConfig {
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check::non_negative(&format!("{prefix}.tolerance_fraction"), self.tolerance_fraction)?;
        check::at_most(&format!("{prefix}.tolerance_fraction"), self.tolerance_fraction, 0.5, "at most 0.5")
    }
}

/// Everything about the three sensor groups.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Zone layout, field of view, range and rate, shared by all groups.
    pub grid: RaycastGrid,
    /// Where each group sits on the robot.
    pub mounts: RayMounts,
    /// Optional noise and dropout.
    pub noise: RayNoise,
    /// Ground returns, and how the obstacle view discounts them.
    pub floor: FloorConfig,
}

impl SensorConfig {
    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        self.grid.validate(&format!("{prefix}.grid"))?;
        self.mounts.validate(&format!("{prefix}.mounts"))?;
        self.noise.validate(&format!("{prefix}.noise"))?;
        self.floor.validate(&format!("{prefix}.floor"))
    }
}

/// The obstacle view of a normalised frame: zones whose reading is the
/// ground (at least `1 - tolerance` of the range `floor_m` says the zone's
/// ray meets the ground at) read "no return"; everything nearer stays.
pub fn obstacle_frame(rays: &RayFrame, floor_m: &RayFrame, grid: &RaycastGrid, tolerance: f32) -> RayFrame {
    let mut out = *rays;
    for (o, f) in out.iter_mut().zip(floor_m) {
        let floor_rho = grid.normalise(*f);
        // A NaN reading stays NaN: the filter treats it as a fault, not as floor.
        if floor_rho < 1.0 && *o >= floor_rho * (1.0 - tolerance) {
            *o = 1.0;
        }
    }
    out
}

/// Decides, step by step, when a slower sensor produces a new reading.
///
/// The policy runs at 50 Hz and the sensor at 12 Hz; 50/12 is not an
/// integer, so re-sampling every k steps would run the sensor at 10 or
/// 12.5 Hz. Instead the elapsed time is accumulated in whole microseconds
/// (exact in integer arithmetic, so rounding never drifts the sensor clock)
/// and a reading is due whenever the phase `elapsed * hz` passes the next
/// whole number: exactly 12 readings per second, 4 or 5 steps apart.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleHold {
    rate_hz: f64,
    elapsed_us: u64,
    readings: u64,
    started: bool,
}

impl SampleHold {
    /// A clock for a sensor updating at `rate_hz` (validated by the owning
    /// config; a non-positive rate never re-samples after the first tick).
    pub fn new(rate_hz: f32) -> Self {
        Self { rate_hz: f64::from(rate_hz), elapsed_us: 0, readings: 0, started: false }
    }

    /// Forgets the history: the next tick samples (a reading at episode start).
    pub fn reset(&mut self) {
        self.elapsed_us = 0;
        self.readings = 0;
        self.started = false;
    }

    /// Advances by one policy step of `dt` seconds and says whether this step
    /// takes a new reading. The first tick after a reset takes time zero's
    /// reading without advancing the clock; a negative or NaN `dt` advances
    /// nothing.
    pub fn tick(&mut self, dt: f32) -> bool {
        if !self.started {
            self.started = true;
            return true;
        }
        let dt_us = if dt > 0.0 { (f64::from(dt) * 1e6).round() as u64 } else { 0 };
        self.elapsed_us = self.elapsed_us.saturating_add(dt_us);
        // The small epsilon absorbs the rounding of `hz * t` when a reading
        // instant coincides with a step (every 0.5 s at 12 Hz / 50 Hz).
        let due = (self.elapsed_us as f64 * self.rate_hz / 1e6 + 1e-9).floor() as u64;
        if due > self.readings {
            self.readings = due;
            true
        } else {
            false
        }
    }
}

/// Base-frame ray geometry of all three groups, computed once from the grid
/// and mounts: the MuJoCo env feeds these to `mj_ray` after rotating them by
/// the pelvis orientation; the proxy body casts them against boxes.
#[derive(Debug, Clone, PartialEq)]
pub struct RayGeometry {
    /// Sensor origins in the base frame, frame order.
    pub origins_base: [Vector3<f32>; RAY_GROUPS],
    /// Unit zone directions in the base frame, frame order, 3 x 64.
    pub dirs_base: Vec<Vector3<f32>>,
}

impl RayGeometry {
    pub fn new(grid: &RaycastGrid, mounts: &RayMounts) -> Self {
        let sensor_dirs = grid.zone_directions();
        let mounts = mounts.in_frame_order();
        let origins_base = mounts.map(|m| m.pos);
        let dirs_base = mounts
            .iter()
            .flat_map(|m| {
                let r = m.rotation();
                sensor_dirs.iter().map(move |d| r * d)
            })
            .collect();
        Self { origins_base, dirs_base }
    }

    /// Ray origins and directions in the world frame for a base at
    /// `base_pos` with orientation `base_rot` (base -> world).
    pub fn world_rays(
        &self,
        base_pos: Vector3<f32>,
        base_rot: &Rotation3<f32>,
    ) -> ([Vector3<f32>; RAY_GROUPS], Vec<Vector3<f32>>) {
        let origins = self.origins_base.map(|o| base_pos + base_rot * o);
        let dirs = self.dirs_base.iter().map(|d| base_rot * d).collect();
        (origins, dirs)
    }

    /// Casts all 192 rays against `boxes` (and the ground plane z = 0 when
    /// `floor`), writing metres (infinity = no hit).
    #[allow(clippy::too_many_arguments)]
    pub fn cast_frame(
        &self,
        base_pos: Vector3<f32>,
        base_rot: &Rotation3<f32>,
        boxes: &[BoxObstacle],
        range_m: f32,
        floor: bool,
        out: &mut RayFrame,
    ) {
        let (origins, dirs) = self.world_rays(base_pos, base_rot);
        for (g, origin) in origins.iter().enumerate() {
            for z in 0..RAY_ZONES {
                let i = g * RAY_ZONES + z;
                let hit = cast_one(*origin, dirs[i], boxes, range_m);
                out[i] = if floor { hit.min(ground_range(*origin, dirs[i], range_m)) } else { hit };
            }
        }
    }

    /// The range at which each zone's ray meets the ground plane z = 0 for a
    /// base at height `base_z` with orientation `base_rot`, m (infinity if
    /// it never does within `range_m`).
    pub fn floor_ranges(&self, base_z: f32, base_rot: &Rotation3<f32>, range_m: f32) -> RayFrame {
        // Only heights matter for the ground plane; no world-ray vectors are kept.
        let mut out = [f32::INFINITY; RAY_GROUPS * RAY_ZONES];
        for (g, origin_base) in self.origins_base.iter().enumerate() {
            let origin = Vector3::new(0.0, 0.0, base_z) + base_rot * origin_base;
            for z in 0..RAY_ZONES {
                let i = g * RAY_ZONES + z;
                out[i] = ground_range(origin, base_rot * self.dirs_base[i], range_m);
            }
        }
        out
    }
}

/// Distance along unit `dir` from `origin` to the plane z = 0, if within
/// `range_m` and in front of the sensor; infinity otherwise.
pub fn ground_range(origin: Vector3<f32>, dir: Vector3<f32>, range_m: f32) -> f32 {
    if origin.z <= 0.0 || dir.z >= -1e-6 {
        return f32::INFINITY;
    }
    let t = -origin.z / dir.z;
    if t <= range_m {
        t
    } else {
        f32::INFINITY
    }
}

/// One sensor suite as the policy sees it: geometry, noise, the 12 Hz hold
/// and the held normalised frame.
#[derive(Debug, Clone)]
pub struct RaySensor {
    grid: RaycastGrid,
    noise: RayNoise,
    floor: FloorConfig,
    geometry: RayGeometry,
    hold: SampleHold,
    held: RayFrame,
    /// `held` with the ground returns removed (what filter and gate read).
    held_obstacles: RayFrame,
    scratch_m: RayFrame,
}

impl RaySensor {
    pub fn new(cfg: &SensorConfig) -> Result<Self, ConfigError> {
        cfg.validate("sensors")?;
        Ok(Self {
            grid: cfg.grid.clone(),
            noise: cfg.noise.clone(),
            floor: cfg.floor.clone(),
            geometry: RayGeometry::new(&cfg.grid, &cfg.mounts),
            hold: SampleHold::new(cfg.grid.update_hz),
            held: [1.0; RAY_GROUPS * RAY_ZONES],
            held_obstacles: [1.0; RAY_GROUPS * RAY_ZONES],
            scratch_m: [f32::INFINITY; RAY_GROUPS * RAY_ZONES],
        })
    }

    pub fn grid(&self) -> &RaycastGrid {
        &self.grid
    }

    pub fn geometry(&self) -> &RayGeometry {
        &self.geometry
    }

    /// The last held normalised frame.
    pub fn held(&self) -> &RayFrame {
        &self.held
    }

    /// The held frame with its ground returns removed, for the safety
    /// filter and the route gate ([`obstacle_frame`]; the same as
    /// [`held`](Self::held) when the readings were taken without a pose).
    pub fn held_obstacles(&self) -> &RayFrame {
        &self.held_obstacles
    }

    /// Whether casts should include the ground plane.
    pub fn floor_returns(&self) -> bool {
        self.floor.returns
    }

    /// [`observe`](Self::observe) for a body whose base height and
    /// orientation at the reading are known: also refreshes the obstacle view.
    pub fn observe_posed(
        &mut self,
        dt: f32,
        rng: &mut NavRng,
        base_z: f32,
        base_rot: &Rotation3<f32>,
        cast: impl FnOnce(&mut RayFrame),
    ) -> (&RayFrame, bool) {
        let (_, fresh) = self.observe(dt, rng, cast);
        if fresh && self.floor.returns {
            let floor_m = self.geometry.floor_ranges(base_z, base_rot, self.grid.range_m);
            self.held_obstacles = obstacle_frame(&self.held, &floor_m, &self.grid, self.floor.tolerance_fraction);
        }
        (&self.held, fresh)
    }

    /// New episode: clears the held frame (all "no return") and makes the
    /// next observation take a fresh reading.
    pub fn reset(&mut self) {
        self.hold.reset();
        self.held = [1.0; RAY_GROUPS * RAY_ZONES];
        self.held_obstacles = [1.0; RAY_GROUPS * RAY_ZONES];
    }

    /// One policy step. When a reading is due, `cast` fills raw ranges in
    /// metres (any negative or non-finite value = no return), noise is
    /// applied and the frame is normalised and held. Returns the held frame
    /// and whether it is new; `cast` is not called otherwise, which saves
    /// four of every five raycast batches in the simulator.
    pub fn observe(&mut self, dt: f32, rng: &mut NavRng, cast: impl FnOnce(&mut RayFrame)) -> (&RayFrame, bool) {
        let fresh = self.hold.tick(dt);
        if fresh {
            self.scratch_m = [f32::INFINITY; RAY_GROUPS * RAY_ZONES];
            cast(&mut self.scratch_m);
            self.noise.apply(&mut self.scratch_m, self.grid.range_m, rng);
            for (h, d) in self.held.iter_mut().zip(&self.scratch_m) {
                *h = self.grid.normalise(*d);
            }
            self.held_obstacles = self.held;
        }
        (&self.held, fresh)
    }
}

/// Distance along `dir` from `origin` to the first box hit within `range_m`,
/// or infinity. Boxes stand on z = 0 and rise to their height; the floor
/// itself is never hit. An origin inside a box reads 0.
pub fn cast_one(origin: Vector3<f32>, dir: Vector3<f32>, boxes: &[BoxObstacle], range_m: f32) -> f32 {
    let n = dir.norm();
    if n.is_nan() || n <= 0.0 {
        return f32::INFINITY;
    }
    let dir = dir / n;
    boxes.iter().filter_map(|b| ray_box(origin, dir, b, range_m)).fold(f32::INFINITY, f32::min)
}

/// [`cast_one`] for many directions from one origin (one sensor group).
pub fn cast_boxes(origin: Vector3<f32>, dirs_world: &[Vector3<f32>], boxes: &[BoxObstacle], range_m: f32) -> Vec<f32> {
    dirs_world.iter().map(|d| cast_one(origin, *d, boxes, range_m)).collect()
}

/// [`cast_boxes`] into a caller's buffer, which must match `dirs_world`.
pub fn cast_boxes_into(
    origin: Vector3<f32>,
    dirs_world: &[Vector3<f32>],
    boxes: &[BoxObstacle],
    range_m: f32,
    out: &mut [f32],
) -> Result<(), InputError> {
    if out.len() != dirs_world.len() {
        return Err(InputError::LengthMismatch {
            field: "out",
            against: "dirs_world",
            expected: dirs_world.len(),
            found: out.len(),
        });
    }
    for (o, d) in out.iter_mut().zip(dirs_world) {
        *o = cast_one(origin, *d, boxes, range_m);
    }
    Ok(())
}

/// Slab test of a unit ray against one oriented box, in the box's frame.
fn ray_box(origin: Vector3<f32>, dir: Vector3<f32>, b: &BoxObstacle, range_m: f32) -> Option<f32> {
    if b.height.is_nan() || b.height <= 0.0 {
        return None;
    }
    // Into the box's frame (centred on its footprint, axes along its sides):
    // the inverse yaw written out, one sin_cos per box instead of a matrix.
    let (s, c) = b.yaw.sin_cos();
    let into_box = |v: Vector3<f32>| Vector3::new(c * v.x + s * v.y, -s * v.x + c * v.y, v.z);
    let o = into_box(origin - Vector3::new(b.center[0], b.center[1], 0.0));
    let d = into_box(dir);
    let lo = [-b.half_extents[0], -b.half_extents[1], 0.0];
    let hi = [b.half_extents[0], b.half_extents[1], b.height];
    let (mut t_near, mut t_far) = (0.0f32, range_m);
    for k in 0..3 {
        if d[k].abs() < 1e-9 {
            // Parallel to this slab: inside it for all t, or never.
            if o[k] < lo[k] || o[k] > hi[k] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[k];
        let (mut ta, mut tb) = ((lo[k] - o[k]) * inv, (hi[k] - o[k]) * inv);
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        t_near = t_near.max(ta);
        t_far = t_far.min(tb);
        if t_near > t_far {
            return None;
        }
    }
    Some(t_near)
}

/// A row-major `[f64; 9]` rotation (MuJoCo's `xmat`), body -> world, in
/// f32: the MuJoCo boundary converts once per reading.
pub fn rotation_from_row_major(r: &[f64; 9]) -> Rotation3<f32> {
    Rotation3::from_matrix_unchecked(Matrix3::from_row_slice(&r.map(|v| v as f32)))
}

/// The rotation of a quaternion (w, x, y, z; normalised here), body -> world.
pub fn rotation_from_quat_wxyz(q: [f64; 4]) -> Rotation3<f32> {
    let [w, x, y, z] = q.map(|v| v as f32);
    UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)).to_rotation_matrix()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeded_rng;
    use proptest::prelude::*;

    fn close(a: f32, b: f32, tol: f32) -> bool {
        (a - b).abs() < tol
    }

    #[test]
    fn zone_directions_are_unit_row_major_top_left_first() {
        let g = RaycastGrid::default();
        let dirs = g.zone_directions();
        assert_eq!(dirs.len(), 64);
        for d in &dirs {
            assert!(close(d.norm(), 1.0, 1e-5));
            assert!(d[0] > 0.0, "every zone looks forward");
        }
        let top_left = dirs[g.zone_index(0, 0)];
        let bottom_right = dirs[g.zone_index(7, 7)];
        assert!(top_left[1] > 0.0 && top_left[2] > 0.0, "row 0 is up, col 0 is left: {top_left:?}");
        assert!(bottom_right[1] < 0.0 && bottom_right[2] < 0.0, "{bottom_right:?}");
        // Zone 1 is right of zone 0 in the same row.
        assert!(dirs[1][1] < dirs[0][1] && close(dirs[1][2] / dirs[1][0], dirs[0][2] / dirs[0][0], 1e-6));
    }

    #[test]
    fn zone_angles_follow_the_fov_pitch() {
        let g = RaycastGrid::default();
        let dirs = g.zone_directions();
        let pitch = 45f32.to_radians() / 8.0;
        // Column 0 centre sits at +3.5 zone pitches, row 7 at -3.5.
        let d = dirs[g.zone_index(7, 0)];
        assert!(close(d[1].atan2(d[0]), 3.5 * pitch, 1e-5));
        assert!(close(d[2].atan2(d[0]), -3.5 * pitch, 1e-5));
        // Column 4 is just right of centre.
        let d = dirs[g.zone_index(3, 4)];
        assert!(close(d[1].atan2(d[0]), -0.5 * pitch, 1e-5));
        assert!(close(d[2].atan2(d[0]), 0.5 * pitch, 1e-5));
    }

    #[test]
    fn normalise_maps_no_return_to_one() {
        let g = RaycastGrid::default();
        assert_eq!(g.normalise(2.0), 0.5);
        assert_eq!(g.normalise(0.0), 0.0);
        assert_eq!(g.normalise(4.0), 1.0);
        assert_eq!(g.normalise(9.0), 1.0);
        assert_eq!(g.normalise(-1.0), 1.0, "mj_ray's no-hit");
        assert_eq!(g.normalise(f32::INFINITY), 1.0);
        assert_eq!(g.normalise(f32::NAN), 1.0);
        assert_eq!(g.denormalise(0.25), 1.0);
        assert_eq!(g.denormalise(f32::NAN), 4.0);
    }

    #[test]
    fn grid_validation_names_the_field() {
        let g = RaycastGrid { rows: 8, cols: 4, ..RaycastGrid::default() };
        let e = g.validate("sensors.grid").unwrap_err().to_string();
        assert!(e.contains("sensors.grid.rows/cols") && e.contains("32"), "{e}");
        let g = RaycastGrid { range_m: -1.0, ..RaycastGrid::default() };
        let e = g.validate("sensors.grid").unwrap_err().to_string();
        assert!(e.contains("sensors.grid.range_m"), "{e}");
    }

    #[test]
    fn default_mounts_look_forward_left_and_right() {
        let geo = RayGeometry::new(&RaycastGrid::default(), &RayMounts::default());
        assert_eq!(geo.dirs_base.len(), 192);
        let mean = |g: usize| {
            geo.dirs_base[g * 64..(g + 1) * 64].iter().sum::<Vector3<f32>>() / 64.0
        };
        let (f, l, r) = (mean(FRONT), mean(LEFT), mean(RIGHT));
        assert!(f[0] > 0.9 && f[1].abs() < 1e-5, "{f:?}");
        assert!(l[1] > 0.9 && l[0].abs() < 1e-5, "{l:?}");
        assert!(r[1] < -0.9 && r[0].abs() < 1e-5, "{r:?}");
        // Left sensor, column 0 (its left) points backwards: image left of a
        // sensor looking left is the robot's rear.
        assert!(geo.dirs_base[LEFT * 64][0] < 0.0);
    }

    #[test]
    fn quaternion_and_row_major_rotations_agree() {
        // 90 deg about z: body x points along world y.
        let h = std::f64::consts::FRAC_PI_4;
        let q = rotation_from_quat_wxyz([h.cos(), 0.0, 0.0, h.sin()]);
        let r = rotation_from_row_major(&[0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        for (a, b) in q.matrix().iter().zip(r.matrix().iter()) {
            assert!(close(*a, *b, 1e-6), "{q:?} vs {r:?}");
        }
        assert_eq!(r * Vector3::x(), Vector3::y());
    }

    #[test]
    fn positive_pitch_tilts_down() {
        let m = SensorMount { pitch_deg: 10.0, ..SensorMount::default() };
        let fwd = m.rotation() * Vector3::x();
        assert!(fwd[2] < 0.0 && close(fwd[2], -(10f32.to_radians().sin()), 1e-6));
    }

    #[test]
    fn sample_hold_gives_twelve_readings_per_second_four_or_five_steps_apart() {
        let mut h = SampleHold::new(12.0);
        let fired: Vec<usize> = (0..500).filter(|_| h.tick(0.02)).collect();
        assert_eq!(fired[0], 0, "a reading at episode start");
        for second in 0..10 {
            let n = fired.iter().filter(|&&s| s / 50 == second).count();
            assert_eq!(n, 12, "second {second}");
        }
        for w in fired.windows(2) {
            let gap = w[1] - w[0];
            assert!(gap == 4 || gap == 5, "gap {gap} at step {}", w[0]);
        }
        // Hand-computed: reading k falls on step ceil(k * 50 / 12).
        assert_eq!(&fired[..6], &[0, 5, 9, 13, 17, 21]);
        assert_eq!(fired[6], 25, "the instant 0.5 s coincides with a step");
    }

    #[test]
    fn sample_hold_without_time_passing_never_resamples() {
        let mut h = SampleHold::new(12.0);
        assert!(h.tick(0.0), "time zero's reading");
        assert!((0..100).all(|_| !h.tick(0.0)));
        assert!((0..100).all(|_| !h.tick(f32::NAN)));
        h.reset();
        assert!(h.tick(0.02), "reset re-arms the first reading");
    }

    #[test]
    fn sample_hold_stays_exact_over_an_hour() {
        let mut h = SampleHold::new(12.0);
        let n = (0..50 * 3600).filter(|_| h.tick(0.02)).count();
        assert_eq!(n, 12 * 3600);
    }

    #[test]
    fn sensor_holds_readings_between_updates() {
        let mut sensor = RaySensor::new(&SensorConfig::default()).unwrap();
        let mut rng = seeded_rng(0);
        let mut calls = 0;
        for step in 0..5 {
            let (frame, fresh) = sensor.observe(0.02, &mut rng, |out| {
                calls += 1;
                out.fill(1.0 + step as f32);
            });
            assert_eq!(fresh, step == 0 || step == 5);
            assert_eq!(frame[0], 0.25, "held from step 0's 1 m reading");
        }
        assert_eq!(calls, 1);
        let (frame, fresh) = sensor.observe(0.02, &mut rng, |out| out.fill(2.0));
        assert!(fresh);
        assert_eq!(frame[100], 0.5);
    }

    #[test]
    fn noise_is_off_by_default_and_reproducible_when_on() {
        let mut d = [1.0f32; 64];
        RayNoise::default().apply(&mut d, 4.0, &mut seeded_rng(1));
        assert!(d.iter().all(|&v| v == 1.0));
        let noise = RayNoise { enabled: true, dropout_prob: 0.5, ..RayNoise::default() };
        let run = |seed| {
            let mut d = [1.0f32; 64];
            noise.apply(&mut d, 4.0, &mut seeded_rng(seed));
            d
        };
        let (a, b) = (run(7), run(7));
        assert_eq!(a, b);
        let dropped = a.iter().filter(|v| v.is_infinite()).count();
        assert!((16..=48).contains(&dropped), "about half dropped: {dropped}");
        assert!(a.iter().filter(|v| v.is_finite()).all(|&v| (v - 1.0).abs() < 0.3 && v != 1.0));
    }

    #[test]
    fn cast_hits_a_wall_at_the_expected_distance() {
        let wall = BoxObstacle::aabb([3.0, 0.0], [0.1, 2.0], 1.5);
        // Face at x = 2.9; origin at x = 0, height 1 m.
        let d = cast_one(Vector3::new(0.0, 0.0, 1.0), Vector3::new(1.0, 0.0, 0.0), &[wall], 4.0);
        assert!(close(d, 2.9, 1e-5), "{d}");
        // Oblique ray 30 deg to the left reaches the face at 2.9 / cos 30.
        let a = 30f32.to_radians();
        let d = cast_one(Vector3::new(0.0, 0.0, 1.0), Vector3::new(a.cos(), a.sin(), 0.0), &[wall], 4.0);
        assert!(close(d, 2.9 / a.cos(), 1e-4), "{d}");
        // Over the top: the wall is 1.5 m high, the ray climbs past it.
        let up = Vector3::new(1.0, 0.0, 0.5);
        assert!(cast_one(Vector3::new(0.0, 0.0, 1.0), up, &[wall], 4.0).is_infinite());
        // Beyond range.
        assert!(cast_one(Vector3::new(-2.0, 0.0, 1.0), Vector3::new(1.0, 0.0, 0.0), &[wall], 4.0).is_infinite());
        // Pointing away.
        assert!(cast_one(Vector3::new(0.0, 0.0, 1.0), Vector3::new(-1.0, 0.0, 0.0), &[wall], 4.0).is_infinite());
    }

    #[test]
    fn cast_ignores_the_floor_and_takes_the_nearest_box() {
        let near = BoxObstacle::aabb([2.0, 0.0], [0.2, 0.2], 0.5);
        let far = BoxObstacle::aabb([3.0, 0.0], [0.2, 0.2], 2.0);
        // A downward ray that misses the low box hits neither box nor floor.
        assert!(cast_one(Vector3::new(0.0, 0.0, 1.0), Vector3::new(1.0, 0.0, -1.0), &[near, far], 4.0).is_infinite());
        let d = cast_one(Vector3::new(0.0, 0.0, 0.3), Vector3::new(1.0, 0.0, 0.0), &[far, near], 4.0);
        assert!(close(d, 1.8, 1e-5), "{d}");
        let d = cast_one(Vector3::new(2.0, 0.0, 0.3), Vector3::new(1.0, 0.0, 0.0), &[near], 4.0);
        assert_eq!(d, 0.0, "origin inside a box");
    }

    #[test]
    fn cast_handles_rotated_boxes() {
        // A 45-deg rotated square: its corner points at the origin.
        let h = 0.5f32;
        let b = BoxObstacle { center: [2.0, 0.0], half_extents: [h, h], yaw: 45f32.to_radians(), height: 1.0 };
        let d = cast_one(Vector3::new(0.0, 0.0, 0.5), Vector3::new(1.0, 0.0, 0.0), &[b], 4.0);
        assert!(close(d, 2.0 - h * 2f32.sqrt(), 1e-5), "{d}");
    }

    #[test]
    fn cast_into_checks_lengths() {
        let mut out = [0.0; 2];
        let e = cast_boxes_into(Vector3::zeros(), &[Vector3::x()], &[], 4.0, &mut out).unwrap_err();
        assert!(e.to_string().contains("`out` has 2 entries, expected 1"), "{e}");
        let v = cast_boxes(Vector3::zeros(), &[Vector3::x(), Vector3::y()], &[], 4.0);
        assert!(v.iter().all(|d| d.is_infinite()));
    }

    proptest! {
        /// The slab distance agrees with the box's own signed distance for
        /// horizontal rays: the hit point lies on the footprint boundary and
        /// the footprint SDF is positive just before it.
        #[test]
        fn horizontal_hits_land_on_the_footprint(cx in -3.0f32..3.0, cy in -3.0f32..3.0,
                                                 hx in 0.1f32..1.0, hy in 0.1f32..1.0,
                                                 yaw in -3.0f32..3.0, az in -std::f32::consts::PI..std::f32::consts::PI) {
            let b = BoxObstacle { center: [cx, cy], half_extents: [hx, hy], yaw, height: 1.0 };
            prop_assume!(b.signed_distance([0.0, 0.0]) > 0.01);
            let dir = Vector3::new(az.cos(), az.sin(), 0.0);
            let d = cast_one(Vector3::new(0.0, 0.0, 0.5), dir, &[b], 10.0);
            if d.is_finite() {
                let hit = [dir[0] * d, dir[1] * d];
                prop_assert!(b.signed_distance(hit).abs() < 1e-3);
                let before = [dir[0] * (d - 0.01), dir[1] * (d - 0.01)];
                prop_assert!(b.signed_distance(before) > 0.0);
            } else {
                // A miss: sampling along the ray never enters the footprint.
                for k in 0..200 {
                    let t = k as f32 * 0.05;
                    prop_assert!(b.signed_distance([dir[0] * t, dir[1] * t]) > -1e-3);
                }
            }
        }
    }
}
