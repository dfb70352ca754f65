//! Goal-command generators for backbone training (paper II-B, III-A): the
//! robot-centred circular command of eq. (3), the fixed scattered world-goal
//! sequence of the command-form ablation, and the staged velocity curriculum
//! that raises the commanded-speed cap to 3.0 m/s. Both generators emit the
//! same `(dpsi, v*)` [`Command`] through [`CommandSource`], so switching the
//! ablation is a config change.
use crate::angles::{body_bearing, body_to_world, distance, heading_error, wrap_pi};
use crate::error::{check, ConfigError};
use crate::NavRng;
use lpnav_proto::layout::Pose2;
use lpnav_proto::messages::Command;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Something that turns the robot's pose into a `(dpsi, v*)` command.
///
/// All randomness comes from the caller's seeded [`NavRng`], so an env
/// seeded the same way replays the same commands.
pub trait CommandSource {
    /// Starts an episode with the robot at `pose`.
    fn reset(&mut self, rng: &mut NavRng, pose: Pose2);
    /// One policy step of `dt` seconds: re-samples if due and returns the
    /// command for the robot at `pose`.
    fn update(&mut self, pose: Pose2, dt: f32, rng: &mut NavRng) -> Command;
    /// The goal point the command currently steers toward, world frame, m.
    fn goal(&self) -> [f32; 2];
    /// Caps the speeds sampled from now on (the velocity curriculum's level).
    fn set_max_speed(&mut self, v_max: f32);
}

/// Which command generator drives backbone training.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandForm {
    /// Eq. (3): a heading sampled around the robot's yaw, re-sampled as it moves.
    #[default]
    Circular,
    /// The ablation: four scattered world-frame goals in sequence.
    FixedSequence,
}

/// The command section of the config.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CommandConfig {
    /// Generator used for training: `circular` (default) or `fixed_sequence`.
    pub form: CommandForm,
    /// Parameters of the circular command.
    pub circular: CircularCommandConfig,
    /// Parameters of the fixed scattered sequence.
    pub fixed_sequence: FixedSequenceConfig,
    /// Staged commanded-speed cap shared by both forms.
    pub curriculum: VelocityCurriculumConfig,
}

impl CommandConfig {
    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        self.circular.validate(&format!("{prefix}.circular"))?;
        self.fixed_sequence.validate(&format!("{prefix}.fixed_sequence"))?;
        self.curriculum.validate(&format!("{prefix}.curriculum"))
    }

    /// The generator `form` selects, capped at the curriculum's first level.
    pub fn build(&self) -> Result<Box<dyn CommandSource + Send>, ConfigError> {
        let v0 = VelocityCurriculum::new(self.curriculum.clone())?.v_max();
        let mut source: Box<dyn CommandSource + Send> = match self.form {
            CommandForm::Circular => Box::new(CircularCommand::new(self.circular.clone())?),
            CommandForm::FixedSequence => Box::new(FixedSequence::new(self.fixed_sequence.clone())?),
        };
        source.set_max_speed(v0);
        Ok(source)
    }
}

/// Parameters of the circular goal command, eq. (3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CircularCommandConfig {
    /// Half-width of the heading spread around the current yaw, deg. 90 deg:
    /// with the reward's k_psi = omega_max = 1.5 the yaw-rate target saturates
    /// at |dpsi| = 1 rad (57 deg), so a third of the commands exercise the
    /// saturated in-place-turn regime (every larger heading error asks for the
    /// same turn), while most commands stay forward for speed tracking.
    pub theta_max_deg: f32,
    /// Goal radius R: the goal point lies this far along the sampled heading,
    /// m. 5 m gives straight segments of 1.7 s at 3 m/s (enough to settle at
    /// speed) up to 17 s at the slowest speed.
    pub radius_m: f32,
    /// Re-sample when the robot is within this distance of the goal point, m.
    /// 0.5 m: below the footprint diameter, so the point is really reached.
    pub reach_radius_m: f32,
    /// Also re-sample once the robot has passed the goal point along the
    /// commanded heading; the heading-only command lets the robot drift
    /// sideways past the reach circle, which would otherwise never trigger.
    pub resample_on_pass: bool,
    /// Re-sample at the latest this long after the last sample, s (0 = never).
    /// 10 s keeps slow or stalled robots seeing new headings.
    pub resample_period_s: f32,
    /// Lowest commanded speed, m/s. 0.3: a margin below the slowest speed the
    /// navigation tasks use (0.5 m/s); standing still is left to in-place turns.
    pub speed_min_mps: f32,
    /// Highest commanded speed, m/s, before the curriculum's cap applies.
    pub speed_max_mps: f32,
    /// Share of samples that command standing: speed 0 on the robot's
    /// current heading, held until the resample period ends (the goal
    /// point is never reached while standing). 0: the paper's command,
    /// which never stands; a deploy stands whenever it has no goal or has
    /// reached it (mjlab's G1 velocity task commands standing to a share of
    /// its envs likewise).
    pub standing_share: f32,
}

