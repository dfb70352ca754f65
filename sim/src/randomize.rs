//! Domain randomisation of the training model, per episode: the physics a
//! backbone must not depend on (friction, joint dry friction, rotor
//! armature, payload, servo gains), a perturbed start pose and pushes.
//!
//! Why: a backbone trained on one exact model learns that model. The
//! menagerie's mesh G1 differs from the training model in exactly these
//! places (armature 0.01 on every joint against 0.0036-0.025, frictionloss
//! 0.3 against 0.1, four 5 mm foot spheres of friction 0.6 against three
//! foot capsules whose floor contact pairs say friction 1), and a real G1
//! differs again. mjlab and Isaac Lab
//! randomise the same quantities for their G1 velocity tasks.
//!
//! Every term is off by default (the paper's setting); a config turns each
//! on with its own range, so an ablation is a config change:
//!
//! ```toml
//! [env.randomization]
//! friction_scale = [0.4, 1.2]
//! push_speed_mps = 0.4
//! ```
//!
//! Nothing is drawn for a term that is off, so a config without
//! randomisation steps exactly as before it existed.
use crate::robot::{set_pd_gains, G1};
use lpnav_mujoco::{Data, Model, ObjType};
use lpnav_nav::NavRng;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// The ranges; `[1, 1]` scales and `0` amplitudes are off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DomainRandomization {
    /// Each joint starts up to this far (uniform) off the nominal pose, rad.
    pub reset_joint_noise_rad: f64,
    /// Scale of the sliding friction of the floor and every robot collider,
    /// and of every explicit floor contact pair (the training model's feet
    /// meet the floor only through those), one draw per episode. Outside
    /// pairs MuJoCo takes the larger of two geoms' friction
    /// (or the higher-priority geom's), so both sides scale together.
    pub friction_scale: [f64; 2],
    /// Time constant of the floor's contact pairs, s, one draw per episode
    /// (`[0, 0]` keeps the model's own): how soft the ground is. The
    /// training model's pairs say 0.008 (MuJoCo holds it at 2 physics steps,
    /// 0.01 s at 200 Hz), the mesh G1's default contacts 0.02: a backbone
    /// that knew only the stiff floor walked 25-35% slower on the soft one.
    pub floor_contact_timeconst_s: [f64; 2],
    /// Dry friction of each actuated joint, N m, drawn per joint and
    /// episode; `[0, 0]` keeps the model's own (training model 0.1, mesh 0.3).
    pub joint_frictionloss_nm: [f64; 2],
    /// Scale of each actuated joint's rotor armature, drawn per joint.
    pub armature_scale: [f64; 2],
    /// Mass added to the torso, kg (a payload or a battery's spread).
    pub torso_mass_add_kg: [f64; 2],
    /// Scale of the servos' stiffness and damping, drawn per joint: the
    /// policy's action scale stays the nominal one, as on a robot whose
    /// motors are a little off their datasheet.
    pub pd_gain_scale: [f64; 2],
    /// Seconds between pushes, drawn uniformly after each push.
    pub push_interval_s: [f64; 2],
    /// Largest planar velocity change of a push, m/s, each axis uniform in
    /// +-this; 0 = no pushes.
    pub push_speed_mps: f64,
    /// Share of episodes whose feet meet the floor through the mesh G1's
    /// four 5 mm corner spheres instead of the training model's three
    /// capsules (one draw per episode; the other shape is parked). On the
    /// training model the corner feet alone cost a capsule-trained backbone
    /// ~16% of its walking speed.
    pub point_feet_share: f64,
    /// Share of episodes that start from a settled stance: stiff servos
    /// (`settled_start_hold_kp_kd`, the gantry of a robot on its stand) hold
    /// the start pose for `settled_start_s`, then the episode's own gains
    /// and the policy take over from a robot at rest on both feet, instead
    /// of from the drop onto the floor. A backbone that only knew the drop
    /// fell after a gantry release.
    pub settled_start_share: f64,
    /// How long a settled start holds the pose, s, drawn per episode.
    pub settled_start_s: [f64; 2],
    /// The hold's joint stiffness (N m/rad) and damping (N m s/rad), every
    /// joint alike: the policy's own gains cannot hold the G1 up.
    pub settled_start_hold_kp_kd: [f64; 2],
}

