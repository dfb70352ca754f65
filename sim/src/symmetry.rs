//! The G1's left-right mirror, derived from the model and the sensor
//! mounts: in joint space, and over the backbone's whole observation.
//!
//! Reflecting the robot through its sagittal plane (y -> -y in the pelvis
//! frame) maps each joint onto its mirror twin (`left_*` <-> `right_*`,
//! the waist onto itself) and flips the joint's sign unless its axis is
//! mirror-invariant. Rotation axes are axial vectors: under the reflection
//! diag(1, -1, 1) an axis (ax, ay, az) becomes (-ax, ay, -az). So a pitch
//! joint (axis y) keeps its sign and roll and yaw joints (axes x, z) flip;
//! the table reads that off each joint's axis in the MJCF instead of
//! trusting names. [`ObsMirror`] extends it to every observation term and
//! the rays (matched by reflecting each ray's origin and direction), for
//! mirrored-sample augmentation in PPO (issue 13 section 2).
//!
//! ```no_run
//! use lpnav_sim::{robot::{RobotConfig, G1}, scene, symmetry::ObsMirror};
//! let mut model = scene::load_training_model(16, &scene::default_cache_dir())?;
//! let g1 = G1::configure(&mut model, &RobotConfig::default())?;
//! use lpnav_nav::raygrid::{RayGeometry, RayMounts, RaycastGrid};
//! let rays = RayGeometry::new(&RaycastGrid::default(), &RayMounts::default());
//! let mirror = ObsMirror::new(&model, &g1, &rays)?;
//! assert_eq!(mirror.actor.len(), lpnav_sim::obs::backbone_actor().dim());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
use crate::robot::G1;
use lpnav_mujoco::Model;

/// The mirror twin of a joint or body name: `left_*` <-> `right_*`; a name
/// on the midline (waist, torso, pelvis) is its own twin.
pub fn twin_name(name: &str) -> String {
    if let Some(rest) = name.strip_prefix("left_") {
        format!("right_{rest}")
    } else if let Some(rest) = name.strip_prefix("right_") {
        format!("left_{rest}")
    } else {
        name.to_string()
    }
}

/// A reflection as data: `mirrored[i] = sign[i] * x[source[i]]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SignedPermutation {
    pub source: Vec<usize>,
    pub sign: Vec<f32>,
}

/// The joint table: actuator-ordered joint values (positions relative to
/// the mirror-symmetric nominal pose, velocities, actions).
pub type JointMirror = SignedPermutation;

impl SignedPermutation {
    pub fn len(&self) -> usize {
        self.source.len()
    }

    pub fn is_empty(&self) -> bool {
        self.source.is_empty()
    }

    /// Appends `entries` (source, sign) as the next values.
    fn extend(&mut self, entries: impl IntoIterator<Item = (usize, f32)>) {
        for (source, sign) in entries {
            self.source.push(source);
            self.sign.push(sign);
        }
    }

    /// Whether mirroring twice gives back every value.
    pub fn is_involution(&self) -> bool {
        self.source.iter().enumerate().all(|(i, &s)| {
            s < self.len() && self.source[s] == i && self.sign[i] * self.sign[s] == 1.0
        })
    }

    /// Reads the table off `model`'s joints; an error names a joint whose
    /// twin is missing or whose axis does not mirror onto the twin's.
    pub fn from_model(model: &Model, g1: &G1) -> Result<Self, String> {
        let axis_of = |i: usize| -> [f64; 3] {
            let j = model.actuator_trnid()[2 * i] as usize;
            let a = &model.jnt_axis()[3 * j..3 * j + 3];
            [a[0], a[1], a[2]]
        };
        let (mut source, mut sign) = (Vec::new(), Vec::new());
        for (i, name) in g1.joint_names.iter().enumerate() {
            let twin = twin_name(name);
            let t = g1
                .joint_names
                .iter()
                .position(|n| *n == twin)
                .ok_or_else(|| format!("joint `{name}` has no mirror twin `{twin}` among the actuated joints"))?;
            let a = axis_of(i);
            let reflected = [-a[0], a[1], -a[2]];
            let b = axis_of(t);
            let dot: f64 = reflected.iter().zip(&b).map(|(x, y)| x * y).sum();
            let s = if (dot - 1.0).abs() < 1e-6 {
                1.0
            } else if (dot + 1.0).abs() < 1e-6 {
                -1.0
            } else {
                return Err(format!("joint `{name}` (axis {a:?}) does not mirror onto `{twin}` (axis {b:?})"));
            };
            source.push(t);
            sign.push(s);
        }
        Ok(Self { source, sign })
    }

    /// The mirror image of `values` (as long as this table).
    pub fn apply(&self, values: &[f32]) -> Vec<f32> {
        self.source.iter().zip(&self.sign).map(|(&s, &k)| k * values[s]).collect()
    }
}

/// The mirror of the backbone's actor and critic observations and of its
/// action, each a [`SignedPermutation`] over the layouts of [`crate::obs`].
#[derive(Debug, Clone, PartialEq)]
pub struct ObsMirror {
    pub actor: SignedPermutation,
    pub critic: SignedPermutation,
    pub action: SignedPermutation,
}