impl Default for CircularCommandConfig {
    fn default() -> Self {
        Self {
            theta_max_deg: 90.0,
            radius_m: 5.0,
            reach_radius_m: 0.5,
            resample_on_pass: true,
            resample_period_s: 10.0,
            speed_min_mps: 0.3,
            speed_max_mps: 3.0,
            standing_share: 0.0,
        }
    }
}

impl CircularCommandConfig {
    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check::non_negative(&format!("{prefix}.theta_max_deg"), self.theta_max_deg)?;
        check::at_most(&format!("{prefix}.theta_max_deg"), self.theta_max_deg, 180.0, "at most 180 deg")?;
        check::positive(&format!("{prefix}.radius_m"), self.radius_m)?;
        check::non_negative(&format!("{prefix}.reach_radius_m"), self.reach_radius_m)?;
        check::non_negative(&format!("{prefix}.resample_period_s"), self.resample_period_s)?;
        check::non_negative(&format!("{prefix}.standing_share"), self.standing_share)?;
        check::at_most(&format!("{prefix}.standing_share"), self.standing_share, 1.0, "a share, at most 1")?;
        speed_range(prefix, self.speed_min_mps, self.speed_max_mps)
    }
}

fn speed_range(prefix: &str, min: f32, max: f32) -> Result<(), ConfigError> {
    check::non_negative(&format!("{prefix}.speed_min_mps"), min)?;
    check::positive(&format!("{prefix}.speed_max_mps"), max)?;
    if min > max {
        return Err(ConfigError::Inconsistent {
            field: format!("{prefix}.speed_min_mps"),
            reason: format!("{min} exceeds speed_max_mps {max}"),
        });
    }
    Ok(())
}

/// Uniform speed in `[min, min(max, cap)]`; a cap below `min` wins.
fn sample_speed(rng: &mut NavRng, min: f32, max: f32, cap: f32) -> f32 {
    let hi = max.min(cap);
    if hi <= min {
        hi.max(0.0)
    } else {
        rng.random_range(min..=hi)
    }
}

/// Eq. (3): target heading `theta = wrap(yaw + U(-theta_max, theta_max))`,
/// goal point `p + R [cos theta, sin theta]`, command
/// `dpsi = wrap(theta - yaw)`. The heading and speed are held until the goal
/// point is reached or passed or the period runs out.
#[derive(Debug, Clone)]
pub struct CircularCommand {
    cfg: CircularCommandConfig,
    speed_cap: f32,
    target_heading: f32,
    goal: [f32; 2],
    speed: f32,
    since_sample_s: f32,
    samples: u64,
}

impl CircularCommand {
    pub fn new(cfg: CircularCommandConfig) -> Result<Self, ConfigError> {
        cfg.validate("command.circular")?;
        let speed_cap = cfg.speed_max_mps;
        Ok(Self { cfg, speed_cap, target_heading: 0.0, goal: [0.0; 2], speed: 0.0, since_sample_s: 0.0, samples: 0 })
    }

    /// The held world-frame target heading theta, rad.
    pub fn target_heading(&self) -> f32 {
        self.target_heading
    }

    /// The held commanded speed v*, m/s.
    pub fn speed(&self) -> f32 {
        self.speed
    }

