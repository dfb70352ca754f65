//! The route-shaping gate of eq. 5-6: how much the teacher's heading label
//! follows the sparse key goal (alpha = 1) versus the bypass waypoint
//! (alpha = 0), decided from the same raycasts the student sees.

use crate::angle::wrap_angle;
use crate::config::GateConfig;

/// Clearances and gate values of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateReading {
    /// Forward clearance d_f = d_max * min(rho_f), m.
    pub d_front: f32,
    /// Clearance on the key-goal side d_gs, m.
    pub d_goal_side: f32,
    /// Eq. 5 before smoothing.
    pub alpha_raw: f32,
    /// After the asymmetric EMA.
    pub alpha: f32,
}

/// Eq. 5-6 with the EMA state of one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct RouteShapingGate {
    cfg: GateConfig,
    /// None until the first reading of an episode.
    alpha: Option<f32>,
}

impl RouteShapingGate {
    pub fn new(cfg: GateConfig) -> Self {
        Self { cfg, alpha: None }
    }

    /// A gate whose EMA already holds `alpha` (tests, resuming an episode).
    pub fn with_alpha(cfg: GateConfig, alpha: f32) -> Self {
        Self { cfg, alpha: Some(alpha.clamp(0.0, 1.0)) }
    }

    pub fn config(&self) -> &GateConfig {
        &self.cfg
    }

    /// Smoothed alpha so far; None before the first update of an episode.
    pub fn alpha(&self) -> Option<f32> {
        self.alpha
    }

    /// Forgets the EMA state for a new episode.
    pub fn reset(&mut self) {
        self.alpha = None;
    }

    /// Clearance d_max * min(rho) of one ray group, m. Values are clamped to
    /// [0, 1]; NaN readings are ignored; an empty group reads as open.
    pub fn clearance(&self, rays: &[f32]) -> f32 {
        let nearest = rays.iter().copied().filter(|v| !v.is_nan()).fold(1.0f32, f32::min).clamp(0.0, 1.0);
        self.cfg.d_max * nearest
    }

    /// Eq. 5: the raw gate from front clearance and the key-goal side,
    /// without touching the EMA (the reading's `alpha` equals `alpha_raw`).
    /// The key-goal side is the left group when the key bearing is positive
    /// (goal to the left), the right group otherwise.
    pub fn raw(&self, front: &[f32], left: &[f32], right: &[f32], key_bearing: f32) -> GateReading {
        let d_front = self.clearance(front);
        let d_goal_side = self.clearance(if key_bearing > 0.0 { left } else { right });
        let alpha_raw = if d_goal_side < self.cfg.d_block { 0.0 } else { sigmoid(self.cfg.k_alpha * (d_front - self.cfg.d_turn)) };
        GateReading { d_front, d_goal_side, alpha_raw, alpha: alpha_raw }
    }

    /// One policy step: eq. 5 then the asymmetric EMA,
    /// alpha_t = alpha_{t-1} + mu (alpha_raw - alpha_{t-1}), mu = mu_up when
    /// rising and mu_down otherwise. The first step of an episode starts the
    /// EMA at alpha_raw, so there is no start-up transient from an arbitrary
    /// initial value.
    pub fn update(&mut self, front: &[f32], left: &[f32], right: &[f32], key_bearing: f32) -> GateReading {
        let GateReading { d_front, d_goal_side, alpha_raw, .. } = self.raw(front, left, right, key_bearing);
        let alpha = match self.alpha {
            None => alpha_raw,
            Some(prev) => {
                let mu = if alpha_raw > prev { self.cfg.mu_up } else { self.cfg.mu_down };
                (prev + mu * (alpha_raw - prev)).clamp(0.0, 1.0)
            }
        };
        self.alpha = Some(alpha);
        GateReading { d_front, d_goal_side, alpha_raw, alpha }
    }
}

