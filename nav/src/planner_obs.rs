//! The local planner's observation o_lp (paper eq. 4) and the dead-reckoning
//! goal integrator, written once for every process that runs the planner:
//! the evaluator, the demo-collecting actor and the deploy runtime. Nothing
//! here needs libtorch or MuJoCo.
//!
//! o_lp = [eta, nu, rho_f, rho_l, rho_r, xi] in exactly the term order of
//! the simulator's `lpnav_sim::obs::planner(variant)` layout (the evaluator's
//! tests compare the fingerprints):
//!
//! | term | size | content |
//! |---|---|---|
//! | `yaw` | 2 | eta = (cos psi, sin psi) |
//! | `nu_joint_vel` (DR) / `nu_body_vel` (Odom) | 4 / 3 | hip-pitch and knee velocities / (vx, vy, yaw rate) |
//! | `rays_front`, `rays_left`, `rays_right` | 3 x 64 | held normalised ToF frames |
//! | `goal` | 4 | xi = (d_x/10, d_y/10, cos beta, sin beta), body frame |
//!
//! ```
//! use lpnav_nav::planner_obs::{GoalIntegrator, ObsVariant, PlannerObsBuilder};
//!
//! let builder = PlannerObsBuilder::new(ObsVariant::DeadReckoning);
//! let mut dr = GoalIntegrator::new();
//! dr.reset([8.0, 0.0], 0.0); // the true body-frame goal offset at episode start
//! dr.step(1.0, 0.0, 1.0); // walked 1 m straight ahead (estimated v_x = 1 m/s for 1 s)
//! let mut obs = vec![0.0; builder.dim()];
//! builder.write(0.0, &[0.0; 4], &[1.0; 192], dr.goal_body(), &mut obs).unwrap();
//! assert_eq!(&obs[obs.len() - 4..], &[0.7, 0.0, 1.0, 0.0]);
//! ```
use crate::angles::{rotate_body_to_world, rotate_world_to_body, wrap_pi};
use crate::error::InputError;
use lpnav_proto::messages::{RAY_GROUPS, RAY_ZONES};
use serde::{Deserialize, Serialize};

/// eta = (cos psi, sin psi).
pub const YAW_DIM: usize = 2;
/// The DR planner's nu: left hip pitch, left knee, right hip pitch, right knee velocities.
pub const DR_NU_DIM: usize = 4;
/// The odometry planner's nu: body-frame (vx, vy, yaw rate).
pub const ODOM_NU_DIM: usize = 3;
/// Three 8 x 8 ToF groups.
pub const RAYS_DIM: usize = RAY_GROUPS * RAY_ZONES;
/// xi = (d_x/10, d_y/10, cos beta, sin beta).
pub const GOAL_DIM: usize = 4;
/// The goal offset is divided by this in xi, m (paper eq. 4: "divided by 10").
pub const GOAL_SCALE_M: f32 = 10.0;

/// Which velocity signal the planner sees (mirrors the sim's and the
/// model's `PlannerVariant`, which this crate cannot depend on).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObsVariant {
    /// Joint velocities in; the goal offset integrated from predicted v_x.
    DeadReckoning,
    /// Measured body velocity in; the goal offset from odometry.
    Odometry,
}

impl ObsVariant {
    pub const ALL: [ObsVariant; 2] = [ObsVariant::DeadReckoning, ObsVariant::Odometry];

    /// Width of nu.
    pub fn nu_dim(self) -> usize {
        match self {
            ObsVariant::DeadReckoning => DR_NU_DIM,
            ObsVariant::Odometry => ODOM_NU_DIM,
        }
    }

    /// Width of o_lp.
    pub fn obs_dim(self) -> usize {
        YAW_DIM + self.nu_dim() + RAYS_DIM + GOAL_DIM
    }

    /// Label width of a demo: (dpsi*, v_x) for DR, dpsi* for odometry.
    pub fn label_dim(self) -> usize {
        match self {
            ObsVariant::DeadReckoning => 2,
            ObsVariant::Odometry => 1,
        }
    }