    /// Headings drawn since construction (episode resets included).
    pub fn samples(&self) -> u64 {
        self.samples
    }

    fn resample(&mut self, pose: Pose2, rng: &mut NavRng) {
        // No draw when the share is 0: the paper's command stream as before.
        let standing = self.cfg.standing_share > 0.0 && rng.random_bool(self.cfg.standing_share as f64);
        let half = self.cfg.theta_max_deg.to_radians();
        let offset = if half > 0.0 && !standing { rng.random_range(-half..=half) } else { 0.0 };
        self.target_heading = wrap_pi(pose.yaw + offset);
        let (s, c) = self.target_heading.sin_cos();
        self.goal = [pose.x + self.cfg.radius_m * c, pose.y + self.cfg.radius_m * s];
        self.speed =
            if standing { 0.0 } else { sample_speed(rng, self.cfg.speed_min_mps, self.cfg.speed_max_mps, self.speed_cap) };
        self.since_sample_s = 0.0;
        self.samples += 1;
    }

    fn due(&self, pose: Pose2) -> bool {
        let p = [pose.x, pose.y];
        if distance(p, self.goal) < self.cfg.reach_radius_m {
            return true;
        }
        if self.cfg.resample_on_pass {
            let (s, c) = self.target_heading.sin_cos();
            let ahead = (p[0] - self.goal[0]) * c + (p[1] - self.goal[1]) * s;
            if ahead >= 0.0 {
                return true;
            }
        }
        self.cfg.resample_period_s > 0.0 && self.since_sample_s >= self.cfg.resample_period_s
    }
}

impl CommandSource for CircularCommand {
    fn reset(&mut self, rng: &mut NavRng, pose: Pose2) {
        self.resample(pose, rng);
    }

    fn update(&mut self, pose: Pose2, dt: f32, rng: &mut NavRng) -> Command {
        self.since_sample_s += dt.max(0.0);
        if self.due(pose) {
            self.resample(pose, rng);
        }
        Command { dpsi: heading_error(self.target_heading, pose.yaw), speed: self.speed }
    }

    fn goal(&self) -> [f32; 2] {
        self.goal
    }

    fn set_max_speed(&mut self, v_max: f32) {
        self.speed_cap = v_max.max(0.0);
    }
}

/// Parameters of the fixed scattered goal sequence (command-form ablation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FixedSequenceConfig {
    /// Nominal goals as `[forward, left]` in the robot's spawn frame, m. The
    /// paper writes them (0, 2.5) ... (0, 10.0) with the second coordinate
    /// the forward distance (its plots' y axis); they are stored here in the
    /// body-frame order (x forward, y left) to avoid that ambiguity.
    pub goals_spawn_frame_m: Vec<[f32; 2]>,
    /// Uniform lateral (left/right) scatter half-width at reset, m (paper: 2.0).
    pub lateral_scatter_m: f32,
    /// Uniform longitudinal (forward/back) scatter half-width at reset, m
    /// (paper: 0.5).
    pub longitudinal_scatter_m: f32,
    /// A goal counts as reached within this distance, m; the next one becomes
    /// active. 0.5 m, as for the circular command.
    pub reach_radius_m: f32,
    /// Lowest commanded speed, m/s (same range as the circular command so
    /// the ablation changes only the goal geometry).
    pub speed_min_mps: f32,
    /// Highest commanded speed, m/s, before the curriculum's cap applies.
    pub speed_max_mps: f32,
}

impl Default for FixedSequenceConfig {
    fn default() -> Self {
        Self {
            goals_spawn_frame_m: vec![[2.5, 0.0], [5.0, 0.0], [7.5, 0.0], [10.0, 0.0]],
            lateral_scatter_m: 2.0,
            longitudinal_scatter_m: 0.5,
            reach_radius_m: 0.5,
            speed_min_mps: 0.3,
            speed_max_mps: 3.0,
        }
    }
}

