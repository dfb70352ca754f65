//! Locomotion reward as small named terms with weights in config, in the
//! manner of the mjlab / Isaac Lab reward managers (paper II-B and the
//! appendix's reward table). Each term maps a [`RewardState`] to one raw
//! value; the [`RewardManager`] weights them (times dt, as mjlab does, so the
//! paper's weights keep their meaning) and reports every term under a stable
//! name for the logs. An ablation removes a term or sets its weight to zero.
use crate::error::{check, ConfigError, InputError};
use lpnav_proto::messages::Command;
use serde::{Deserialize, Serialize};

/// Everything the reward terms read at one step. The env fills it from the
/// simulator; slices borrow the env's buffers so nothing is copied.
#[derive(Debug, Clone, Copy)]
pub struct RewardState<'a> {
    /// Base linear velocity in the body frame [vx, vy, vz], m/s. The paper's
    /// heading-frame (vx, vy) equals the body frame's up to the small torso tilt.
    pub base_lin_vel_b: [f32; 3],
    /// Base yaw rate (body z angular velocity), rad/s.
    pub yaw_rate: f32,
    /// Gravity direction in the body frame (unit; [0, 0, -1] upright).
    pub projected_gravity_b: [f32; 3],
    /// The filtered command the backbone received.
    pub command: Command,
    /// Joint positions, rad.
    pub joint_pos: &'a [f32],
    /// Joint velocities, rad/s.
    pub joint_vel: &'a [f32],
    /// Hard joint limits [lower, upper] per joint, rad.
    pub joint_limits: &'a [[f32; 2]],
    /// Previous step's normalised action.
    pub last_action: &'a [f32],
    /// This step's normalised action.
    pub action: &'a [f32],
    /// Left/right foot touching the ground.
    pub foot_contact: [bool; 2],
    /// Left/right foot linear velocity, world frame, m/s.
    pub foot_vel_w: [[f32; 3]; 2],
    /// Total contact force on each foot, world frame, N.
    pub foot_force_w: [[f32; 3]; 2],
    /// Total obstacle contact force on non-foot bodies, N.
    pub body_obstacle_force_n: f32,
    /// The episode ends this step by a failure (not a time-out).
    pub terminated: bool,
    /// Policy step, s.
    pub dt: f32,
    /// Nominal (standing) joint positions q0, rad, aligned with `joint_pos`.
    pub joint_pos_nominal: &'a [f32],
    /// Per-joint width of the posture kernel, rad, aligned with `joint_pos`
    /// (see [`posture_sigma`]).
    pub posture_sigma: &'a [f32],
    /// Gait clock as a fraction of its period, in [0, 1): the clock the
    /// backbone observes as (sin, cos).
    pub gait_phase: f32,
    /// Height of each foot (ankle-roll body origin) above its height when
    /// standing on flat ground, m.
    pub foot_height_m: [f32; 2],
}

/// The posture kernel's width for one G1 joint, from its name: legs and
/// arms swing while walking, the waist should stay near its nominal angle.
pub fn posture_sigma(joint: &str, p: &RewardParams) -> f32 {
    if joint.starts_with("waist") {
        p.posture_sigma_waist_rad
    } else if joint.contains("shoulder") || joint.contains("elbow") || joint.contains("wrist") {
        p.posture_sigma_arms_rad
    } else {
        p.posture_sigma_legs_rad
    }
}

/// Whether foot `side` (0 left, 1 right) should be on the ground at gait
/// phase `phase` in [0, 1): the left foot stands for the first
/// `stance_fraction` of the cycle, the right foot half a cycle later.
pub fn gait_expects_stance(phase: f32, side: usize, stance_fraction: f32) -> bool {
    let shifted = (phase + 0.5 * side as f32).rem_euclid(1.0);
    shifted < stance_fraction
}