impl Default for DomainRandomization {
    fn default() -> Self {
        Self {
            reset_joint_noise_rad: 0.0,
            friction_scale: [1.0, 1.0],
            floor_contact_timeconst_s: [0.0, 0.0],
            joint_frictionloss_nm: [0.0, 0.0],
            armature_scale: [1.0, 1.0],
            torso_mass_add_kg: [0.0, 0.0],
            pd_gain_scale: [1.0, 1.0],
            push_interval_s: [4.0, 8.0],
            push_speed_mps: 0.0,
            point_feet_share: 0.0,
            settled_start_share: 0.0,
            settled_start_s: [1.0, 1.0],
            settled_start_hold_kp_kd: [500.0, 10.0],
        }
    }
}

impl DomainRandomization {
    /// Refuses a range that is reversed, not finite or out of its domain,
    /// naming the field as it is written under `prefix`.
    pub fn validate(&self, prefix: &str) -> Result<(), String> {
        let range = |name: &str, [lo, hi]: [f64; 2], min: f64| -> Result<(), String> {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi && lo >= min) {
                return Err(format!("{prefix}.{name} = [{lo}, {hi}] must be a finite range lo <= hi with lo >= {min}"));
            }
            Ok(())
        };
        let amplitude = |name: &str, v: f64| -> Result<(), String> {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{prefix}.{name} = {v} must be a finite amplitude >= 0"));
            }
            Ok(())
        };
        let scale = |name: &str, r: [f64; 2]| -> Result<(), String> {
            range(name, r, 0.0)?;
            if r[0] <= 0.0 {
                return Err(format!("{prefix}.{name} = [{}, {}]: a scale must stay above 0", r[0], r[1]));
            }
            Ok(())
        };
        amplitude("reset_joint_noise_rad", self.reset_joint_noise_rad)?;
        scale("friction_scale", self.friction_scale)?;
        range("floor_contact_timeconst_s", self.floor_contact_timeconst_s, 0.0)?;
        if self.floor_contact_timeconst_s[1] > 0.0 && self.floor_contact_timeconst_s[0] <= 0.0 {
            return Err(format!(
                "{prefix}.floor_contact_timeconst_s = [{}, {}]: a contact time constant must stay above 0 ([0, 0] keeps the model's)",
                self.floor_contact_timeconst_s[0], self.floor_contact_timeconst_s[1]
            ));
        }
        range("joint_frictionloss_nm", self.joint_frictionloss_nm, 0.0)?;
        scale("armature_scale", self.armature_scale)?;
        range("torso_mass_add_kg", self.torso_mass_add_kg, f64::NEG_INFINITY)?;
        scale("pd_gain_scale", self.pd_gain_scale)?;
        let share = |name: &str, v: f64| -> Result<(), String> {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{prefix}.{name} = {v} must be a share in [0, 1]"));
            }
            Ok(())
        };
        share("point_feet_share", self.point_feet_share)?;
        share("settled_start_share", self.settled_start_share)?;
        if self.settled_start_share > 0.0 {
            range("settled_start_s", self.settled_start_s, 0.0)?;
            let [kp, kd] = self.settled_start_hold_kp_kd;
            if !(kp.is_finite() && kd.is_finite() && kp > 0.0 && kd >= 0.0) {
                return Err(format!("{prefix}.settled_start_hold_kp_kd = [{kp}, {kd}] must be a stiffness > 0 and a damping >= 0"));
            }
        }
        amplitude("push_speed_mps", self.push_speed_mps)?;
        if self.push_speed_mps > 0.0 {
            range("push_interval_s", self.push_interval_s, 0.0)?;
            if self.push_interval_s[0] <= 0.0 {
                return Err(format!(
                    "{prefix}.push_interval_s = [{}, {}] must be positive when pushes are on",
                    self.push_interval_s[0], self.push_interval_s[1]
                ));
            }
        }
        Ok(())
    }

    fn is_on(&self) -> bool {
        *self
            != Self {
                push_interval_s: self.push_interval_s,
                settled_start_s: self.settled_start_s,
                settled_start_hold_kp_kd: self.settled_start_hold_kp_kd,
                ..Self::default()
            }
    }
}

/// A floor contact pair and its nominal sliding friction and time constant.
#[derive(Debug, Clone)]
struct FloorPair {
    id: usize,
    friction: [f64; 2],
    timeconst: f64,
}

/// A foot geom that meets the floor, and where it sits when in use.
#[derive(Debug, Clone)]
struct FootContactGeom {
    id: usize,
    pos: [f64; 3],
    conaffinity: i32,
}