impl FixedSequenceConfig {
    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        if self.goals_spawn_frame_m.is_empty() {
            return Err(ConfigError::Inconsistent {
                field: format!("{prefix}.goals_spawn_frame_m"),
                reason: "needs at least one goal".into(),
            });
        }
        for (i, g) in self.goals_spawn_frame_m.iter().enumerate() {
            check::finite(&format!("{prefix}.goals_spawn_frame_m[{i}][0]"), g[0])?;
            check::finite(&format!("{prefix}.goals_spawn_frame_m[{i}][1]"), g[1])?;
        }
        check::non_negative(&format!("{prefix}.lateral_scatter_m"), self.lateral_scatter_m)?;
        check::non_negative(&format!("{prefix}.longitudinal_scatter_m"), self.longitudinal_scatter_m)?;
        check::positive(&format!("{prefix}.reach_radius_m"), self.reach_radius_m)?;
        speed_range(prefix, self.speed_min_mps, self.speed_max_mps)
    }
}

/// World-frame goals fixed at reset, visited in order; `dpsi` is the body
/// bearing of the active goal and the speed is held for the episode. After
/// the last goal the command is to stand (speed 0) facing it.
#[derive(Debug, Clone)]
pub struct FixedSequence {
    cfg: FixedSequenceConfig,
    speed_cap: f32,
    goals: Vec<[f32; 2]>,
    active: usize,
    speed: f32,
}

impl FixedSequence {
    pub fn new(cfg: FixedSequenceConfig) -> Result<Self, ConfigError> {
        cfg.validate("command.fixed_sequence")?;
        let speed_cap = cfg.speed_max_mps;
        Ok(Self { cfg, speed_cap, goals: Vec::new(), active: 0, speed: 0.0 })
    }

    /// This episode's scattered goals, world frame.
    pub fn goals(&self) -> &[[f32; 2]] {
        &self.goals
    }

    /// Goals reached so far this episode.
    pub fn reached(&self) -> usize {
        self.active
    }

    /// Every goal reached (the ablation's "rollout completion").
    pub fn is_complete(&self) -> bool {
        !self.goals.is_empty() && self.active >= self.goals.len()
    }
}

fn symmetric(rng: &mut NavRng, half: f32) -> f32 {
    if half > 0.0 {
        rng.random_range(-half..=half)
    } else {
        0.0
    }
}

impl CommandSource for FixedSequence {
    fn reset(&mut self, rng: &mut NavRng, pose: Pose2) {
        self.goals.clear();
        for g in &self.cfg.goals_spawn_frame_m {
            let fwd = g[0] + symmetric(rng, self.cfg.longitudinal_scatter_m);
            let left = g[1] + symmetric(rng, self.cfg.lateral_scatter_m);
            self.goals.push(body_to_world(pose, [fwd, left]));
        }
        self.active = 0;
        self.speed = sample_speed(rng, self.cfg.speed_min_mps, self.cfg.speed_max_mps, self.speed_cap);
    }

    fn update(&mut self, pose: Pose2, _dt: f32, _rng: &mut NavRng) -> Command {
        let p = [pose.x, pose.y];
        // One goal per step at most: a goal must be approached on its own.
        if let Some(g) = self.goals.get(self.active) {
            if distance(p, *g) < self.cfg.reach_radius_m {
                self.active += 1;
            }
        }
        let dpsi = body_bearing(pose, self.goal());
        let speed = if self.is_complete() { 0.0 } else { self.speed };
        Command { dpsi, speed }
    }

    fn goal(&self) -> [f32; 2] {
        let last = self.goals.len().saturating_sub(1);
        self.goals.get(self.active.min(last)).copied().unwrap_or_default()
    }

    fn set_max_speed(&mut self, v_max: f32) {
        self.speed_cap = v_max.max(0.0);
    }
}