/// The available terms. Names (snake_case) are stable: they key the config,
/// the logs and `EpisodeSummary::reward_terms`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardTerm {
    /// exp(-(w - w*)^2 / sigma_w^2), w* = clip(k_psi dpsi, +-w_max).
    TrackAngVelCmd,
    /// exp(-(v_par - v*)^2 / sigma_v^2), v_par = vx cos dpsi + vy sin dpsi.
    TrackGoalVelocity,
    /// gx^2 + gy^2 of the projected gravity.
    FlatOrientationL2,
    /// 1 on a failure termination.
    IsTerminated,
    /// Summed excursion beyond the soft joint limits, rad.
    JointPosLimits,
    /// Sum of squared action changes.
    ActionRateL2,
    /// Sum over feet in contact of the squared horizontal foot speed.
    FootSlip,
    /// 1 while a non-foot body presses on an obstacle.
    BodyCollision,
    /// Number of feet with a horizontal (stumbling) impact.
    FeetCollision,
    /// Yaw rate toward the goal at low linear speed, when |dpsi| is large.
    InPlaceTurnBonus,
    /// Sum of squared joint velocities (not in the paper's table; available
    /// for experiments).
    JointVelL2,
    /// 1 per step while the episode goes on (unitree_rl_gym's `alive`).
    /// Not in the paper's table: a learning aid, weight 0 by default.
    Alive,
    /// exp(-(gx^2 + gy^2) / sigma^2): upright torso (mjlab's `upright`).
    /// Learning aid, weight 0 by default.
    Upright,
    /// exp(-mean_j ((q_j - q0_j) / sigma_j)^2): near the nominal posture,
    /// with per-joint widths (mjlab's `posture`). Learning aid, weight 0 by
    /// default.
    Posture,
    /// Share of the two feet whose contact matches the gait clock (stance
    /// for `gait_stance_fraction` of the cycle, the feet half a cycle apart;
    /// unitree_rl_gym's `contact`). Learning aid, weight 0 by default.
    FeetGaitContact,
    /// Sum over feet in the air of (height - target)^2: lift the swing foot
    /// to `swing_height_target_m` (unitree_rl_gym's `feet_swing_height`).
    /// Learning aid, weight 0 by default.
    FeetSwingHeight,
    /// Squared body-frame lateral velocity vy^2: crab-walking. The
    /// goal-velocity term pays `vx cos dpsi + vy sin dpsi`, so sideways
    /// steps earn it as well as turning does; a negative weight makes the
    /// policy turn and walk forward instead. Learning aid, weight 0 by
    /// default.
    LateralVelocityL2,
}

impl RewardTerm {
    /// The term's stable log name.
    pub fn name(self) -> &'static str {
        match self {
            Self::TrackAngVelCmd => "track_ang_vel_cmd",
            Self::TrackGoalVelocity => "track_goal_velocity",
            Self::FlatOrientationL2 => "flat_orientation_l2",
            Self::IsTerminated => "is_terminated",
            Self::JointPosLimits => "joint_pos_limits",
            Self::ActionRateL2 => "action_rate_l2",
            Self::FootSlip => "foot_slip",
            Self::BodyCollision => "body_collision",
            Self::FeetCollision => "feet_collision",
            Self::InPlaceTurnBonus => "in_place_turn_bonus",
            Self::JointVelL2 => "joint_vel_l2",
            Self::Alive => "alive",
            Self::Upright => "upright",
            Self::Posture => "posture",
            Self::FeetGaitContact => "feet_gait_contact",
            Self::FeetSwingHeight => "feet_swing_height",
            Self::LateralVelocityL2 => "lateral_velocity_l2",
        }
    }

    /// The unweighted value of this term.
    pub fn raw(self, s: &RewardState, p: &RewardParams) -> f32 {
        match self {
            Self::TrackAngVelCmd => {
                let target = p.yaw_rate_target(s.command.dpsi);
                kernel(s.yaw_rate - target, p.ang_vel_sigma_rps)
            }
            Self::TrackGoalVelocity => {
                let (sn, cs) = s.command.dpsi.sin_cos();
                let v_par = s.base_lin_vel_b[0] * cs + s.base_lin_vel_b[1] * sn;
                kernel(v_par - s.command.speed, p.lin_vel_sigma_mps)
            }
            Self::FlatOrientationL2 => s.projected_gravity_b[0].powi(2) + s.projected_gravity_b[1].powi(2),
            Self::IsTerminated => f32::from(u8::from(s.terminated)),
            Self::JointPosLimits => s
                .joint_pos
                .iter()
                .zip(s.joint_limits)
                .map(|(q, [lo, hi])| {
                    let mid = 0.5 * (lo + hi);
                    let half = 0.5 * (hi - lo) * p.soft_joint_limit_factor;
                    (mid - half - q).max(0.0) + (q - mid - half).max(0.0)
                })
                .sum(),
            Self::ActionRateL2 => s.action.iter().zip(s.last_action).map(|(a, b)| (a - b).powi(2)).sum(),
            Self::FootSlip => s
                .foot_contact
                .iter()
                .zip(&s.foot_vel_w)
                .filter(|(c, _)| **c)
                .map(|(_, v)| v[0] * v[0] + v[1] * v[1])
                .sum(),
            Self::BodyCollision => f32::from(u8::from(s.body_obstacle_force_n > p.contact_force_threshold_n)),
            Self::FeetCollision => s
                .foot_force_w
                .iter()
                .filter(|f| {
                    let horizontal = f[0].hypot(f[1]);
                    horizontal > p.contact_force_threshold_n && horizontal > p.stumble_force_ratio * f[2].abs()
                })
                .count() as f32,
            Self::InPlaceTurnBonus => {
                let dpsi = s.command.dpsi;
                if dpsi.abs() < p.in_place_turn_min_dpsi_rad {
                    return 0.0;
                }
                let toward = (s.yaw_rate * dpsi.signum() / p.yaw_rate_max_rps).clamp(0.0, 1.0);
                let planar_speed = s.base_lin_vel_b[0].hypot(s.base_lin_vel_b[1]);
                toward * kernel(planar_speed, p.in_place_turn_speed_sigma_mps)
            }
            Self::JointVelL2 => s.joint_vel.iter().map(|v| v * v).sum(),
            Self::Alive => f32::from(u8::from(!s.terminated)),
            Self::Upright => {
                let tilt2 = s.projected_gravity_b[0].powi(2) + s.projected_gravity_b[1].powi(2);
                (-tilt2 / (p.upright_sigma * p.upright_sigma)).exp()
            }
            Self::Posture => {
                let n = s.joint_pos.len().max(1) as f32;
                let sum: f32 = s
                    .joint_pos
                    .iter()
                    .zip(s.joint_pos_nominal)
                    .zip(s.posture_sigma)
                    .map(|((q, q0), sigma)| ((q - q0) / sigma).powi(2))
                    .sum();
                (-sum / n).exp()
            }
            Self::FeetGaitContact => {
                let matching = (0..2)
                    .filter(|&side| s.foot_contact[side] == gait_expects_stance(s.gait_phase, side, p.gait_stance_fraction))
                    .count();
                matching as f32 / 2.0
            }
            Self::FeetSwingHeight => (0..2)
                .filter(|&side| !s.foot_contact[side])
                .map(|side| (s.foot_height_m[side] - p.swing_height_target_m).powi(2))
                .sum(),
            Self::LateralVelocityL2 => s.base_lin_vel_b[1].powi(2),
        }
    }
}