    /// The layout's name, as the simulator spells it.
    pub fn layout_name(self) -> &'static str {
        match self {
            ObsVariant::DeadReckoning => "planner_dr",
            ObsVariant::Odometry => "planner_odom",
        }
    }

    /// `(term name, size)` in write order, as the simulator's layout names them.
    pub fn terms(self) -> [(&'static str, usize); 6] {
        let nu = match self {
            ObsVariant::DeadReckoning => ("nu_joint_vel", DR_NU_DIM),
            ObsVariant::Odometry => ("nu_body_vel", ODOM_NU_DIM),
        };
        [
            ("yaw", YAW_DIM),
            nu,
            ("rays_front", RAY_ZONES),
            ("rays_left", RAY_ZONES),
            ("rays_right", RAY_ZONES),
            ("goal", GOAL_DIM),
        ]
    }

    /// `name:v1:term=size,...`, the same string as the simulator's
    /// `ObsLayout::fingerprint` (weights carry it; runtimes compare it).
    pub fn fingerprint(self) -> String {
        let body: Vec<String> = self.terms().iter().map(|(n, s)| format!("{n}={s}")).collect();
        format!("{}:v1:{}", self.layout_name(), body.join(","))
    }
}

/// xi for a body-frame goal offset: (d_x/10, d_y/10, cos beta, sin beta)
/// with beta = atan2(d_y, d_x). At zero offset the bearing reads straight
/// ahead (atan2(0, 0) = 0) rather than NaN.
pub fn goal_features(goal_body: [f32; 2]) -> [f32; GOAL_DIM] {
    let beta = goal_body[1].atan2(goal_body[0]);
    let (s, c) = beta.sin_cos();
    [goal_body[0] / GOAL_SCALE_M, goal_body[1] / GOAL_SCALE_M, c, s]
}

/// Writes o_lp rows for one planner variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlannerObsBuilder {
    variant: ObsVariant,
}

impl PlannerObsBuilder {
    pub fn new(variant: ObsVariant) -> Self {
        Self { variant }
    }

    pub fn variant(&self) -> ObsVariant {
        self.variant
    }

    /// Width of one row.
    pub fn dim(&self) -> usize {
        self.variant.obs_dim()
    }

    /// Fills `out` (exactly [`dim`](Self::dim) values) from the IMU yaw,
    /// nu (4 joint velocities for DR, (vx, vy, yaw rate) for odometry), the
    /// held 3 x 64 normalised rays (front, left, right) and the body-frame
    /// goal offset. Lengths are checked; values are written as given, so a
    /// NaN upstream stays visible to the caller's checks.
    pub fn write(
        &self,
        yaw: f32,
        nu: &[f32],
        rays: &[f32],
        goal_body: [f32; 2],
        out: &mut [f32],
    ) -> Result<(), InputError> {
        let nu_dim = self.variant.nu_dim();
        if nu.len() != nu_dim {
            return Err(InputError::LengthMismatch { field: "nu", against: "planner variant", expected: nu_dim, found: nu.len() });
        }
        if rays.len() != RAYS_DIM {
            return Err(InputError::LengthMismatch { field: "rays", against: "3 x 64 ToF zones", expected: RAYS_DIM, found: rays.len() });
        }
        if out.len() != self.dim() {
            return Err(InputError::LengthMismatch { field: "out", against: "o_lp width", expected: self.dim(), found: out.len() });
        }
        let (s, c) = yaw.sin_cos();
        out[0] = c;
        out[1] = s;
        let mut at = YAW_DIM;
        out[at..at + nu_dim].copy_from_slice(nu);
        at += nu_dim;
        out[at..at + RAYS_DIM].copy_from_slice(rays);
        at += RAYS_DIM;
        out[at..at + GOAL_DIM].copy_from_slice(&goal_features(goal_body));
        Ok(())
    }
}

