//! Episode terminations: falls, hard collisions, goal arrival and the time
//! limit, mapped onto the wire protocol's [`EpisodeEnd`]. The time-out is kept
//! apart from real terminations because PPO bootstraps the value of a
//! truncated episode but not of a failed or finished one.
use crate::error::{check, ConfigError};
use lpnav_proto::messages::EpisodeEnd;
use serde::{Deserialize, Serialize};

/// Termination thresholds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerminationConfig {
    /// Fall when the base (pelvis) is lower than this, m. 0.45: the G1's
    /// pelvis stands at ~0.78 m and stays above ~0.6 m in its deepest gait
    /// crouch, while sitting or kneeling brings it to ~0.3 m.
    pub min_base_height_m: f32,
    /// Fall when the torso tilts further than this from upright, deg
    /// (from the projected gravity). 60: a 3 m/s gait leans ~20 deg at most,
    /// and beyond ~60 deg the G1 cannot recover.
    pub max_tilt_deg: f32,
    /// Hard collision when an obstacle contact force exceeds this, N. 350 N,
    /// about the G1's weight (35 kg): brushing a wall with an arm produces
    /// tens of newtons, running into it a force comparable to the body weight.
    pub hard_collision_force_n: f32,
    /// Hard collision when a body penetrates an obstacle deeper than this, m.
    /// 0.05: the contact solver keeps resting contacts within millimetres,
    /// so 5 cm means the body drove through the obstacle's surface.
    pub hard_collision_penetration_m: f32,
    /// Episode time limit, s (a truncation, bootstrapped). 20 s is mjlab's
    /// locomotion default; navigation evaluation sets 40 s so that the 23-31 s
    /// on-time windows of the paper fit with room for late arrivals.
    pub time_limit_s: f32,
    /// End the episode when the goal is reached (navigation tasks); off for
    /// circular-command locomotion, whose goal points are re-sampled instead.
    pub end_on_goal: bool,
    /// The goal counts as reached within this distance, m. 0.5 m: less than
    /// the footprint diameter, and the distance the command sources use.
    pub goal_radius_m: f32,
}

impl Default for TerminationConfig {
    fn default() -> Self {
        Self {
            min_base_height_m: 0.45,
            max_tilt_deg: 60.0,
            hard_collision_force_n: 350.0,
            hard_collision_penetration_m: 0.05,
            time_limit_s: 20.0,
            end_on_goal: false,
            goal_radius_m: 0.5,
        }
    }
}

impl TerminationConfig {
    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check::finite(&format!("{prefix}.min_base_height_m"), self.min_base_height_m)?;
        check::positive(&format!("{prefix}.max_tilt_deg"), self.max_tilt_deg)?;
        check::at_most(&format!("{prefix}.max_tilt_deg"), self.max_tilt_deg, 180.0, "at most 180 deg")?;
        check::positive(&format!("{prefix}.hard_collision_force_n"), self.hard_collision_force_n)?;
        check::non_negative(&format!("{prefix}.hard_collision_penetration_m"), self.hard_collision_penetration_m)?;
        check::positive(&format!("{prefix}.time_limit_s"), self.time_limit_s)?;
        check::non_negative(&format!("{prefix}.goal_radius_m"), self.goal_radius_m)
    }
}

/// What the termination check reads at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TerminationInput {
    /// Base height above the ground, m.
    pub base_height_m: f32,
    /// Gravity direction in the body frame ([0, 0, -1] upright).
    pub projected_gravity_b: [f32; 3],
    /// Largest obstacle contact force this step, N.
    pub max_obstacle_force_n: f32,
    /// Deepest obstacle penetration this step, m (>= 0; 0 = none).
    pub max_penetration_m: f32,
    /// Time since the episode started, s.
    pub elapsed_s: f32,
    /// Distance to the goal, m, for navigation tasks.
    pub goal_distance_m: Option<f32>,
}

/// Tilt from upright implied by a projected gravity vector, rad.
pub fn tilt_from_gravity(g_b: [f32; 3]) -> f32 {
    let n = (g_b[0] * g_b[0] + g_b[1] * g_b[1] + g_b[2] * g_b[2]).sqrt();
    if n.is_nan() || n <= 0.0 {
        return std::f32::consts::PI;
    }
    (-g_b[2] / n).clamp(-1.0, 1.0).acos()
}

/// Whether PPO should bootstrap the value after this end: only truncations
/// (time-out, or an actor stopping mid-episode) are not true terminals.
pub fn is_truncation(end: EpisodeEnd) -> bool {
    matches!(end, EpisodeEnd::TimeOut | EpisodeEnd::Unfinished)
}

/// Applies the [`TerminationConfig`].
#[derive(Debug, Clone)]
pub struct Termination {
    cfg: TerminationConfig,
    cos_max_tilt: f32,
}

impl Termination {
    pub fn new(cfg: TerminationConfig) -> Result<Self, ConfigError> {
        cfg.validate("termination")?;
        let cos_max_tilt = cfg.max_tilt_deg.to_radians().cos();
        Ok(Self { cfg, cos_max_tilt })
    }