/// exp(-e^2 / sigma^2): 1 at zero error, e^-1 at one sigma.
fn kernel(err: f32, sigma: f32) -> f32 {
    (-(err * err) / (sigma * sigma)).exp()
}

/// Shape parameters of the terms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardParams {
    /// k_psi, 1/s: yaw-rate target per rad of heading error. 1.5 makes small
    /// heading errors decay with a 0.67 s time constant, fast for bypass
    /// turns yet a few sensor frames slower than the 12 Hz rays.
    pub heading_gain_per_s: f32,
    /// omega_max, rad/s: yaw-rate target limit. 1.5 rad/s is a turn rate the
    /// G1 sustains without hopping; a 90 deg heading error turns in ~1.3 s.
    pub yaw_rate_max_rps: f32,
    /// Width sigma of the yaw-rate kernel, rad/s. 0.5: a third of omega_max,
    /// so a robot turning at the wrong rate still gets a useful gradient.
    pub ang_vel_sigma_rps: f32,
    /// Width sigma of the goal-velocity kernel, m/s. 0.5: the paper's
    /// trackability bound, so an error of that size earns e^-1.
    pub lin_vel_sigma_mps: f32,
    /// |dpsi| from which the in-place turn bonus applies, rad. 1.0 =
    /// omega_max / k_psi: where the yaw-rate target saturates.
    pub in_place_turn_min_dpsi_rad: f32,
    /// Width of the bonus's low-speed kernel, m/s. 0.3: stepping in place
    /// keeps most of the bonus, walking off at 1 m/s almost none.
    pub in_place_turn_speed_sigma_mps: f32,
    /// Soft joint limits are this fraction of the hard range about its
    /// middle. 0.9 (mjlab's usual value) penalises approaching a stop before
    /// the PD controller saturates against it.
    pub soft_joint_limit_factor: f32,
    /// Contact forces at or below this count as no contact, N. 1 N is above
    /// the solver's noise on resting contacts.
    pub contact_force_threshold_n: f32,
    /// A foot impact is "horizontal" when its horizontal force exceeds this
    /// many times its vertical force. 5 (Isaac Lab's stumble heuristic):
    /// ground friction stays below ~1x the load, so only a vertical face
    /// (an obstacle, a step edge) produces it.
    pub stumble_force_ratio: f32,
    /// Width of the `upright` kernel on |g_xy| (sin of the tilt). 0.25:
    /// a 14 deg tilt keeps e^-1 of the term.
    pub upright_sigma: f32,
    /// `posture` width for leg joints, rad. 0.3: walking moves hips and
    /// knees by a few tenths of a radian (mjlab uses 0.08-0.35 walking).
    pub posture_sigma_legs_rad: f32,
    /// `posture` width for the waist, rad: it should barely move.
    pub posture_sigma_waist_rad: f32,
    /// `posture` width for arm joints, rad: arms swing freely.
    pub posture_sigma_arms_rad: f32,
    /// Share of the gait cycle a foot stands, for `feet_gait_contact`.
    /// 0.55 (unitree_rl_gym): a short double-support phase at each switch.
    pub gait_stance_fraction: f32,
    /// Swing-foot height target above standing, m (unitree_rl_gym: 0.08).
    pub swing_height_target_m: f32,
}