/// Logistic sigmoid.
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Eq. 6 on the circle: alpha * key + (1 - alpha) * waypoint, taken along
/// the shorter arc from the waypoint bearing to the key bearing, so +179 and
/// -179 degrees blend to about 180 degrees rather than 0. Result in [-pi, pi).
pub fn blend_bearings(alpha: f32, key_bearing: f32, waypoint_bearing: f32) -> f32 {
    let wp = wrap_angle(waypoint_bearing);
    wrap_angle(wp + alpha.clamp(0.0, 1.0) * wrap_angle(key_bearing - wp))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::PI;

    const OPEN: [f32; 64] = [1.0; 64];

    fn rays(value: f32) -> [f32; 64] {
        [value; 64]
    }

    #[test]
    fn open_space_opens_the_gate() {
        // The smoothed gate climbs to 1 in the open, at the slow rate.
        let mut rising = RouteShapingGate::with_alpha(GateConfig::default(), 0.0);
        let mut alpha = 0.0;
        for _ in 0..200 {
            alpha = rising.update(&OPEN, &OPEN, &OPEN, 0.3).alpha;
        }
        assert!(alpha > 0.99, "alpha {alpha}");
        let gate = RouteShapingGate::new(GateConfig::default());
        let r = gate.raw(&OPEN, &OPEN, &OPEN, 0.3);
        assert_eq!((r.d_front, r.d_goal_side), (4.0, 4.0));
        assert!(r.alpha_raw > 0.99, "alpha {}", r.alpha_raw);
    }

    #[test]
    fn blocked_goal_side_closes_the_gate() {
        let gate = RouteShapingGate::new(GateConfig::default());
        let near = rays(0.1); // 0.4 m < d_block
        // Goal to the left, left blocked: closed even with the front open.
        assert_eq!(gate.raw(&OPEN, &near, &OPEN, 0.5).alpha_raw, 0.0);
        // Goal to the right, only the left is blocked: stays open.
        assert!(gate.raw(&OPEN, &near, &OPEN, -0.5).alpha_raw > 0.99);
        // Zero bearing counts as the right side.
        assert_eq!(gate.raw(&OPEN, &OPEN, &near, 0.0).alpha_raw, 0.0);
        // The smoothed gate falls towards 0 step by step and gets there.
        let mut smoothed = RouteShapingGate::with_alpha(GateConfig::default(), 1.0);
        let mut alpha = 1.0;
        for _ in 0..30 {
            alpha = smoothed.update(&OPEN, &near, &OPEN, 0.5).alpha;
        }
        assert!(alpha < 1e-6, "alpha {alpha}");
    }

    #[test]
    fn single_close_ray_sets_the_clearance() {
        let gate = RouteShapingGate::new(GateConfig::default());
        let mut front = OPEN;
        front[37] = 0.25;
        let r = gate.raw(&front, &OPEN, &OPEN, 0.0);
        assert_eq!(r.d_front, 1.0);
        assert!((r.alpha_raw - sigmoid(4.0 * (1.0 - 1.5))).abs() < 1e-6);
    }

    #[test]
    fn half_open_at_turn_distance() {
        let gate = RouteShapingGate::new(GateConfig::default());
        let r = gate.raw(&rays(1.5 / 4.0), &OPEN, &OPEN, 0.0);
        assert!((r.alpha_raw - 0.5).abs() < 1e-6);
    }

    #[test]
    fn ema_rises_with_mu_up_and_falls_with_mu_down() {
        let cfg = GateConfig::default();
        let mut gate = RouteShapingGate::with_alpha(cfg.clone(), 0.2);
        let open_raw = gate.raw(&OPEN, &OPEN, &OPEN, 0.0).alpha_raw;
        let up = gate.update(&OPEN, &OPEN, &OPEN, 0.0);
        assert!((up.alpha - (0.2 + 0.1 * (open_raw - 0.2))).abs() < 1e-6, "rise {}", up.alpha);
        let mut gate = RouteShapingGate::with_alpha(cfg, 0.8);
        let down = gate.update(&OPEN, &OPEN, &rays(0.05), 0.0);
        assert_eq!(down.alpha_raw, 0.0);
        assert!((down.alpha - 0.4).abs() < 1e-6, "fall {}", down.alpha);
        let again = gate.update(&OPEN, &OPEN, &rays(0.05), 0.0);
        assert!((again.alpha - 0.2).abs() < 1e-6);
    }

    #[test]
    fn first_update_starts_at_raw_and_reset_forgets() {
        let mut gate = RouteShapingGate::new(GateConfig::default());
        let r = gate.update(&rays(0.1), &OPEN, &OPEN, 0.0);
        assert_eq!(r.alpha, r.alpha_raw);
        gate.reset();
        assert_eq!(gate.alpha(), None);
    }

    #[test]
    fn blend_is_circular() {
        let deg = PI / 180.0;
        let b = blend_bearings(0.5, 179.0 * deg, -179.0 * deg);
        assert!((b.abs() - PI).abs() < 1e-4, "blend {} deg", b / deg);
        assert!((blend_bearings(0.0, 1.0, -0.5) + 0.5).abs() < 1e-6);
        assert!((blend_bearings(1.0, 1.0, -0.5) - 1.0).abs() < 1e-6);
        assert!((blend_bearings(0.25, 0.8, 0.0) - 0.2).abs() < 1e-6);
    }

    #[test]
    fn labels_stay_within_pi() {
        let mut state = 7u64;
        let mut next = || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        for _ in 0..10_000 {
            let (a, k, w) = (next(), (next() - 0.5) * 20.0, (next() - 0.5) * 20.0);
            let b = blend_bearings(a, k, w);
            assert!((-PI..=PI).contains(&b), "label {b} from alpha {a} key {k} wp {w}");
        }
    }
}
