//! The Unitree G1 as the env sees it: joint order, nominal pose, PD gains,
//! action mapping and the geoms that matter for contacts.
use lpnav_mujoco::{Data, Model, ObjType};
use serde::{Deserialize, Serialize};

/// How joint PD gains are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum GainPreset {
    /// mjlab's soft gains from each motor's reflected inertia (armature):
    /// kp = armature * omega^2, kd = 2 * zeta * armature * omega, with
    /// omega = 2 pi f. Soft enough that the policy, not the PD loop, balances.
    Armature { natural_freq_hz: f64, damping_ratio: f64 },
    /// One stiff gain for every joint (the menagerie's kp = 500), for tests
    /// and for holding a pose without a policy.
    Uniform { kp: f64, kd: f64 },
}

impl Default for GainPreset {
    fn default() -> Self {
        // mjlab: 10 Hz natural frequency, damping ratio 2.
        GainPreset::Armature { natural_freq_hz: 10.0, damping_ratio: 2.0 }
    }
}

/// Robot-level settings of the env.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// Joint PD gains.
    pub gains: GainPreset,
    /// Action scale s_a = factor * effort_limit / kp (mjlab uses 0.25): a unit
    /// action asks for a quarter of the motor's torque limit at rest.
    pub action_scale_factor: f64,
    /// Base height at reset, m (paper/mjlab nominal 0.78).
    pub base_height: f64,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self { gains: GainPreset::default(), action_scale_factor: 0.25, base_height: 0.78 }
    }
}

/// Nominal joint angle q0 by joint name (mjlab's G1 standing pose); all
/// other joints are 0.
pub fn nominal_angle(joint: &str) -> f64 {
    match joint {
        j if j.ends_with("hip_pitch_joint") => -0.1,
        j if j.ends_with("knee_joint") => 0.3,
        j if j.ends_with("ankle_pitch_joint") => -0.2,
        j if j.ends_with("shoulder_pitch_joint") => 0.35,
        "left_shoulder_roll_joint" => 0.18,
        "right_shoulder_roll_joint" => -0.18,
        j if j.ends_with("elbow_joint") => 0.87,
        _ => 0.0,
    }
}

/// Writes joint PD gains into the model's position actuators (actuator
/// order): force = kp * ctrl - kp * q - kd * qdot. The deploy sim robot calls
/// this when a command brings new gains (e.g. the damping mode's kp = 0).
pub fn set_pd_gains(model: &mut Model, kp: &[f64], kd: &[f64]) {
    for (a, (&kp, &kd)) in kp.iter().zip(kd).enumerate().take(model.nu()) {
        let gain = &mut model.actuator_gainprm_mut()[10 * a..10 * a + 10];
        gain[0] = kp;
        let bias = &mut model.actuator_biasprm_mut()[10 * a..10 * a + 10];
        bias[0] = 0.0;
        bias[1] = -kp;
        bias[2] = -kd;
    }
}

/// Everything the env needs to know about the loaded G1, resolved once.
#[derive(Debug, Clone)]
pub struct G1 {
    pub joint_names: Vec<String>,
    /// qpos address of each actuated joint (actuator order).
    pub qpos_adr: Vec<usize>,
    /// dof address of each actuated joint.
    pub dof_adr: Vec<usize>,
    pub q0: Vec<f64>,
    pub kp: Vec<f64>,
    pub kd: Vec<f64>,
    pub effort_limit: Vec<f64>,
    pub action_scale: Vec<f64>,
    /// Joint limits (lower, upper) per actuated joint.
    pub limits: Vec<[f64; 2]>,
    pub pelvis: usize,
    pub torso: usize,
    /// Ankle-roll bodies (left, right): the feet.
    pub feet: [usize; 2],
    /// Geoms that belong to each foot (for slip/impact/contact classification).
    pub foot_geoms: [Vec<usize>; 2],
    /// The training model's corner-sphere feet (parked unless randomisation
    /// puts them down; [`crate::scene::POINT_FOOT_PREFIX`]), also in
    /// `foot_geoms`; empty on the mesh model.
    pub point_foot_geoms: [Vec<usize>; 2],
    /// Every robot collider geom (groups 3 and 4) but the point feet.
    pub collider_geoms: Vec<usize>,
    pub base_height: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("the model has no {kind} named `{name}`: is this the menagerie G1?")]
    Missing { kind: &'static str, name: String },
    #[error("the G1 should have 29 actuators, the model has {0}")]
    ActuatorCount(usize),
}