impl ObsMirror {
    /// Builds the tables term by term; an error names a term without a
    /// mirror rule (a layout change must say how it mirrors), a joint
    /// without a twin, or a ray whose reflection no sensor casts.
    pub fn new(model: &Model, g1: &G1, rays: &lpnav_nav::raygrid::RayGeometry) -> Result<Self, String> {
        let joints = JointMirror::from_model(model, g1)?;
        let ray_block = ray_mirror(rays)?;
        let layout = |l: crate::obs::ObsLayout| -> Result<SignedPermutation, String> {
            let mut out = SignedPermutation::default();
            let rays_at = l.span("rays_front").map(|(at, _)| at);
            for term in &l.terms {
                let at = out.len();
                let (x, y, z) = ((0, 1.0), (1, 1.0), (2, 1.0));
                let flip = |(i, _): (usize, f32)| (i, -1.0);
                // Sources within the term, then moved to its offset.
                let within = |entries: Vec<(usize, f32)>| -> Vec<(usize, f32)> { entries.into_iter().map(|(i, k)| (at + i, k)).collect() };
                let entries: Vec<(usize, f32)> = match term.name {
                    // Axial vectors: x and z flip, y stays.
                    "base_ang_vel" => within(vec![flip(x), y, flip(z)]),
                    // Polar vectors: y flips.
                    "projected_gravity" | "base_lin_vel" => within(vec![x, flip(y), z]),
                    // (heading error, speed): turning left becomes turning right.
                    "command" => within(vec![(0, -1.0), (1, 1.0)]),
                    "joint_pos" | "joint_vel" | "last_action" => within(joints.source.iter().copied().zip(joints.sign.iter().copied()).collect()),
                    // The legs swap roles: the clock moves half a period
                    // (the gait terms put the right foot's stance at phase
                    // + 0.5), so (sin, cos) -> (-sin, -cos).
                    "gait_phase" => within(vec![(0, -1.0), (1, -1.0)]),
                    // A group's rays come from the twin group: sources are
                    // offsets from the first ray value.
                    "rays_front" | "rays_left" | "rays_right" => {
                        let group = ["rays_front", "rays_left", "rays_right"].iter().position(|n| *n == term.name).unwrap_or(0);
                        let first = rays_at.ok_or("ray terms without rays_front")?;
                        let zones = ray_block.len() / 3;
                        (group * zones..(group + 1) * zones).map(|k| (first + ray_block.source[k], ray_block.sign[k])).collect()
                    }
                    "height_scan" => {
                        let (nx, ny) = crate::obs::HEIGHT_SCAN;
                        within((0..nx).flat_map(|i| (0..ny).map(move |j| (i * ny + (ny - 1 - j), 1.0))).collect())
                    }
                    "foot_contact" => within(vec![(1, 1.0), (0, 1.0)]),
                    other => return Err(format!("observation term `{other}` of {} has no mirror rule", l.name)),
                };
                if entries.len() != term.size {
                    return Err(format!("mirror of `{}` has {} values, the layout {}", term.name, entries.len(), term.size));
                }
                out.extend(entries);
            }
            if !out.is_involution() {
                return Err(format!("the mirror of {} is not its own inverse", l.name));
            }
            Ok(out)
        };
        Ok(Self { actor: layout(crate::obs::backbone_actor())?, critic: layout(crate::obs::backbone_critic())?, action: joints })
    }

    /// The tables of the robot and sensors an env config builds (loads the
    /// training model; the learner calls this once).
    pub fn of_env(cfg: &crate::env::EnvConfig) -> Result<Self, String> {
        let mut model = crate::scene::load_training_model(cfg.obstacle_pool, &crate::scene::default_cache_dir())
            .map_err(|e| format!("loading the training model for the mirror tables: {e}"))?;
        let g1 = G1::configure(&mut model, &cfg.robot).map_err(|e| e.to_string())?;
        let rays = lpnav_nav::raygrid::RayGeometry::new(&cfg.nav.sensors.grid, &cfg.nav.sensors.mounts);
        Self::new(&model, &g1, &rays)
    }
}

/// Rays in frame order (front, left, right; 64 each): the ray whose origin
/// and direction are the reflection of ray k's sees, in the mirrored world,
/// what ray k sees in this one.
pub fn ray_mirror(rays: &lpnav_nav::raygrid::RayGeometry) -> Result<SignedPermutation, String> {
    let zones = rays.dirs_base.len() / rays.origins_base.len().max(1);
    let reflect = |v: &nalgebra::Vector3<f32>| nalgebra::Vector3::new(v.x, -v.y, v.z);
    let mut out = SignedPermutation { source: vec![usize::MAX; rays.dirs_base.len()], sign: vec![1.0; rays.dirs_base.len()] };
    for (k, d) in rays.dirs_base.iter().enumerate() {
        let (origin, dir) = (reflect(&rays.origins_base[k / zones]), reflect(d));
        let twin = rays.dirs_base.iter().enumerate().position(|(t, e)| {
            (rays.origins_base[t / zones] - origin).norm() < 1e-4 && (e - dir).norm() < 1e-4
        });
        let Some(t) = twin else {
            return Err(format!("ray {k} (group {}, zone {}) has no mirror image: the sensor mounts are not left-right symmetric", k / zones, k % zones));
        };
        out.source[t] = k;
    }
    Ok(out)
}