/// The model's own values, restored before each episode's draw.
#[derive(Debug, Clone)]
pub struct Randomizer {
    cfg: DomainRandomization,
    /// Geoms whose friction scales: the floor and the robot's colliders.
    friction_geoms: Vec<usize>,
    friction: Vec<f64>,
    /// Explicit contact pairs with the floor (the training model's feet
    /// touch the floor only through these): a pair's contact takes the
    /// pair's friction, not its geoms', so scaling geoms alone never
    /// reached the feet.
    floor_pairs: Vec<FloorPair>,
    /// The feet's floor geoms by shape: the model's own (capsules) and the
    /// corner spheres, which the model holds parked.
    capsule_feet: Vec<FootContactGeom>,
    point_feet: Vec<FootContactGeom>,
    /// Whether this episode walks on the corner spheres.
    on_point_feet: bool,
    /// dof of each actuated joint.
    dofs: Vec<usize>,
    frictionloss: Vec<f64>,
    armature: Vec<f64>,
    torso: usize,
    torso_mass: f64,
    kp: Vec<f64>,
    kd: Vec<f64>,
    /// This episode's drawn gains, which a settled start's hold hands back.
    episode_gains: (Vec<f64>, Vec<f64>),
    next_push_s: f64,
}

/// Moves each actuated joint of the pose in `data` by up to `noise` rad
/// (uniform); draws nothing and returns false when `noise` is 0. Shared by
/// the training env's start and the deploy sim robot's.
pub fn perturb_joints(data: &mut Data, g1: &G1, noise: f64, rng: &mut NavRng) -> bool {
    if noise <= 0.0 {
        return false;
    }
    let qpos = data.qpos_mut();
    for &adr in &g1.qpos_adr {
        qpos[adr] += rng.random_range(-noise..=noise);
    }
    true
}

/// Uniform in `[lo, hi]`, and no draw when the range is a point.
fn draw(rng: &mut NavRng, [lo, hi]: [f64; 2]) -> f64 {
    if hi > lo {
        rng.random_range(lo..=hi)
    } else {
        lo
    }
}

impl Randomizer {
    /// Remembers `model`'s nominal values of everything `cfg` may change.
    pub fn new(model: &Model, g1: &G1, cfg: &DomainRandomization) -> Self {
        let mut friction_geoms = g1.collider_geoms.clone();
        friction_geoms.extend(model.id(ObjType::Geom, "floor"));
        let friction = friction_geoms.iter().map(|&g| model.geom_friction()[3 * g]).collect();
        let floor = model.id(ObjType::Geom, "floor").map(|g| g as i32);
        let floor_pairs = (0..model.pair_geom1().len())
            .filter(|&p| floor.is_some_and(|f| model.pair_geom1()[p] == f || model.pair_geom2()[p] == f))
            .map(|id| FloorPair {
                id,
                friction: [model.pair_friction()[5 * id], model.pair_friction()[5 * id + 1]],
                timeconst: model.pair_solref()[2 * id],
            })
            .collect::<Vec<FloorPair>>();
        let foot_geom = |id: usize, lift: f64| {
            let p = &model.geom_pos()[3 * id..3 * id + 3];
            FootContactGeom { id, pos: [p[0], p[1], p[2] - lift], conaffinity: model.geom_conaffinity()[id] }
        };
        let (mut capsule_feet, mut point_feet) = (vec![], vec![]);
        for pair in &floor_pairs {
            let (a, b) = (model.pair_geom1()[pair.id], model.pair_geom2()[pair.id]);
            let geom = if floor.is_some_and(|f| f == a) { b } else { a } as usize;
            if g1.point_foot_geoms.iter().any(|side| side.contains(&geom)) {
                point_feet.push(foot_geom(geom, crate::scene::PARKED_FOOT_LIFT_M));
            } else if g1.foot_geoms.iter().any(|side| side.contains(&geom)) {
                capsule_feet.push(foot_geom(geom, 0.0));
            }
        }
        let dofs = g1.dof_adr.clone();
        Self {
            cfg: cfg.clone(),
            friction,
            friction_geoms,
            floor_pairs,
            capsule_feet,
            point_feet,
            on_point_feet: false,
            frictionloss: dofs.iter().map(|&d| model.dof_frictionloss()[d]).collect(),
            armature: dofs.iter().map(|&d| model.dof_armature()[d]).collect(),
            dofs,
            torso: g1.torso,
            torso_mass: model.body_mass()[g1.torso],
            kp: g1.kp.clone(),
            kd: g1.kd.clone(),
            episode_gains: (g1.kp.clone(), g1.kd.clone()),
            next_push_s: f64::INFINITY,
        }
    }