/// Dead reckoning of the key-goal offset (the DR planner's xi).
///
/// The offset is kept in a yaw-aligned frame (world axes, origin at the
/// body): it starts from the true body-frame offset at episode start (the
/// operator's goal command) and is then moved by the estimated displacement
/// `R(psi) [v_x, 0] dt`, with psi from the IMU and v_x from an estimate (the
/// planner's velocity head at run time; the measured velocity when labelling
/// demos). Keeping it in world axes means yaw is never integrated, only read,
/// so the drift comes from the forward-speed estimate and the unobserved
/// sideways motion alone. No position is needed, which is the point of DR.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GoalIntegrator {
    /// Goal minus body position, world-aligned axes, m.
    offset: [f32; 2],
    /// IMU yaw at the last update, rad.
    yaw: f32,
}

impl GoalIntegrator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Episode start: the true body-frame goal offset and the IMU yaw now.
    pub fn reset(&mut self, goal_body: [f32; 2], yaw: f32) {
        self.offset = rotate_body_to_world(yaw, goal_body);
        self.yaw = yaw;
    }

    /// One step of `dt` seconds that ended at IMU yaw `yaw`, walked at
    /// estimated forward speed `vx`. The heading during the step is taken as
    /// the midpoint of the old and new yaw along the short arc (exact for a
    /// constant turn rate). Non-finite inputs leave the estimate unchanged:
    /// one bad velocity prediction must not poison the rest of the episode.
    pub fn step(&mut self, vx: f32, yaw: f32, dt: f32) {
        if !(vx.is_finite() && yaw.is_finite() && dt.is_finite() && dt > 0.0) {
            if yaw.is_finite() {
                self.yaw = yaw;
            }
            return;
        }
        let mid = self.yaw + 0.5 * wrap_pi(yaw - self.yaw);
        let d = rotate_body_to_world(mid, [vx * dt, 0.0]);
        self.offset = [self.offset[0] - d[0], self.offset[1] - d[1]];
        self.yaw = yaw;
    }

    /// The estimated goal offset in the current body frame, m.
    pub fn goal_body(&self) -> [f32; 2] {
        rotate_world_to_body(self.yaw, self.offset)
    }

    /// The estimated goal offset in yaw-aligned (world) axes, m.
    pub fn goal_offset_world(&self) -> [f32; 2] {
        self.offset
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::FRAC_PI_2;

    #[test]
    fn dims_and_fingerprints() {
        assert_eq!(ObsVariant::DeadReckoning.obs_dim(), 202);
        assert_eq!(ObsVariant::Odometry.obs_dim(), 201);
        assert_eq!(
            ObsVariant::Odometry.fingerprint(),
            "planner_odom:v1:yaw=2,nu_body_vel=3,rays_front=64,rays_left=64,rays_right=64,goal=4"
        );
        let sum: usize = ObsVariant::DeadReckoning.terms().iter().map(|t| t.1).sum();
        assert_eq!(sum, ObsVariant::DeadReckoning.obs_dim());
    }

    #[test]
    fn rows_follow_the_term_order() {
        let b = PlannerObsBuilder::new(ObsVariant::Odometry);
        let mut rays = [0.0f32; RAYS_DIM];
        for (i, r) in rays.iter_mut().enumerate() {
            *r = i as f32 / 1000.0;
        }
        let mut out = vec![f32::NAN; b.dim()];
        b.write(FRAC_PI_2, &[0.5, -0.1, 0.2], &rays, [0.0, -3.0], &mut out).unwrap();
        assert!((out[0]).abs() < 1e-6 && (out[1] - 1.0).abs() < 1e-6, "eta");
        assert_eq!(&out[2..5], &[0.5, -0.1, 0.2]);
        assert_eq!(&out[5..5 + RAYS_DIM], &rays[..]);
        let xi = &out[5 + RAYS_DIM..];
        assert!((xi[0]).abs() < 1e-6 && (xi[1] + 0.3).abs() < 1e-6);
        assert!((xi[2]).abs() < 1e-6 && (xi[3] + 1.0).abs() < 1e-6, "goal to the right: beta = -pi/2");
        assert_eq!(goal_features([0.0, 0.0]), [0.0, 0.0, 1.0, 0.0]);
    }

    #[test]
    fn wrong_lengths_are_named() {
        let b = PlannerObsBuilder::new(ObsVariant::DeadReckoning);
        let mut out = vec![0.0; b.dim()];
        let e = b.write(0.0, &[0.0; 3], &[1.0; RAYS_DIM], [1.0, 0.0], &mut out).unwrap_err();
        assert!(e.to_string().contains("`nu` has 3 entries, expected 4"), "{e}");
        let e = b.write(0.0, &[0.0; 4], &[1.0; 64], [1.0, 0.0], &mut out).unwrap_err();
        assert!(e.to_string().contains("rays"), "{e}");
        let e = b.write(0.0, &[0.0; 4], &[1.0; RAYS_DIM], [1.0, 0.0], &mut out[1..]).unwrap_err();
        assert!(e.to_string().contains("out"), "{e}");
    }

    fn close(a: [f32; 2], b: [f32; 2], tol: f32) -> bool {
        (a[0] - b[0]).abs() < tol && (a[1] - b[1]).abs() < tol
    }

    /// Hand-computed track: start at world yaw 0.3 (so body and world axes
    /// differ) with the goal 5 m ahead and 2 m to the left; walk 2 m
    /// straight, turn a quarter to the left on the spot, walk 2 m straight.
    #[test]
    fn dead_reckoning_follows_a_hand_computed_track() {
        let dt = 0.02;
        let psi0 = 0.3f32;
        let mut g = GoalIntegrator::new();
        g.reset([5.0, 2.0], psi0);
        assert!(close(g.goal_body(), [5.0, 2.0], 1e-6));
        // 2 m straight at 1 m/s: 100 steps.
        for _ in 0..100 {
            g.step(1.0, psi0, dt);
        }
        // Body frame unchanged in orientation: goal now 3 m ahead, 2 m left.
        assert!(close(g.goal_body(), [3.0, 2.0], 1e-4), "{:?}", g.goal_body());
        // Quarter turn left in place over 1 s (v_x = 0).
        for k in 1..=50 {
            g.step(0.0, psi0 + FRAC_PI_2 * k as f32 / 50.0, dt);
        }
        // Facing the old body-left: the goal (3 ahead, 2 left of the old
        // heading) is now 2 ahead and 3 to the right.
        assert!(close(g.goal_body(), [2.0, -3.0], 1e-4), "{:?}", g.goal_body());
        // 2 m forward (2 m/s for 1 s): level with the goal, 3 m to its left.
        for _ in 0..50 {
            g.step(2.0, psi0 + FRAC_PI_2, dt);
        }
        assert!(close(g.goal_body(), [0.0, -3.0], 1e-3), "{:?}", g.goal_body());
        // Walking while turning: a quarter circle of radius r = v / w moves
        // the body by (r, r) in the frame at the turn's start (forward, left).
        let mut g = GoalIntegrator::new();
        g.reset([0.0, 0.0], 0.0);
        let (v, w) = (1.0f32, FRAC_PI_2); // r = 2/pi m, 1 s
        for k in 1..=50 {
            g.step(v, w * k as f32 * dt, dt);
        }
        let r = v / w;
        // Goal offset world = -(r, r); body frame at yaw pi/2: (-r, r).
        assert!(close(g.goal_offset_world(), [-r, -r], 1e-3), "{:?}", g.goal_offset_world());
        assert!(close(g.goal_body(), [-r, r], 1e-3), "{:?}", g.goal_body());
    }

    #[test]
    fn dead_reckoning_survives_bad_inputs_and_wraps_yaw() {
        let mut g = GoalIntegrator::new();
        g.reset([4.0, 0.0], 3.1);
        g.step(f32::NAN, 3.1, 0.02);
        g.step(1.0, 3.1, f32::NAN);
        assert!(close(g.goal_body(), [4.0, 0.0], 1e-5));
        // Crossing +-pi: the midpoint must take the short arc (heading ~pi),
        // not the long one (heading ~0), so the goal comes 1 m closer.
        g.step(1.0, -3.1, 1.0);
        let d = g.goal_body();
        assert!((d[0].hypot(d[1]) - 3.0).abs() < 0.01, "{d:?}");
    }
}