impl Default for RewardParams {
    fn default() -> Self {
        Self {
            heading_gain_per_s: 1.5,
            yaw_rate_max_rps: 1.5,
            ang_vel_sigma_rps: 0.5,
            lin_vel_sigma_mps: 0.5,
            in_place_turn_min_dpsi_rad: 1.0,
            in_place_turn_speed_sigma_mps: 0.3,
            soft_joint_limit_factor: 0.9,
            contact_force_threshold_n: 1.0,
            stumble_force_ratio: 5.0,
            upright_sigma: 0.25,
            posture_sigma_legs_rad: 0.3,
            posture_sigma_waist_rad: 0.1,
            posture_sigma_arms_rad: 0.3,
            gait_stance_fraction: 0.55,
            swing_height_target_m: 0.08,
        }
    }
}

impl RewardParams {
    /// omega* = clip(k_psi dpsi, -omega_max, omega_max).
    pub fn yaw_rate_target(&self, dpsi: f32) -> f32 {
        (self.heading_gain_per_s * dpsi).clamp(-self.yaw_rate_max_rps, self.yaw_rate_max_rps)
    }

    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check::non_negative(&format!("{prefix}.heading_gain_per_s"), self.heading_gain_per_s)?;
        check::positive(&format!("{prefix}.yaw_rate_max_rps"), self.yaw_rate_max_rps)?;
        check::positive(&format!("{prefix}.ang_vel_sigma_rps"), self.ang_vel_sigma_rps)?;
        check::positive(&format!("{prefix}.lin_vel_sigma_mps"), self.lin_vel_sigma_mps)?;
        check::non_negative(&format!("{prefix}.in_place_turn_min_dpsi_rad"), self.in_place_turn_min_dpsi_rad)?;
        check::positive(&format!("{prefix}.in_place_turn_speed_sigma_mps"), self.in_place_turn_speed_sigma_mps)?;
        check::positive(&format!("{prefix}.soft_joint_limit_factor"), self.soft_joint_limit_factor)?;
        check::at_most(&format!("{prefix}.soft_joint_limit_factor"), self.soft_joint_limit_factor, 1.0, "in (0, 1]")?;
        check::non_negative(&format!("{prefix}.contact_force_threshold_n"), self.contact_force_threshold_n)?;
        check::positive(&format!("{prefix}.stumble_force_ratio"), self.stumble_force_ratio)?;
        check::positive(&format!("{prefix}.upright_sigma"), self.upright_sigma)?;
        check::positive(&format!("{prefix}.posture_sigma_legs_rad"), self.posture_sigma_legs_rad)?;
        check::positive(&format!("{prefix}.posture_sigma_waist_rad"), self.posture_sigma_waist_rad)?;
        check::positive(&format!("{prefix}.posture_sigma_arms_rad"), self.posture_sigma_arms_rad)?;
        check::positive(&format!("{prefix}.gait_stance_fraction"), self.gait_stance_fraction)?;
        check::at_most(&format!("{prefix}.gait_stance_fraction"), self.gait_stance_fraction, 1.0, "in (0, 1]")?;
        check::non_negative(&format!("{prefix}.swing_height_target_m"), self.swing_height_target_m)
    }
}

/// One configured term. Unlike the other config structs it has no serde
/// default: an entry without `term` or `weight` is a mistake, not a request
/// for some default term.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WeightedTerm {
    /// Which term.
    pub term: RewardTerm,
    /// Its weight; 0 keeps it in the logs without affecting the reward.
    pub weight: f32,
}

/// The reward: which terms, their weights and their shape parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Multiply every weighted term by the policy dt. On (mjlab's reward
    /// manager does this), so the paper's weights, taken from an mjlab
    /// config, are per-second rates and the reward scale is independent of
    /// the control rate.
    pub scale_by_dt: bool,
    /// Shape parameters shared by the terms.
    pub params: RewardParams,
    /// The terms in log order. Defaults: the paper's table; track_ang_vel_cmd
    /// takes 1.5, the middle of its 1.3-1.8 range.
    pub terms: Vec<WeightedTerm>,
}

