//! Observation layouts as named, documented lists of terms with sizes.
//!
//! The layout of each observation vector is data, not code: the env writes
//! terms in this order, `lpnav describe obs` prints it, and the fingerprint
//! travels with the weights so that a runtime refuses weights trained on
//! another layout.

/// One named slice of an observation vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObsTerm {
    pub name: &'static str,
    pub size: usize,
    pub doc: &'static str,
}

/// An ordered list of terms.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ObsLayout {
    pub name: &'static str,
    pub terms: Vec<ObsTerm>,
}

impl ObsLayout {
    pub fn dim(&self) -> usize {
        self.terms.iter().map(|t| t.size).sum()
    }
    /// Offset and size of a term.
    pub fn span(&self, name: &str) -> Option<(usize, usize)> {
        let mut off = 0;
        for t in &self.terms {
            if t.name == name {
                return Some((off, t.size));
            }
            off += t.size;
        }
        None
    }
    /// `name:v1:term=size,term=size,...`: equal fingerprints mean the same layout.
    pub fn fingerprint(&self) -> String {
        let body: Vec<String> = self.terms.iter().map(|t| format!("{}={}", t.name, t.size)).collect();
        format!("{}:v1:{}", self.name, body.join(","))
    }
    /// A table for humans.
    pub fn describe(&self) -> String {
        let mut s = format!("{} ({} values)\n", self.name, self.dim());
        let mut off = 0;
        for t in &self.terms {
            s.push_str(&format!("  [{:>4}..{:>4})  {:<18} {:>4}  {}\n", off, off + t.size, t.name, t.size, t.doc));
            off += t.size;
        }
        s
    }
}

const fn term(name: &'static str, size: usize, doc: &'static str) -> ObsTerm {
    ObsTerm { name, size, doc }
}

pub const NUM_JOINTS: usize = 29;
pub const RAY_ZONES: usize = 64;

/// Terms shared by actor and critic (eq. 2 of the paper).
fn backbone_terms() -> Vec<ObsTerm> {
    vec![
        term("base_ang_vel", 3, "omega_b: base angular velocity, body frame, rad/s"),
        term("projected_gravity", 3, "g_b: gravity direction in the body frame"),
        term("command", 2, "c_t = (dpsi, v*): heading error rad, target speed m/s"),
        term("joint_pos", NUM_JOINTS, "q - q0, actuator order, rad"),
        term("joint_vel", NUM_JOINTS, "qdot, rad/s"),
        term("last_action", NUM_JOINTS, "a_{t-1}, normalised"),
        term("gait_phase", 2, "b_t = (sin, cos) of the gait clock"),
        term("rays_front", RAY_ZONES, "rho_f: front ToF 8x8, normalised [0,1], 1 = no return"),
        term("rays_left", RAY_ZONES, "rho_l: left ToF 8x8"),
        term("rays_right", RAY_ZONES, "rho_r: right ToF 8x8"),
    ]
}

/// o_ll: what the backbone actor sees.
pub fn backbone_actor() -> ObsLayout {
    ObsLayout { name: "backbone_actor", terms: backbone_terms() }
}

/// Side length of the critic's height scan grid (cells along x, y).
pub const HEIGHT_SCAN: (usize, usize) = (11, 7);

/// The asymmetric critic: o_ll plus privileged terms.
pub fn backbone_critic() -> ObsLayout {
    let mut terms = backbone_terms();
    terms.push(term("height_scan", HEIGHT_SCAN.0 * HEIGHT_SCAN.1, "yaw-aligned downward scan: base height minus ground, m"));
    terms.push(term("base_lin_vel", 3, "privileged base linear velocity, body frame, m/s"));
    terms.push(term("foot_contact", 2, "privileged left/right foot contact flags"));
    ObsLayout { name: "backbone_critic", terms }
}

/// Which velocity signal the planner gets (paper II-C).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlannerVariant {
    /// Dead reckoning: selected joint velocities; the goal is integrated from predicted v_x.
    DeadReckoning,
    /// Odometry: measured body-frame velocity; the goal comes from odometry.
    Odometry,
}