impl G1 {
    /// Reads the G1's structure from `model` and writes the configured PD
    /// gains into its position actuators.
    pub fn configure(model: &mut Model, cfg: &RobotConfig) -> Result<Self, RobotError> {
        let nu = model.nu();
        if nu != 29 {
            return Err(RobotError::ActuatorCount(nu));
        }
        let body = |m: &Model, name: &str| {
            m.id(ObjType::Body, name).ok_or(RobotError::Missing { kind: "body", name: name.into() })
        };
        let pelvis = body(model, "pelvis")?;
        let torso = body(model, "torso_link")?;
        let feet = [body(model, "left_ankle_roll_link")?, body(model, "right_ankle_roll_link")?];
        let mut g = G1 {
            joint_names: vec![],
            qpos_adr: vec![],
            dof_adr: vec![],
            q0: vec![],
            kp: vec![],
            kd: vec![],
            effort_limit: vec![],
            action_scale: vec![],
            limits: vec![],
            pelvis,
            torso,
            feet,
            foot_geoms: [vec![], vec![]],
            point_foot_geoms: [vec![], vec![]],
            collider_geoms: vec![],
            base_height: cfg.base_height,
        };
        for a in 0..nu {
            let j = model.actuator_trnid()[2 * a] as usize;
            let name = model.name(ObjType::Joint, j).unwrap_or_default();
            let dof = model.jnt_dofadr()[j] as usize;
            let armature = model.dof_armature()[dof];
            let effort = model.jnt_actfrcrange()[2 * j + 1].abs().max(1e-6);
            let (kp, kd) = match cfg.gains {
                GainPreset::Armature { natural_freq_hz, damping_ratio } => {
                    let w = 2.0 * std::f64::consts::PI * natural_freq_hz;
                    (armature * w * w, 2.0 * damping_ratio * armature * w)
                }
                GainPreset::Uniform { kp, kd } => (kp, kd),
            };
            g.q0.push(nominal_angle(&name));
            g.qpos_adr.push(model.jnt_qposadr()[j] as usize);
            g.dof_adr.push(dof);
            g.limits.push([model.jnt_range()[2 * j], model.jnt_range()[2 * j + 1]]);
            g.kp.push(kp);
            g.kd.push(kd);
            g.effort_limit.push(effort);
            g.action_scale.push(cfg.action_scale_factor * effort / kp);
            g.joint_names.push(name);
        }
        set_pd_gains(model, &g.kp, &g.kd);
        // The menagerie's position actuators clamp ctrl to the joint range;
        // the PD target is q0 + s_a * a and may sit outside it.
        for a in 0..nu {
            model.actuator_ctrlrange_mut()[2 * a] = -10.0;
            model.actuator_ctrlrange_mut()[2 * a + 1] = 10.0;
        }
        let bodyid = model.geom_bodyid().to_vec();
        let groups = model.geom_group().to_vec();
        for geom in 0..model.ngeom() {
            let b = bodyid[geom] as usize;
            if b == 0 || !(groups[geom] == 3 || groups[geom] == 4) {
                continue;
            }
            // The point feet touch only the floor, through their pairs: no
            // obstacle affinity, so that parked they touch nothing at all.
            if model.name(ObjType::Geom, geom).is_some_and(|n| n.contains(crate::scene::POINT_FOOT_PREFIX)) {
                if let Some(side) = feet.iter().position(|&f| f == b) {
                    g.foot_geoms[side].push(geom);
                    g.point_foot_geoms[side].push(geom);
                }
                continue;
            }
            g.collider_geoms.push(geom);
            model.geom_conaffinity_mut()[geom] |= crate::scene::OBSTACLE_CONTACT_BIT;
            for (side, &foot) in feet.iter().enumerate() {
                if b == foot {
                    g.foot_geoms[side].push(geom);
                }
            }
        }
        Ok(g)
    }

    /// PD target for normalised action `a` (clipped to [-1, 1]).
    pub fn targets(&self, action: &[f32], out: &mut [f64]) {
        for i in 0..self.q0.len() {
            out[i] = self.q0[i] + self.action_scale[i] * (action[i] as f64).clamp(-1.0, 1.0);
        }
    }

    /// Puts the robot at the nominal pose at planar pose (x, y, yaw), at rest.
    pub fn reset_pose(&self, model: &Model, data: &mut Data, x: f64, y: f64, yaw: f64) {
        data.reset(model);
        let q = data.qpos_mut();
        q[0] = x;
        q[1] = y;
        q[2] = self.base_height;
        let (s, c) = (0.5 * yaw).sin_cos();
        q[3..7].copy_from_slice(&[c, 0.0, 0.0, s]);
        for (i, &adr) in self.qpos_adr.iter().enumerate() {
            q[adr] = self.q0[i];
        }
        let q0 = self.q0.clone();
        data.ctrl_mut().copy_from_slice(&q0);
        data.forward(model);
    }
}