/// Staged commanded-speed cap (paper: three stages ending at 3.0 m/s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VelocityCurriculumConfig {
    /// Speed caps of the stages, m/s, strictly increasing. [1, 2, 3]: equal
    /// 1 m/s steps, the last being the paper's final v_max = 3.0 m/s.
    pub levels_mps: Vec<f32>,
    /// Promote when the tracking score (episode mean of the
    /// track_goal_velocity kernel, in [0, 1]) reaches this. 0.7 corresponds
    /// to an RMS speed error of about 0.3 m/s with the 0.5 m/s kernel width,
    /// comfortably inside the paper's 0.5 m/s "trackable" bound.
    pub promote_threshold: f32,
    /// Episodes to finish at a level before promotion is considered. 4096:
    /// half of the 8192-env batch, so the score describes the population,
    /// not the first few envs to finish.
    pub min_episodes_per_level: u64,
    /// Horizon of the score's moving average, episodes (an exact mean until
    /// that many have been seen). 2048: smooths batch-to-batch noise while
    /// following the policy's improvement within a few PPO iterations.
    pub ema_horizon_episodes: u64,
}

impl Default for VelocityCurriculumConfig {
    fn default() -> Self {
        Self {
            levels_mps: vec![1.0, 2.0, 3.0],
            promote_threshold: 0.7,
            min_episodes_per_level: 4096,
            ema_horizon_episodes: 2048,
        }
    }
}

impl VelocityCurriculumConfig {
    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let field = format!("{prefix}.levels_mps");
        if self.levels_mps.is_empty() {
            return Err(ConfigError::Inconsistent { field, reason: "needs at least one level".into() });
        }
        for (i, v) in self.levels_mps.iter().enumerate() {
            check::positive(&format!("{field}[{i}]"), *v)?;
        }
        if let Some(i) = self.levels_mps.windows(2).position(|w| w[1] <= w[0]) {
            return Err(ConfigError::Inconsistent {
                field,
                reason: format!(
                    "levels must increase strictly, but [{}] = {} follows {}",
                    i + 1,
                    self.levels_mps[i + 1],
                    self.levels_mps[i]
                ),
            });
        }
        check::unit_interval(&format!("{prefix}.promote_threshold"), self.promote_threshold)?;
        if self.ema_horizon_episodes == 0 {
            return Err(ConfigError::Invalid {
                field: format!("{prefix}.ema_horizon_episodes"),
                requirement: ">= 1",
                value: "0".into(),
            });
        }
        Ok(())
    }
}

/// Checkpointable progress of the velocity curriculum.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VelocityCurriculumState {
    /// Index into `levels_mps`.
    pub level: usize,
    /// Episodes recorded at the current level.
    pub episodes_at_level: u64,
    /// Moving average of the tracking score at the current level.
    pub score_average: f32,
}

/// The curriculum: records each finished episode's tracking score and
/// promotes to the next speed level when the average passes the threshold.
#[derive(Debug, Clone)]
pub struct VelocityCurriculum {
    cfg: VelocityCurriculumConfig,
    state: VelocityCurriculumState,
}

impl VelocityCurriculum {
    pub fn new(cfg: VelocityCurriculumConfig) -> Result<Self, ConfigError> {
        Self::from_state(cfg, VelocityCurriculumState::default())
    }

    /// Resumes from a checkpointed state.
    pub fn from_state(cfg: VelocityCurriculumConfig, state: VelocityCurriculumState) -> Result<Self, ConfigError> {
        cfg.validate("command.curriculum")?;
        if state.level >= cfg.levels_mps.len() {
            return Err(ConfigError::Inconsistent {
                field: "command.curriculum.levels_mps".into(),
                reason: format!(
                    "checkpointed level {} but only {} levels are configured",
                    state.level,
                    cfg.levels_mps.len()
                ),
            });
        }
        Ok(Self { cfg, state })
    }

    pub fn state(&self) -> &VelocityCurriculumState {
        &self.state
    }

    pub fn config(&self) -> &VelocityCurriculumConfig {
        &self.cfg
    }

    pub fn level(&self) -> usize {
        self.state.level
    }

    /// The commanded-speed cap of the current level, m/s.
    pub fn v_max(&self) -> f32 {
        self.cfg.levels_mps[self.state.level]
    }

    pub fn is_final(&self) -> bool {
        self.state.level + 1 == self.cfg.levels_mps.len()
    }