/// Joints whose velocities the DR planner sees: hip pitch and knee of both
/// legs carry the stride rhythm that dead reckoning needs.
pub const DR_JOINTS: [&str; 4] = ["left_hip_pitch_joint", "left_knee_joint", "right_hip_pitch_joint", "right_knee_joint"];

/// o_lp: what the local planner sees (eq. 4).
pub fn planner(variant: PlannerVariant) -> ObsLayout {
    let nu = match variant {
        PlannerVariant::DeadReckoning => term("nu_joint_vel", DR_JOINTS.len(), "nu: hip-pitch and knee velocities, rad/s"),
        PlannerVariant::Odometry => term("nu_body_vel", 3, "nu: body-frame (vx, vy, yaw rate) from odometry"),
    };
    ObsLayout {
        name: match variant {
            PlannerVariant::DeadReckoning => "planner_dr",
            PlannerVariant::Odometry => "planner_odom",
        },
        terms: vec![
            term("yaw", 2, "eta = (cos psi, sin psi)"),
            nu,
            term("rays_front", RAY_ZONES, "rho_f"),
            term("rays_left", RAY_ZONES, "rho_l"),
            term("rays_right", RAY_ZONES, "rho_r"),
            term("goal", 4, "xi = (d_x/10, d_y/10, cos beta, sin beta), body frame"),
        ],
    }
}

/// Every layout, for `lpnav describe obs`.
pub fn all() -> Vec<ObsLayout> {
    vec![
        backbone_actor(),
        backbone_critic(),
        planner(PlannerVariant::DeadReckoning),
        planner(PlannerVariant::Odometry),
    ]
}

/// The proprioceptive and command inputs of o_ll for one step, borrowed
/// from wherever they come from (the MuJoCo env, the deploy runtime's robot).
#[derive(Debug, Clone, Copy)]
pub struct BackboneInputs<'a> {
    /// Base angular velocity, body frame, rad/s.
    pub ang_vel_body: [f64; 3],
    /// Gravity direction in the body frame.
    pub projected_gravity: [f64; 3],
    /// The (filtered) command the backbone follows.
    pub command: lpnav_proto::messages::Command,
    /// Joint positions, actuator order, rad.
    pub joint_pos: &'a [f64],
    /// Nominal pose q0, actuator order, rad.
    pub q0: &'a [f64],
    /// Joint velocities, rad/s.
    pub joint_vel: &'a [f64],
    /// The previous normalised action.
    pub last_action: &'a [f32],
    /// Gait clock phase, rad.
    pub gait_phase: f32,
    /// The 12 Hz-held normalised rays, front/left/right.
    pub rays: &'a [f32],
}

/// Values of o_ll ([`backbone_actor`]`().dim()`, a test keeps them equal),
/// as a constant so the per-step length check allocates nothing.
pub const BACKBONE_ACTOR_DIM: usize = 3 + 3 + 2 + 3 * NUM_JOINTS + 2 + 3 * RAY_ZONES;

/// An input of o_ll whose length is not the layout's: a robot reporting
/// Unitree's 35 motor slots, or fewer than the 29 joints, say.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("observation input `{field}` has {found} values, the backbone's layout expects {expected}")]
pub struct InputLengthError {
    /// The [`BackboneInputs`] field.
    pub field: &'static str,
    pub expected: usize,
    pub found: usize,
}

