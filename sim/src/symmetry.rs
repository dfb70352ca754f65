//! The G1's left-right mirror in joint space, derived from the model.
//!
//! Reflecting the robot through its sagittal plane (y -> -y in the pelvis
//! frame) maps each joint onto its mirror twin (`left_*` <-> `right_*`,
//! the waist onto itself) and flips the joint's sign unless its axis is
//! mirror-invariant. Rotation axes are axial vectors: under the reflection
//! diag(1, -1, 1) an axis (ax, ay, az) becomes (-ax, ay, -az). So a pitch
//! joint (axis y) keeps its sign and roll and yaw joints (axes x, z) flip;
//! the table reads that off each joint's axis in the MJCF instead of
//! trusting names. Mirrored-sample augmentation (issue 13 section 2)
//! builds on this table.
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

/// `mirrored[i] = sign[i] * q[source[i]]` for actuator-ordered joint values
/// (positions relative to a mirror-symmetric nominal pose, velocities,
/// actions).
#[derive(Debug, Clone, PartialEq)]
pub struct JointMirror {
    pub source: Vec<usize>,
    pub sign: Vec<f32>,
}

impl JointMirror {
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

    /// The mirror image of actuator-ordered values.
    pub fn apply(&self, values: &[f32]) -> Vec<f32> {
        self.source.iter().zip(&self.sign).map(|(&s, &k)| k * values[s]).collect()
    }
}