impl Default for RewardConfig {
    fn default() -> Self {
        use RewardTerm::*;
        let terms = [
            (TrackAngVelCmd, 1.5),
            (TrackGoalVelocity, 2.0),
            (FlatOrientationL2, -5.0),
            (IsTerminated, -200.0),
            (JointPosLimits, -10.0),
            (ActionRateL2, -0.05),
            (FootSlip, -0.25),
            (BodyCollision, -1.0),
            (FeetCollision, -0.5),
            (InPlaceTurnBonus, 1.0),
            // Learning aids beyond the paper's table, off by default: a
            // training config gives them weight (configs/train/g1_backbone.toml).
            (Alive, 0.0),
            (Upright, 0.0),
            (Posture, 0.0),
            (FeetGaitContact, 0.0),
            (FeetSwingHeight, 0.0),
            (LateralVelocityL2, 0.0),
        ]
        .map(|(term, weight)| WeightedTerm { term, weight })
        .to_vec();
        Self { scale_by_dt: true, params: RewardParams::default(), terms }
    }
}

impl RewardConfig {
    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        self.params.validate(&format!("{prefix}.params"))?;
        for (i, t) in self.terms.iter().enumerate() {
            check::finite(&format!("{prefix}.terms[{i}].weight"), t.weight)?;
            if let Some(j) = self.terms[..i].iter().position(|u| u.term == t.term) {
                return Err(ConfigError::Inconsistent {
                    field: format!("{prefix}.terms[{i}]"),
                    reason: format!("`{}` is already configured as terms[{j}]", t.term.name()),
                });
            }
        }
        Ok(())
    }
}

/// One step's reward: the weighted total and each term's weighted
/// contribution, aligned with [`RewardManager::term_names`].
#[derive(Debug, Clone, PartialEq)]
pub struct RewardOutput {
    pub total: f32,
    pub terms: Vec<f32>,
}

/// Computes the configured reward.
#[derive(Debug, Clone)]
pub struct RewardManager {
    cfg: RewardConfig,
}

impl RewardManager {
    pub fn new(cfg: RewardConfig) -> Result<Self, ConfigError> {
        cfg.validate("reward")?;
        Ok(Self { cfg })
    }

    pub fn config(&self) -> &RewardConfig {
        &self.cfg
    }

    /// Log names of the configured terms, in config order.
    pub fn term_names(&self) -> Vec<&'static str> {
        self.cfg.terms.iter().map(|t| t.term.name()).collect()
    }

    fn check(&self, s: &RewardState) -> Result<(), InputError> {
        let pairs = [
            ("joint_limits", "joint_pos", s.joint_limits.len(), s.joint_pos.len()),
            ("last_action", "action", s.last_action.len(), s.action.len()),
            ("joint_pos_nominal", "joint_pos", s.joint_pos_nominal.len(), s.joint_pos.len()),
            ("posture_sigma", "joint_pos", s.posture_sigma.len(), s.joint_pos.len()),
        ];
        for (field, against, found, expected) in pairs {
            if found != expected {
                return Err(InputError::LengthMismatch { field, against, expected, found });
            }
        }
        if self.cfg.scale_by_dt && !(s.dt.is_finite() && s.dt > 0.0) {
            return Err(InputError::OutOfRange { field: "dt", requirement: "finite and > 0", value: s.dt });
        }
        Ok(())
    }

    /// Writes each term's weighted value into `values` (one per configured
    /// term) and returns the total. Zero-weight terms are computed anyway so
    /// their logs stay meaningful.
    pub fn compute_into(&self, s: &RewardState, values: &mut [f32]) -> Result<f32, InputError> {
        self.check(s)?;
        if values.len() != self.cfg.terms.len() {
            return Err(InputError::LengthMismatch {
                field: "values",
                against: "reward.terms",
                expected: self.cfg.terms.len(),
                found: values.len(),
            });
        }
        let scale = if self.cfg.scale_by_dt { s.dt } else { 1.0 };
        let mut total = 0.0;
        for (v, t) in values.iter_mut().zip(&self.cfg.terms) {
            *v = t.weight * t.term.raw(s, &self.cfg.params) * scale;
            total += *v;
        }
        Ok(total)
    }

    /// [`Self::compute_into`] with a fresh buffer.
    pub fn compute(&self, s: &RewardState) -> Result<RewardOutput, InputError> {
        let mut terms = vec![0.0; self.cfg.terms.len()];
        let total = self.compute_into(s, &mut terms)?;
        Ok(RewardOutput { total, terms })
    }
}