/// Checks every slice of `inputs` (and `out`) against [`backbone_actor`]'s
/// sizes. [`write_backbone_actor`] writes values by position, so a slice of
/// another length would shift every later term or run past the vector.
pub fn check_backbone_inputs(inputs: &BackboneInputs, out_len: usize) -> Result<(), InputLengthError> {
    let checks: [(&'static str, usize, usize); 6] = [
        ("joint_pos", NUM_JOINTS, inputs.joint_pos.len()),
        ("q0", NUM_JOINTS, inputs.q0.len()),
        ("joint_vel", NUM_JOINTS, inputs.joint_vel.len()),
        ("last_action", NUM_JOINTS, inputs.last_action.len()),
        ("rays", 3 * RAY_ZONES, inputs.rays.len()),
        ("out", BACKBONE_ACTOR_DIM, out_len),
    ];
    for (field, expected, found) in checks {
        // `out` may be longer (a buffer holding more than o_ll); inputs must match.
        let ok = if field == "out" { found >= expected } else { found == expected };
        if !ok {
            return Err(InputLengthError { field, expected, found });
        }
    }
    Ok(())
}

/// Writes o_ll in [`backbone_actor`] order into `out[..289]` and returns the
/// number of values written. The env and the deploy runtime both call this,
/// so training and deployment cannot disagree about the observation. Panics
/// on inputs of the wrong length (see [`check_backbone_inputs`], which a
/// caller holding data from outside, a robot, runs first).
pub fn write_backbone_actor(inputs: &BackboneInputs, out: &mut [f32]) -> usize {
    if let Err(e) = check_backbone_inputs(inputs, out.len()) {
        panic!("write_backbone_actor: {e}");
    }
    let mut k = 0;
    let mut put = |v: f32| {
        out[k] = v;
        k += 1;
    };
    inputs.ang_vel_body.iter().for_each(|&v| put(v as f32));
    inputs.projected_gravity.iter().for_each(|&v| put(v as f32));
    put(inputs.command.dpsi);
    put(inputs.command.speed);
    for (q, q0) in inputs.joint_pos.iter().zip(inputs.q0) {
        put((q - q0) as f32);
    }
    inputs.joint_vel.iter().for_each(|&v| put(v as f32));
    inputs.last_action.iter().for_each(|&v| put(v));
    put(inputs.gait_phase.sin());
    put(inputs.gait_phase.cos());
    inputs.rays.iter().for_each(|&v| put(v));
    k
}

#[cfg(test)]
mod tests {
    use super::*;
    use lpnav_proto::messages::Command;

    fn inputs<'a>(joints: &'a [f64], action: &'a [f32], rays: &'a [f32]) -> BackboneInputs<'a> {
        BackboneInputs {
            ang_vel_body: [0.0; 3],
            projected_gravity: [0.0, 0.0, -1.0],
            command: Command { dpsi: 0.0, speed: 0.5 },
            joint_pos: joints,
            q0: joints,
            joint_vel: joints,
            last_action: action,
            gait_phase: 0.0,
            rays,
        }
    }

    #[test]
    fn input_lengths_are_checked_against_the_layout_by_name() {
        assert_eq!(BACKBONE_ACTOR_DIM, backbone_actor().dim());
        let (j29, a29, rays) = (vec![0.1; 29], vec![0.0f32; 29], vec![1.0f32; 192]);
        let mut out = vec![0.0f32; BACKBONE_ACTOR_DIM];
        assert_eq!(check_backbone_inputs(&inputs(&j29, &a29, &rays), out.len()), Ok(()));
        assert_eq!(write_backbone_actor(&inputs(&j29, &a29, &rays), &mut out), BACKBONE_ACTOR_DIM);

        // Unitree's LowState carries 35 motor slots; a short reading has fewer.
        let j35 = vec![0.1; 35];
        let e = check_backbone_inputs(&BackboneInputs { joint_pos: &j35, ..inputs(&j29, &a29, &rays) }, out.len()).unwrap_err();
        assert_eq!(e, InputLengthError { field: "joint_pos", expected: 29, found: 35 });
        assert!(e.to_string().contains("`joint_pos` has 35 values") && e.to_string().contains("expects 29"), "{e}");
        let j12 = vec![0.1; 12];
        let e = check_backbone_inputs(&BackboneInputs { joint_vel: &j12, ..inputs(&j29, &a29, &rays) }, out.len()).unwrap_err();
        assert_eq!((e.field, e.expected, e.found), ("joint_vel", 29, 12));
        let e = check_backbone_inputs(&inputs(&j29, &a29, &rays[..64]), out.len()).unwrap_err();
        assert_eq!((e.field, e.found), ("rays", 64));
        let e = check_backbone_inputs(&inputs(&j29, &a29, &rays), 100).unwrap_err();
        assert_eq!(e.field, "out");
        // The writer refuses rather than shifting or overrunning.
        let r = std::panic::catch_unwind(|| {
            let mut out = vec![0.0f32; BACKBONE_ACTOR_DIM];
            write_backbone_actor(&BackboneInputs { joint_pos: &j35, ..inputs(&j29, &a29, &rays) }, &mut out)
        });
        assert!(r.is_err());
    }
}