    /// Draws this episode's physics into `model` (before the reset pose).
    pub fn randomize_model(&mut self, model: &mut Model, rng: &mut NavRng) {
        let c = self.cfg.clone();
        if !c.is_on() {
            return;
        }
        let scale = draw(rng, c.friction_scale);
        for (&g, &f) in self.friction_geoms.iter().zip(&self.friction) {
            model.geom_friction_mut()[3 * g] = f * scale;
        }
        let timeconst = (c.floor_contact_timeconst_s[1] > 0.0).then(|| draw(rng, c.floor_contact_timeconst_s));
        for pair in &self.floor_pairs {
            let p = pair.id;
            model.pair_friction_mut()[5 * p] = pair.friction[0] * scale;
            model.pair_friction_mut()[5 * p + 1] = pair.friction[1] * scale;
            model.pair_solref_mut()[2 * p] = timeconst.unwrap_or(pair.timeconst);
        }
        if c.point_feet_share > 0.0 && !self.point_feet.is_empty() {
            self.on_point_feet = rng.random_bool(c.point_feet_share);
            let (down, up) = if self.on_point_feet {
                (&self.point_feet, &self.capsule_feet)
            } else {
                (&self.capsule_feet, &self.point_feet)
            };
            for (set, lift, in_use) in [(down, 0.0, true), (up, crate::scene::PARKED_FOOT_LIFT_M, false)] {
                for g in set {
                    model.geom_pos_mut()[3 * g.id..3 * g.id + 3].copy_from_slice(&[g.pos[0], g.pos[1], g.pos[2] + lift]);
                    model.geom_conaffinity_mut()[g.id] = if in_use { g.conaffinity } else { 0 };
                }
            }
        }
        for (i, &d) in self.dofs.iter().enumerate() {
            model.dof_frictionloss_mut()[d] =
                if c.joint_frictionloss_nm[1] > 0.0 { draw(rng, c.joint_frictionloss_nm) } else { self.frictionloss[i] };
            model.dof_armature_mut()[d] = self.armature[i] * draw(rng, c.armature_scale);
        }
        model.body_mass_mut()[self.torso] = self.torso_mass + draw(rng, c.torso_mass_add_kg);
        let gains: Vec<f64> = self.kp.iter().map(|_| draw(rng, c.pd_gain_scale)).collect();
        let kp: Vec<f64> = self.kp.iter().zip(&gains).map(|(k, s)| k * s).collect();
        let kd: Vec<f64> = self.kd.iter().zip(&gains).map(|(k, s)| k * s).collect();
        set_pd_gains(model, &kp, &kd);
        self.episode_gains = (kp, kd);
    }

    /// Whether the episode drawn last stands on the corner-sphere feet.
    pub fn on_point_feet(&self) -> bool {
        self.on_point_feet
    }

    /// Perturbs the start pose (after the reset pose and the layout), lets
    /// the robot settle on the servos' hold of it when this episode starts
    /// settled, and schedules the first push. Returns the seconds settled.
    pub fn randomize_start(&mut self, model: &mut Model, data: &mut Data, g1: &G1, rng: &mut NavRng) -> f64 {
        if perturb_joints(data, g1, self.cfg.reset_joint_noise_rad, rng) {
            data.forward(model);
        }
        let mut settled_s = 0.0;
        if self.cfg.settled_start_share > 0.0 && rng.random_bool(self.cfg.settled_start_share) {
            let steps = (draw(rng, self.cfg.settled_start_s) / model.timestep()).round() as usize;
            let [kp, kd] = self.cfg.settled_start_hold_kp_kd;
            set_pd_gains(model, &vec![kp; self.kp.len()], &vec![kd; self.kd.len()]);
            // ctrl holds the start pose's targets from the reset.
            for _ in 0..steps {
                data.step(model);
            }
            let (kp, kd) = &self.episode_gains;
            set_pd_gains(model, kp, kd);
            data.forward(model);
            settled_s = steps as f64 * model.timestep();
        }
        self.next_push_s =
            if self.cfg.push_speed_mps > 0.0 { data.time() + draw(rng, self.cfg.push_interval_s) } else { f64::INFINITY };
        settled_s
    }

    /// Pushes the base when its time has come: a planar velocity kick.
    pub fn maybe_push(&mut self, data: &mut Data, rng: &mut NavRng) -> bool {
        if data.time() < self.next_push_s {
            return false;
        }
        let v = self.cfg.push_speed_mps;
        let (dx, dy) = (rng.random_range(-v..=v), rng.random_range(-v..=v));
        let qvel = data.qvel_mut();
        qvel[0] += dx;
        qvel[1] += dy;
        self.next_push_s = data.time() + draw(rng, self.cfg.push_interval_s);
        true
    }
}