/// Per-term sums over an episode, for `EpisodeSummary::reward_terms`.
#[derive(Debug, Clone, PartialEq)]
pub struct RewardSums {
    names: Vec<&'static str>,
    sums: Vec<f32>,
    total: f32,
}

impl RewardSums {
    pub fn new(manager: &RewardManager) -> Self {
        let names = manager.term_names();
        let sums = vec![0.0; names.len()];
        Self { names, sums, total: 0.0 }
    }

    /// Adds one step's output.
    pub fn add(&mut self, out: &RewardOutput) {
        for (s, v) in self.sums.iter_mut().zip(&out.terms) {
            *s += v;
        }
        self.total += out.total;
    }

    pub fn total(&self) -> f32 {
        self.total
    }

    /// The sums by name, and a reset for the next episode.
    pub fn take(&mut self) -> Vec<(String, f32)> {
        let out = self.names.iter().zip(&self.sums).map(|(n, s)| ((*n).to_owned(), *s)).collect();
        self.sums.iter_mut().for_each(|s| *s = 0.0);
        self.total = 0.0;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: [[f32; 2]; 2] = [[-1.0, 1.0], [0.0, 2.0]];

    fn state() -> RewardState<'static> {
        RewardState {
            base_lin_vel_b: [0.0; 3],
            yaw_rate: 0.0,
            projected_gravity_b: [0.0, 0.0, -1.0],
            command: Command { dpsi: 0.0, speed: 0.0 },
            joint_pos: &[0.0, 1.0],
            joint_vel: &[0.0, 0.0],
            joint_limits: &LIMITS,
            last_action: &[0.0, 0.0],
            action: &[0.0, 0.0],
            foot_contact: [false; 2],
            foot_vel_w: [[0.0; 3]; 2],
            foot_force_w: [[0.0; 3]; 2],
            body_obstacle_force_n: 0.0,
            terminated: false,
            dt: 0.02,
            joint_pos_nominal: &[0.0, 1.0],
            posture_sigma: &[0.5, 0.5],
            gait_phase: 0.0,
            foot_height_m: [0.0; 2],
        }
    }