    /// Records one finished episode's tracking score (non-finite scores are
    /// ignored) and returns whether this promoted the curriculum.
    pub fn record_episode(&mut self, tracking_score: f32) -> bool {
        if !tracking_score.is_finite() {
            return false;
        }
        let s = &mut self.state;
        s.episodes_at_level += 1;
        let alpha = 1.0 / (s.episodes_at_level.min(self.cfg.ema_horizon_episodes) as f32);
        s.score_average += alpha * (tracking_score.clamp(0.0, 1.0) - s.score_average);
        let ready =
            s.episodes_at_level >= self.cfg.min_episodes_per_level && s.score_average >= self.cfg.promote_threshold;
        if ready && !self.is_final() {
            self.state = VelocityCurriculumState { level: self.state.level + 1, ..Default::default() };
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeded_rng;
    use std::f32::consts::PI;

    #[test]
    fn circular_command_samples_within_the_spread_and_places_the_goal_at_r() {
        let mut cmd = CircularCommand::new(CircularCommandConfig::default()).unwrap();
        let mut rng = seeded_rng(3);
        let pose = Pose2 { x: 1.0, y: -2.0, yaw: 3.0 };
        let mut max_abs = 0.0f32;
        for _ in 0..2000 {
            cmd.reset(&mut rng, pose);
            let c = cmd.update(pose, 0.02, &mut rng);
            assert!(c.dpsi.abs() <= PI / 2.0 + 1e-5, "{}", c.dpsi);
            assert!((0.3..=3.0).contains(&c.speed));
            assert!((distance([pose.x, pose.y], cmd.goal()) - 5.0).abs() < 1e-4);
            // The goal lies along the target heading.
            let b = crate::angles::world_bearing([pose.x, pose.y], cmd.goal());
            assert!(heading_error(b, cmd.target_heading()).abs() < 1e-4);
            max_abs = max_abs.max(c.dpsi.abs());
        }
        assert!(max_abs > 1.5, "the spread is used: {max_abs}");
    }

    #[test]
    fn a_standing_sample_holds_speed_0_on_the_current_heading_until_the_period_ends() {
        let cfg = CircularCommandConfig { standing_share: 0.25, ..CircularCommandConfig::default() };
        let mut rng = seeded_rng(8);
        let pose = Pose2 { x: 0.5, y: 1.0, yaw: -1.0 };
        let mut standing = 0;
        for _ in 0..400 {
            let mut cmd = CircularCommand::new(cfg.clone()).unwrap();
            cmd.reset(&mut rng, pose);
            let c = cmd.update(pose, 0.02, &mut rng);
            if c.speed == 0.0 {
                standing += 1;
                assert!(c.dpsi.abs() < 1e-6, "standing faces where the robot faces: {}", c.dpsi);
                // Standing still never reaches or passes the goal point: the
                // command holds for the period, then re-samples.
                for _ in 0..(9.9 / 0.1) as usize {
                    assert_eq!(cmd.update(pose, 0.1, &mut rng).speed, 0.0);
                }
                assert_eq!(cmd.samples(), 1);
                cmd.update(pose, 0.2, &mut rng);
                assert_eq!(cmd.samples(), 2, "re-sampled after the period");
            } else {
                assert!((0.3..=3.0).contains(&c.speed), "{}", c.speed);
            }
        }
        assert!((60..=140).contains(&standing), "about a quarter of 400 samples stand: {standing}");
        let bad = CircularCommandConfig { standing_share: 1.5, ..CircularCommandConfig::default() };
        assert!(bad.validate("command.circular").unwrap_err().to_string().contains("standing_share"));
    }

    #[test]
    fn circular_dpsi_is_the_held_heading_minus_current_yaw() {
        let mut cmd = CircularCommand::new(CircularCommandConfig::default()).unwrap();
        let mut rng = seeded_rng(4);
        let pose = Pose2::default();
        cmd.reset(&mut rng, pose);
        let theta = cmd.target_heading();
        // The robot turns in place by 0.3 rad: same heading, smaller error.
        let turned = Pose2 { yaw: 0.3, ..pose };
        let c = cmd.update(turned, 0.02, &mut rng);
        assert_eq!(cmd.samples(), 1, "turning in place does not re-sample");
        assert!((c.dpsi - wrap_pi(theta - 0.3)).abs() < 1e-6);
    }

    #[test]
    fn circular_resamples_on_reach_pass_and_period() {
        let cfg = CircularCommandConfig { theta_max_deg: 0.0, ..CircularCommandConfig::default() };
        let mut cmd = CircularCommand::new(cfg).unwrap();
        let mut rng = seeded_rng(5);
        cmd.reset(&mut rng, Pose2::default());
        assert_eq!(cmd.goal(), [5.0, 0.0]);
        cmd.update(Pose2 { x: 4.0, y: 1.0, yaw: 0.0 }, 0.02, &mut rng);
        assert_eq!(cmd.samples(), 1, "not yet reached or passed");
        cmd.update(Pose2 { x: 4.7, y: 0.0, yaw: 0.0 }, 0.02, &mut rng);
        assert_eq!(cmd.samples(), 2, "within reach radius");
        assert!((cmd.goal()[0] - 9.7).abs() < 1e-5);
        // Drifting 2 m sideways past the goal line also re-samples.
        cmd.update(Pose2 { x: 9.8, y: 2.0, yaw: 0.0 }, 0.02, &mut rng);
        assert_eq!(cmd.samples(), 3);
        // Standing still re-samples when the period runs out.
        let still = Pose2 { x: 9.8, y: 2.0, yaw: 0.0 };
        for _ in 0..490 {
            cmd.update(still, 0.02, &mut rng);
        }
        assert_eq!(cmd.samples(), 3, "9.8 s in");
        for _ in 0..20 {
            cmd.update(still, 0.02, &mut rng);
        }
        assert_eq!(cmd.samples(), 4, "the 10 s period ran out once");
    }

    #[test]
    fn speed_cap_limits_sampled_speeds() {
        let mut cmd = CircularCommand::new(CircularCommandConfig::default()).unwrap();
        cmd.set_max_speed(1.0);
        let mut rng = seeded_rng(6);
        for _ in 0..500 {
            cmd.reset(&mut rng, Pose2::default());
            assert!((0.3..=1.0).contains(&cmd.speed()));
        }
        cmd.set_max_speed(0.1);
        cmd.reset(&mut rng, Pose2::default());
        assert_eq!(cmd.speed(), 0.1, "a cap below the minimum wins");
    }

    #[test]
    fn commands_are_reproducible_from_the_seed() {
        let run = |seed| {
            let mut cmd = CircularCommand::new(CircularCommandConfig::default()).unwrap();
            let mut rng = seeded_rng(seed);
            cmd.reset(&mut rng, Pose2::default());
            (0..300)
                .map(|i| cmd.update(Pose2 { x: i as f32 * 0.06, y: 0.0, yaw: 0.0 }, 0.02, &mut rng))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(11), run(11));
        assert_ne!(run(11), run(12));
    }

    #[test]
    fn fixed_sequence_scatters_goals_in_the_spawn_frame() {
        let mut seq = FixedSequence::new(FixedSequenceConfig::default()).unwrap();
        let mut rng = seeded_rng(7);
        // Spawn at (10, 5) facing +y: "forward" is world +y, "left" is -x.
        let spawn = Pose2 { x: 10.0, y: 5.0, yaw: PI / 2.0 };
        for _ in 0..200 {
            seq.reset(&mut rng, spawn);
            assert_eq!(seq.goals().len(), 4);
            for (k, g) in seq.goals().iter().enumerate() {
                let fwd = g[1] - 5.0;
                let left = -(g[0] - 10.0);
                let nominal = 2.5 * (k as f32 + 1.0);
                assert!((fwd - nominal).abs() <= 0.5 + 1e-4, "goal {k} forward {fwd}");
                assert!(left.abs() <= 2.0 + 1e-4, "goal {k} lateral {left}");
            }
        }
    }

    #[test]
    fn fixed_sequence_advances_on_reach_and_stops_at_the_end() {
        let cfg = FixedSequenceConfig { lateral_scatter_m: 0.0, longitudinal_scatter_m: 0.0, ..Default::default() };
        let mut seq = FixedSequence::new(cfg).unwrap();
        let mut rng = seeded_rng(8);
        seq.reset(&mut rng, Pose2::default());
        let c = seq.update(Pose2 { x: 0.0, y: 0.0, yaw: 0.5 }, 0.02, &mut rng);
        assert!((c.dpsi + 0.5).abs() < 1e-6, "bearing of (2.5, 0) from yaw 0.5");
        assert!(c.speed > 0.0);
        for (k, x) in [2.4f32, 4.9, 7.4, 9.9].iter().enumerate() {
            seq.update(Pose2 { x: *x, y: 0.0, yaw: 0.0 }, 0.02, &mut rng);
            assert_eq!(seq.reached(), k + 1);
        }
        assert!(seq.is_complete());
        let c = seq.update(Pose2 { x: 9.9, y: 0.0, yaw: 0.0 }, 0.02, &mut rng);
        assert_eq!(c.speed, 0.0);
        assert_eq!(seq.goal(), [10.0, 0.0]);
    }

    #[test]
    fn curriculum_promotes_only_after_enough_good_episodes() {
        let cfg =
            VelocityCurriculumConfig { min_episodes_per_level: 10, ema_horizon_episodes: 5, ..Default::default() };
        let mut cur = VelocityCurriculum::new(cfg).unwrap();
        assert_eq!(cur.v_max(), 1.0);
        for _ in 0..50 {
            assert!(!cur.record_episode(0.5), "below threshold never promotes");
        }
        let promoted_at = (1..=20).find(|_| cur.record_episode(0.9)).unwrap();
        // The average climbs 0.5 -> 0.9 with alpha 1/5: above 0.7 after 4 episodes.
        assert_eq!(promoted_at, 4);
        assert_eq!(cur.v_max(), 2.0);
        assert_eq!(cur.state().episodes_at_level, 0);
        let promoted_at = (1..=20).find(|_| cur.record_episode(0.9)).unwrap();
        assert_eq!(promoted_at, 10, "min_episodes_per_level at the new level");
        assert_eq!(cur.v_max(), 3.0);
        assert!(cur.is_final());
        assert!((0..100).all(|_| !cur.record_episode(1.0)), "no level beyond the last");
        assert_eq!(cur.v_max(), 3.0);
    }

    #[test]
    fn curriculum_state_round_trips_and_is_checked() {
        let mut cur = VelocityCurriculum::new(VelocityCurriculumConfig::default()).unwrap();
        cur.record_episode(0.4);
        let text = toml::to_string(cur.state()).unwrap();
        let state: VelocityCurriculumState = toml::from_str(&text).unwrap();
        let resumed = VelocityCurriculum::from_state(VelocityCurriculumConfig::default(), state).unwrap();
        assert_eq!(resumed.state(), cur.state());
        let bad = VelocityCurriculumState { level: 3, ..Default::default() };
        let e = VelocityCurriculum::from_state(VelocityCurriculumConfig::default(), bad).unwrap_err().to_string();
        assert!(e.contains("level 3") && e.contains("3 levels"), "{e}");
    }

    #[test]
    fn curriculum_rejects_non_increasing_levels() {
        let cfg = VelocityCurriculumConfig { levels_mps: vec![1.0, 1.0, 3.0], ..Default::default() };
        let e = VelocityCurriculum::new(cfg).unwrap_err().to_string();
        assert!(e.contains("command.curriculum.levels_mps") && e.contains("increase"), "{e}");
    }

    #[test]
    fn build_selects_the_form_and_applies_the_first_level() {
        let mut rng = seeded_rng(9);
        let mut cfg = CommandConfig::default();
        let mut src = cfg.build().unwrap();
        src.reset(&mut rng, Pose2::default());
        let c = src.update(Pose2::default(), 0.02, &mut rng);
        assert!(c.speed <= 1.0, "level-0 cap: {}", c.speed);
        cfg.form = CommandForm::FixedSequence;
        let mut src = cfg.build().unwrap();
        src.reset(&mut rng, Pose2::default());
        let g = src.goal();
        assert!((2.0..=3.0).contains(&g[0]) && g[1].abs() <= 2.0, "{g:?}");
    }
}