    pub fn config(&self) -> &TerminationConfig {
        &self.cfg
    }

    /// Why the episode ends this step, if it does. When several apply, a fall
    /// wins over a collision (it is the worse outcome), both over reaching the
    /// goal, and any real end over the time-out (arriving on the last step
    /// is still arriving). A NaN state counts as a fall.
    pub fn check(&self, s: &TerminationInput) -> Option<EpisodeEnd> {
        let g = s.projected_gravity_b;
        let n = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        let upright = if n > 0.0 { -g[2] / n } else { f32::NAN };
        let fell = s.base_height_m.is_nan()
            || s.base_height_m < self.cfg.min_base_height_m
            || upright.is_nan()
            || upright < self.cos_max_tilt;
        if fell {
            return Some(EpisodeEnd::Fall);
        }
        if s.max_obstacle_force_n > self.cfg.hard_collision_force_n
            || s.max_penetration_m > self.cfg.hard_collision_penetration_m
        {
            return Some(EpisodeEnd::HardCollision);
        }
        if self.cfg.end_on_goal && s.goal_distance_m.is_some_and(|d| d <= self.cfg.goal_radius_m) {
            return Some(EpisodeEnd::GoalReached);
        }
        if s.elapsed_s >= self.cfg.time_limit_s {
            return Some(EpisodeEnd::TimeOut);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn upright() -> TerminationInput {
        TerminationInput {
            base_height_m: 0.78,
            projected_gravity_b: [0.0, 0.0, -1.0],
            max_obstacle_force_n: 0.0,
            max_penetration_m: 0.0,
            elapsed_s: 1.0,
            goal_distance_m: Some(3.0),
        }
    }

    fn nav() -> Termination {
        Termination::new(TerminationConfig { end_on_goal: true, ..Default::default() }).unwrap()
    }

    #[test]
    fn standing_robot_keeps_going() {
        assert_eq!(nav().check(&upright()), None);
    }

    #[test]
    fn low_base_or_large_tilt_is_a_fall() {
        let t = nav();
        assert_eq!(t.check(&TerminationInput { base_height_m: 0.3, ..upright() }), Some(EpisodeEnd::Fall));
        let a = 70f32.to_radians();
        let tilted = TerminationInput { projected_gravity_b: [a.sin(), 0.0, -a.cos()], ..upright() };
        assert_eq!(t.check(&tilted), Some(EpisodeEnd::Fall));
        let a = 50f32.to_radians();
        let leaning = TerminationInput { projected_gravity_b: [0.0, a.sin(), -a.cos()], ..upright() };
        assert_eq!(t.check(&leaning), None);
        assert!((tilt_from_gravity(leaning.projected_gravity_b) - a).abs() < 1e-5);
        let nan = TerminationInput { base_height_m: f32::NAN, ..upright() };
        assert_eq!(t.check(&nan), Some(EpisodeEnd::Fall));
    }

    #[test]
    fn hard_collision_by_force_or_penetration() {
        let t = nav();
        assert_eq!(t.check(&TerminationInput { max_obstacle_force_n: 100.0, ..upright() }), None, "a brush");
        assert_eq!(
            t.check(&TerminationInput { max_obstacle_force_n: 400.0, ..upright() }),
            Some(EpisodeEnd::HardCollision)
        );
        assert_eq!(
            t.check(&TerminationInput { max_penetration_m: 0.08, ..upright() }),
            Some(EpisodeEnd::HardCollision)
        );
    }

    #[test]
    fn goal_and_time_out() {
        let t = nav();
        let at_goal = TerminationInput { goal_distance_m: Some(0.4), ..upright() };
        assert_eq!(t.check(&at_goal), Some(EpisodeEnd::GoalReached));
        let late = TerminationInput { elapsed_s: 20.0, ..upright() };
        assert_eq!(t.check(&late), Some(EpisodeEnd::TimeOut));
        assert_eq!(t.check(&TerminationInput { elapsed_s: 20.0, ..at_goal }), Some(EpisodeEnd::GoalReached));
        let loco = Termination::new(TerminationConfig::default()).unwrap();
        assert_eq!(loco.check(&at_goal), None, "locomotion does not end at goal points");
    }

    #[test]
    fn only_truncations_bootstrap() {
        assert!(is_truncation(EpisodeEnd::TimeOut));
        assert!(is_truncation(EpisodeEnd::Unfinished));
        assert!(!is_truncation(EpisodeEnd::Fall));
        assert!(!is_truncation(EpisodeEnd::HardCollision));
        assert!(!is_truncation(EpisodeEnd::GoalReached));
    }

    #[test]
    fn negative_time_limit_is_rejected_by_name() {
        let e = Termination::new(TerminationConfig { time_limit_s: -1.0, ..Default::default() }).unwrap_err();
        assert!(e.to_string().contains("termination.time_limit_s"), "{e}");
    }
}