    fn raw(term: RewardTerm, s: &RewardState) -> f32 {
        term.raw(s, &RewardParams::default())
    }

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() < 1e-5
    }

    #[test]
    fn ang_vel_tracking_targets_the_clipped_heading_gain() {
        let mut s = state();
        s.command.dpsi = 0.4; // target 0.6 rad/s
        s.yaw_rate = 0.6;
        assert!(close(raw(RewardTerm::TrackAngVelCmd, &s), 1.0));
        s.yaw_rate = 0.1; // one sigma off
        assert!(close(raw(RewardTerm::TrackAngVelCmd, &s), (-1.0f32).exp()));
        s.command.dpsi = -3.0; // saturates at -1.5
        s.yaw_rate = -1.5;
        assert!(close(raw(RewardTerm::TrackAngVelCmd, &s), 1.0));
    }

    #[test]
    fn goal_velocity_projects_on_the_commanded_direction() {
        let mut s = state();
        s.command = Command { dpsi: std::f32::consts::FRAC_PI_2, speed: 1.0 };
        s.base_lin_vel_b = [1.0, 0.0, 0.0]; // walking forward, goal is left
        assert!(close(raw(RewardTerm::TrackGoalVelocity, &s), (-4.0f32).exp()));
        s.base_lin_vel_b = [0.0, 1.0, 0.0]; // sidestepping toward it
        assert!(close(raw(RewardTerm::TrackGoalVelocity, &s), 1.0));
        s.command = Command { dpsi: 0.0, speed: 2.0 };
        s.base_lin_vel_b = [1.5, 0.3, 0.0];
        assert!(close(raw(RewardTerm::TrackGoalVelocity, &s), (-1.0f32).exp()));
    }

    #[test]
    fn orientation_termination_and_collision_terms() {
        let mut s = state();
        s.projected_gravity_b = [0.3, -0.4, -0.866];
        assert!(close(raw(RewardTerm::FlatOrientationL2, &s), 0.25));
        assert_eq!(raw(RewardTerm::IsTerminated, &s), 0.0);
        s.terminated = true;
        assert_eq!(raw(RewardTerm::IsTerminated, &s), 1.0);
        assert_eq!(raw(RewardTerm::BodyCollision, &s), 0.0);
        s.body_obstacle_force_n = 0.5;
        assert_eq!(raw(RewardTerm::BodyCollision, &s), 0.0, "below the noise threshold");
        s.body_obstacle_force_n = 20.0;
        assert_eq!(raw(RewardTerm::BodyCollision, &s), 1.0);
    }

    #[test]
    fn feet_collision_counts_horizontal_impacts_only() {
        let mut s = state();
        // Stance: large load, moderate friction.
        s.foot_force_w = [[80.0, 20.0, 300.0], [0.0; 3]];
        assert_eq!(raw(RewardTerm::FeetCollision, &s), 0.0);
        // Kicking a wall: horizontal force, little load.
        s.foot_force_w = [[60.0, 0.0, 5.0], [0.0, 30.0, 2.0]];
        assert_eq!(raw(RewardTerm::FeetCollision, &s), 2.0);
    }

    #[test]
    fn joint_limit_term_measures_excursion_beyond_soft_limits() {
        let mut s = state();
        assert_eq!(raw(RewardTerm::JointPosLimits, &s), 0.0);
        // Soft limits at factor 0.9: [-0.9, 0.9] and [0.1, 1.9].
        s.joint_pos = &[0.95, 0.0];
        assert!(close(raw(RewardTerm::JointPosLimits, &s), 0.05 + 0.1));
    }

    #[test]
    fn action_rate_slip_and_joint_velocity() {
        let mut s = state();
        s.action = &[0.5, -0.5];
        s.last_action = &[0.0, 0.5];
        assert!(close(raw(RewardTerm::ActionRateL2, &s), 0.25 + 1.0));
        s.foot_vel_w = [[0.3, 0.4, 1.0], [2.0, 0.0, 0.0]];
        assert_eq!(raw(RewardTerm::FootSlip, &s), 0.0, "no foot in contact");
        s.foot_contact = [true, false];
        assert!(close(raw(RewardTerm::FootSlip, &s), 0.25), "vertical speed ignored, swing foot ignored");
        s.joint_vel = &[1.0, -2.0];
        assert!(close(raw(RewardTerm::JointVelL2, &s), 5.0));
    }

    #[test]
    fn in_place_turn_bonus_rewards_turning_toward_the_goal_while_standing() {
        let mut s = state();
        s.command.dpsi = 0.5;
        s.yaw_rate = 1.5;
        assert_eq!(raw(RewardTerm::InPlaceTurnBonus, &s), 0.0, "small heading error");
        s.command.dpsi = -2.0;
        s.yaw_rate = -1.5;
        assert!(close(raw(RewardTerm::InPlaceTurnBonus, &s), 1.0));
        s.yaw_rate = 1.5;
        assert_eq!(raw(RewardTerm::InPlaceTurnBonus, &s), 0.0, "turning away");
        s.yaw_rate = -0.75;
        s.base_lin_vel_b = [0.3, 0.0, 0.0];
        assert!(close(raw(RewardTerm::InPlaceTurnBonus, &s), 0.5 * (-1.0f32).exp()));
    }

    #[test]
    fn manager_weights_scales_by_dt_and_names_terms() {
        let m = RewardManager::new(RewardConfig::default()).unwrap();
        assert_eq!(m.term_names()[0], "track_ang_vel_cmd");
        assert_eq!(m.term_names().len(), 16);
        let mut s = state();
        s.terminated = true;
        let out = m.compute(&s).unwrap();
        // Standing still with dpsi = 0, v* = 0: both tracking kernels are 1.
        let expected = (1.5 + 2.0 - 200.0) * 0.02;
        assert!(close(out.total, expected), "{} vs {expected}", out.total);
        assert!(close(out.terms[3], -4.0));
        assert!(close(out.terms.iter().sum::<f32>(), out.total));
    }

    #[test]
    fn removing_or_zeroing_a_term_is_an_ablation() {
        let mut cfg = RewardConfig::default();
        cfg.terms.retain(|t| t.term != RewardTerm::IsTerminated);
        cfg.terms[0].weight = 0.0;
        let m = RewardManager::new(cfg).unwrap();
        let mut s = state();
        s.terminated = true;
        let out = m.compute(&s).unwrap();
        assert!(close(out.total, 2.0 * 0.02));
        assert!(!m.term_names().contains(&"is_terminated"));
    }

    #[test]
    fn duplicate_terms_and_bad_states_are_rejected() {
        let mut cfg = RewardConfig::default();
        cfg.terms.push(WeightedTerm { term: RewardTerm::FootSlip, weight: 1.0 });
        let e = RewardManager::new(cfg).unwrap_err().to_string();
        assert!(e.contains("reward.terms[16]") && e.contains("foot_slip"), "{e}");
        let m = RewardManager::new(RewardConfig::default()).unwrap();
        let mut s = state();
        s.joint_limits = &LIMITS[..1];
        let e = m.compute(&s).unwrap_err().to_string();
        assert!(e.contains("joint_limits") && e.contains("joint_pos"), "{e}");
        let mut s = state();
        s.dt = 0.0;
        assert!(m.compute(&s).unwrap_err().to_string().contains("`dt`"));
    }

    #[test]
    fn learning_aids_alive_upright_and_posture() {
        let mut s = state();
        assert!(close(raw(RewardTerm::Alive, &s), 1.0));
        assert!(close(raw(RewardTerm::Upright, &s), 1.0));
        assert!(close(raw(RewardTerm::Posture, &s), 1.0));
        s.terminated = true;
        assert!(close(raw(RewardTerm::Alive, &s), 0.0));
        // Tilted by asin(0.25): the upright kernel's e^-1 point.
        s.projected_gravity_b = [0.25, 0.0, -(1.0f32 - 0.0625).sqrt()];
        assert!(close(raw(RewardTerm::Upright, &s), (-1.0f32).exp()));
        // One of two joints a full sigma off: exp(-1/2).
        s.joint_pos = &[0.5, 1.0];
        assert!(close(raw(RewardTerm::Posture, &s), (-0.5f32).exp()));
        let p = RewardParams::default();
        assert_eq!(posture_sigma("waist_yaw_joint", &p), p.posture_sigma_waist_rad);
        assert_eq!(posture_sigma("left_elbow_joint", &p), p.posture_sigma_arms_rad);
        assert_eq!(posture_sigma("right_knee_joint", &p), p.posture_sigma_legs_rad);
    }

    #[test]
    fn gait_contact_follows_the_clock_with_feet_half_a_cycle_apart() {
        assert!(gait_expects_stance(0.1, 0, 0.55) && !gait_expects_stance(0.1, 1, 0.55));
        assert!(!gait_expects_stance(0.7, 0, 0.55) && gait_expects_stance(0.7, 1, 0.55));
        // Double support around the switch: both stand at 0.52 (right from 0.5).
        assert!(gait_expects_stance(0.52, 0, 0.55) && gait_expects_stance(0.52, 1, 0.55));
        let mut s = state();
        s.gait_phase = 0.1;
        s.foot_contact = [true, false];
        assert!(close(raw(RewardTerm::FeetGaitContact, &s), 1.0));
        s.foot_contact = [true, true];
        assert!(close(raw(RewardTerm::FeetGaitContact, &s), 0.5));
        s.foot_contact = [false, true];
        assert!(close(raw(RewardTerm::FeetGaitContact, &s), 0.0));
    }

    #[test]
    fn swing_height_counts_only_feet_in_the_air() {
        let mut s = state();
        s.foot_contact = [true, false];
        s.foot_height_m = [0.0, 0.03];
        assert!(close(raw(RewardTerm::FeetSwingHeight, &s), 0.05f32.powi(2)));
        s.foot_contact = [true, true];
        assert!(close(raw(RewardTerm::FeetSwingHeight, &s), 0.0));
    }

    #[test]
    fn lateral_velocity_counts_only_the_sideways_part() {
        let mut s = state();
        s.base_lin_vel_b = [0.8, 0.0, 0.1];
        assert!(close(raw(RewardTerm::LateralVelocityL2, &s), 0.0), "walking forward costs nothing");
        s.base_lin_vel_b = [0.0, -0.3, 0.0];
        assert!(close(raw(RewardTerm::LateralVelocityL2, &s), 0.09), "crab-walking at 0.3 m/s");
    }

    #[test]
    fn names_match_the_serde_names() {
        for t in [RewardTerm::TrackAngVelCmd, RewardTerm::InPlaceTurnBonus, RewardTerm::JointVelL2, RewardTerm::FeetGaitContact] {
            let w = WeightedTerm { term: t, weight: 1.0 };
            let text = toml::to_string(&w).unwrap();
            assert!(text.contains(&format!("term = \"{}\"", t.name())), "{text}");
        }
    }

    #[test]
    fn episode_sums_accumulate_and_reset() {
        let m = RewardManager::new(RewardConfig::default()).unwrap();
        let mut sums = RewardSums::new(&m);
        let out = m.compute(&state()).unwrap();
        sums.add(&out);
        sums.add(&out);
        assert!(close(sums.total(), 2.0 * out.total));
        let by_name = sums.take();
        assert_eq!(by_name[1].0, "track_goal_velocity");
        assert!(close(by_name[1].1, 2.0 * 2.0 * 0.02));
        assert_eq!(sums.total(), 0.0);
        assert!(sums.take().iter().all(|(_, v)| *v == 0.0));
    }
}
