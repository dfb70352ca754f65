//! The proxy body: a planar stand-in for the G1 with its footprint, driven
//! through the same `(dpsi, v*)` command with first-order speed and yaw-rate
//! tracking, seeing the same three ToF groups (analytic box raycasts from the
//! default mounts, 12 Hz hold) and passing the same [`SafetyFilter`]. It runs
//! the `LayoutSpec` scenes without a physics engine, for fast planner and
//! teacher experiments and for tests of the navigation stack.
//!
//! The proxy has no joints, but the dead-reckoning planner's `nu` is the
//! hip-pitch and knee velocities of both legs (sim `DR_JOINTS`), from which
//! it must infer how fast it walks. A [`GaitOscillator`] therefore
//! synthesises those four velocities from the body's forward speed (see
//! its docs), so the DR planner trains and runs on the proxy with the same
//! information it has on the robot.
use crate::angles::{rotate_body_to_world, wrap_pi};
use crate::error::{check, ConfigError};
use crate::raygrid::{standard_normal, RayFrame, RayGeometry, RaySensor, SensorConfig};
use nalgebra::{Rotation3, Vector3};
use crate::safety::{SafetyFilter, SafetyFilterConfig};
use crate::{seeded_rng, NavConfig, NavRng};
use lpnav_proto::layout::{LayoutSpec, Pose2};
use lpnav_proto::messages::{Command, FilterState};
use serde::{Deserialize, Serialize};

/// Body size, tracking dynamics and contact thresholds of the proxy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProxyBodyConfig {
    /// Footprint circle radius, m. 0.3: encloses the G1's shoulders and the
    /// arm and foot swing at speed (the robot is ~0.45 m wide).
    pub footprint_radius_m: f32,
    /// Height of the base (pelvis) above the ground, m, where the sensor
    /// mounts are referenced. 0.78 m: the G1's standing pelvis height.
    pub base_height_m: f32,
    /// Time constant of the body-velocity response to a speed command, s.
    /// 0.4: a trained G1 backbone settles on a speed step in about a second.
    pub speed_time_constant_s: f32,
    /// Time constant of the yaw-rate response, s. 0.2: turning needs no
    /// momentum build-up and follows the command within a few steps.
    pub yaw_rate_time_constant_s: f32,
    /// Largest change of the planar body velocity, m/s^2. 2.0: a humanoid
    /// brakes at roughly 0.2 g; also the deceleration the safety filter's
    /// stopping time assumes.
    pub max_accel_mps2: f32,
    /// Forward speed limit, m/s (the curriculum's final 3.0 m/s).
    pub max_speed_mps: f32,
    /// Sideways speed limit, m/s. 0.5: the backbone tracks v* along the
    /// goal direction, but a biped sidesteps slowly.
    pub max_lateral_speed_mps: f32,
    /// Yaw-rate limit, rad/s (the reward's omega_max).
    pub max_yaw_rate_rps: f32,
    /// Yaw-rate target per rad of heading error, 1/s (the reward's k_psi):
    /// the backbone was trained to turn at clip(k_psi dpsi, +-omega_max).
    pub heading_gain_per_s: f32,
    /// Heading errors from this size on are turned in place (no planar
    /// velocity), rad; the reward's in-place-turn threshold.
    pub in_place_turn_min_dpsi_rad: f32,
    /// Contact brush when the footprint is closer than this to an obstacle,
    /// m. 0.02: the circle already envelops the swinging limbs, so touching
    /// it is a limb grazing the obstacle (MuJoCo's contact margin is similar).
    pub brush_margin_m: f32,
    /// Hard collision when the footprint overlaps an obstacle by more than
    /// this, m. 0.10: the circle overestimates the torso by about that much,
    /// so a deeper overlap is the torso itself hitting.
    pub hard_penetration_m: f32,
    /// Seed of the proxy's own RNG (sensor noise only).
    pub seed: u64,
}

impl Default for ProxyBodyConfig {
    fn default() -> Self {
        Self {
            footprint_radius_m: 0.3,
            base_height_m: 0.78,
            speed_time_constant_s: 0.4,
            yaw_rate_time_constant_s: 0.2,
            max_accel_mps2: 2.0,
            max_speed_mps: 3.0,
            max_lateral_speed_mps: 0.5,
            max_yaw_rate_rps: 1.5,
            heading_gain_per_s: 1.5,
            in_place_turn_min_dpsi_rad: 1.0,
            brush_margin_m: 0.02,
            hard_penetration_m: 0.10,
            seed: 0,
        }
    }
}

impl ProxyBodyConfig {
    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let f = |name: &str| format!("{prefix}.{name}");
        check::positive(&f("footprint_radius_m"), self.footprint_radius_m)?;
        check::non_negative(&f("base_height_m"), self.base_height_m)?;
        check::positive(&f("speed_time_constant_s"), self.speed_time_constant_s)?;
        check::positive(&f("yaw_rate_time_constant_s"), self.yaw_rate_time_constant_s)?;
        check::positive(&f("max_accel_mps2"), self.max_accel_mps2)?;
        check::non_negative(&f("max_speed_mps"), self.max_speed_mps)?;
        check::non_negative(&f("max_lateral_speed_mps"), self.max_lateral_speed_mps)?;
        check::non_negative(&f("max_yaw_rate_rps"), self.max_yaw_rate_rps)?;
        check::non_negative(&f("heading_gain_per_s"), self.heading_gain_per_s)?;
        check::non_negative(&f("in_place_turn_min_dpsi_rad"), self.in_place_turn_min_dpsi_rad)?;
        check::non_negative(&f("brush_margin_m"), self.brush_margin_m)?;
        check::non_negative(&f("hard_penetration_m"), self.hard_penetration_m)
    }
}

/// What one proxy step produced.
#[derive(Debug, Clone, PartialEq)]
pub struct ProxyStep {
    /// Pose after the step.
    pub pose: Pose2,
    /// Planar body-frame velocity after the step [vx, vy], m/s.
    pub v_body: [f32; 2],
    /// Yaw rate after the step, rad/s.
    pub yaw_rate: f32,
    /// The normalised rays the body's sensors read, ground returns included
    /// (held at 12 Hz; taken at the start of the step).
    pub rays: RayFrame,
    /// `rays` without the ground returns: what the filter (and the route
    /// gate) read.
    pub obstacle_rays: RayFrame,
    /// Whether `rays` is a new sensor reading.
    pub fresh_rays: bool,
    /// The command after the safety filter: what the body tracked.
    pub filtered: Command,
    /// The safety filter's state this step.
    pub filter: FilterState,
    /// Distance from the footprint to the nearest obstacle after the step,
    /// m (negative = overlap).
    pub clearance_m: f32,
    /// Footprint within the brush margin, below hard-collision depth.
    pub contact_brush: bool,
    /// Footprint overlap deeper than the hard-collision depth.
    pub hard_collision: bool,
    /// Synthetic joint velocities of the DR planner's joints, rad/s, in the
    /// sim's `DR_JOINTS` order (left hip pitch, left knee, right hip pitch,
    /// right knee), from the [`GaitOscillator`] at the step's forward speed.
    pub joint_vel: [f32; GAIT_JOINTS],
}

/// The planar proxy of the G1.
#[derive(Debug, Clone)]
pub struct ProxyBody {
    cfg: ProxyBodyConfig,
    geometry: RayGeometry,
    sensor: RaySensor,
    filter: SafetyFilter,
    rng: NavRng,
    pose: Pose2,
    v_body: [f32; 2],
    yaw_rate: f32,
    gait: GaitOscillator,
}

impl ProxyBody {
    /// A proxy using the config's proxy, sensor and safety sections: the
    /// same sensors and filter the simulated robot uses.
    pub fn new(cfg: &NavConfig) -> Result<Self, ConfigError> {
        Self::from_parts(cfg.proxy.clone(), &cfg.sensors, cfg.safety.clone())
    }

    pub fn from_parts(
        proxy: ProxyBodyConfig,
        sensors: &SensorConfig,
        safety: SafetyFilterConfig,
    ) -> Result<Self, ConfigError> {
        proxy.validate("proxy")?;
        let sensor = RaySensor::new(sensors)?;
        let filter = SafetyFilter::new(safety, &sensors.grid)?;
        let gait = GaitOscillator::new(GaitConfig::default(), proxy_seed_for_gait(proxy.seed))?;
        Ok(Self {
            geometry: RayGeometry::new(&sensors.grid, &sensors.mounts),
            sensor,
            filter,
            rng: seeded_rng(proxy.seed),
            cfg: proxy,
            pose: Pose2::default(),
            v_body: [0.0; 2],
            yaw_rate: 0.0,
            gait,
        })
    }

    /// Replaces the gait oscillator's parameters (validated; the phase
    /// restarts). The default is [`GaitConfig::default`]; the gait is kept
    /// out of [`ProxyBodyConfig`] so `configs/nav.toml` stays the G1's file.
    pub fn set_gait(&mut self, gait: GaitConfig) -> Result<(), ConfigError> {
        self.gait = GaitOscillator::new(gait, proxy_seed_for_gait(self.cfg.seed))?;
        Ok(())
    }

    /// The gait oscillator (phase and parameters).
    pub fn gait(&self) -> &GaitOscillator {
        &self.gait
    }

    /// Switches the command-side safety filter on or off without rebuilding
    /// the body (the "no safety filter" ablation reuses the same bodies).
    pub fn set_safety_filter(&mut self, enabled: bool) -> Result<(), ConfigError> {
        if self.filter.config().enabled != enabled {
            let cfg = SafetyFilterConfig { enabled, ..self.filter.config().clone() };
            self.filter = SafetyFilter::new(cfg, self.sensor.grid())?;
        }
        Ok(())
    }

    /// Whether the safety filter limits commands.
    pub fn safety_filter(&self) -> bool {
        self.filter.config().enabled
    }

    pub fn config(&self) -> &ProxyBodyConfig {
        &self.cfg
    }

    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// Restarts the noise RNGs (for per-episode reproducibility).
    pub fn reseed(&mut self, seed: u64) {
        self.rng = seeded_rng(seed);
        self.gait.reseed(proxy_seed_for_gait(seed));
    }

    /// Places the body at rest at `pose`; the next step takes a fresh reading.
    pub fn reset(&mut self, pose: Pose2) {
        self.pose = Pose2 { yaw: wrap_pi(pose.yaw), ..pose };
        self.v_body = [0.0; 2];
        self.yaw_rate = 0.0;
        self.sensor.reset();
        self.gait.reset();
    }

    /// The planar velocity and yaw rate the body tracks for a filtered command.
    fn targets(&self, cmd: Command) -> ([f32; 2], f32) {
        let c = &self.cfg;
        let yaw_rate = (c.heading_gain_per_s * cmd.dpsi).clamp(-c.max_yaw_rate_rps, c.max_yaw_rate_rps);
        if cmd.dpsi.abs() >= c.in_place_turn_min_dpsi_rad {
            return ([0.0; 2], yaw_rate);
        }
        let speed = cmd.speed.max(0.0);
        let (s, co) = cmd.dpsi.sin_cos();
        let vx = (speed * co).clamp(0.0, c.max_speed_mps);
        let vy = (speed * s).clamp(-c.max_lateral_speed_mps, c.max_lateral_speed_mps);
        ([vx, vy], yaw_rate)
    }

    /// Advances by `dt` seconds under `cmd` in `layout`: sense (12 Hz hold),
    /// filter, track, integrate, check contacts.
    pub fn step(&mut self, cmd: Command, layout: &LayoutSpec, dt: f32) -> ProxyStep {
        let dt = if dt.is_finite() { dt.max(0.0) } else { 0.0 };
        let base = Vector3::new(self.pose.x, self.pose.y, self.cfg.base_height_m);
        let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), self.pose.yaw);
        let range = self.sensor.grid().range_m;
        let geometry = &self.geometry;
        let floor = self.sensor.floor_returns();
        let (rays, fresh_rays) = self.sensor.observe_posed(dt, &mut self.rng, base.z, &rot, |out| {
            geometry.cast_frame(base, &rot, &layout.obstacles, range, floor, out);
        });
        let rays = *rays;
        let obstacle_rays = *self.sensor.held_obstacles();
        let (filtered, filter) = self.filter.filter(cmd, &obstacle_rays);

        let (v_target, w_target) = self.targets(filtered);
        let c = &self.cfg;
        let blend = 1.0 - (-dt / c.speed_time_constant_s).exp();
        let mut dv = [(v_target[0] - self.v_body[0]) * blend, (v_target[1] - self.v_body[1]) * blend];
        let dv_norm = dv[0].hypot(dv[1]);
        let dv_max = c.max_accel_mps2 * dt;
        if dv_norm > dv_max {
            dv = [dv[0] * dv_max / dv_norm, dv[1] * dv_max / dv_norm];
        }
        self.v_body = [self.v_body[0] + dv[0], self.v_body[1] + dv[1]];
        let blend_w = 1.0 - (-dt / c.yaw_rate_time_constant_s).exp();
        self.yaw_rate =
            (self.yaw_rate + (w_target - self.yaw_rate) * blend_w).clamp(-c.max_yaw_rate_rps, c.max_yaw_rate_rps);

        // Midpoint heading: exact for constant rates to second order.
        let mid_yaw = self.pose.yaw + 0.5 * self.yaw_rate * dt;
        let v_world = rotate_body_to_world(mid_yaw, self.v_body);
        self.pose = Pose2 {
            x: self.pose.x + v_world[0] * dt,
            y: self.pose.y + v_world[1] * dt,
            yaw: wrap_pi(self.pose.yaw + self.yaw_rate * dt),
        };

        let clearance_m = layout.clearance([self.pose.x, self.pose.y]) - c.footprint_radius_m;
        let hard_collision = clearance_m < -c.hard_penetration_m;
        let contact_brush = !hard_collision && clearance_m < c.brush_margin_m;
        let joint_vel = self.gait.step(self.v_body[0], dt);
        ProxyStep {
            pose: self.pose,
            v_body: self.v_body,
            yaw_rate: self.yaw_rate,
            rays,
            obstacle_rays,
            fresh_rays,
            filtered,
            filter,
            clearance_m,
            contact_brush,
            hard_collision,
            joint_vel,
        }
    }
}

/// Joints the [`GaitOscillator`] drives (the sim's `DR_JOINTS`).
pub const GAIT_JOINTS: usize = 4;

/// The gait's own RNG stream: separate from the ray noise so that turning
/// gait noise on or off leaves the sensor readings of a seed unchanged.
fn proxy_seed_for_gait(seed: u64) -> u64 {
    seed ^ 0x6a17_0000_0000_0001
}

/// Parameters of the synthetic gait. Defaults approximate a G1 walking gait
/// (stride cadence and joint swing rise with speed, as in human and humanoid
/// walking); the exact numbers matter less than the monotone speed
/// dependence the DR planner has to read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GaitConfig {
    /// Stride frequency when standing, Hz. 1.0: a trained backbone keeps
    /// stepping in place at zero speed (turning, waiting), a little slower
    /// than its 0.8 s walking clock.
    pub stride_hz_at_rest: f32,
    /// Increase of the stride frequency per m/s of forward speed, Hz s/m.
    /// 0.5: about 1.5 Hz at 1 m/s, 2.5 Hz at 3 m/s (cadence grows with speed).
    pub stride_hz_per_mps: f32,
    /// Hip-pitch swing amplitude when stepping in place, rad. 0.05: the legs
    /// lift but barely swing.
    pub hip_amplitude_at_rest_rad: f32,
    /// Increase of the hip-pitch amplitude per m/s, rad s/m. 0.3: about
    /// +-20 deg of hip swing at 1 m/s, in line with human walking.
    pub hip_amplitude_per_mps: f32,
    /// Knee amplitude as a multiple of the hip amplitude. 1.3: the knee flexes
    /// more than the hip swings during swing phase.
    pub knee_to_hip_ratio: f32,
    /// Knee phase lag behind the hip, rad. pi/2: the knee flexes while the
    /// hip swings through, so (hip, knee / ratio) of one leg trace a circle
    /// and the swing speed is readable from a single sample.
    pub knee_phase_lag_rad: f32,
    /// Forward speed the oscillator tracks is clipped to this, m/s (the
    /// curriculum's final 3 m/s): beyond it the gait would be extrapolated.
    pub max_speed_mps: f32,
    /// Gaussian noise on every joint velocity, rad/s. 0.1: encoder
    /// differentiation noise and gait irregularity, ~2 % of the swing at
    /// 1 m/s. 0 makes the signal deterministic.
    pub noise_std_rps: f32,
}

impl Default for GaitConfig {
    fn default() -> Self {
        Self {
            stride_hz_at_rest: 1.0,
            stride_hz_per_mps: 0.5,
            hip_amplitude_at_rest_rad: 0.05,
            hip_amplitude_per_mps: 0.3,
            knee_to_hip_ratio: 1.3,
            knee_phase_lag_rad: std::f32::consts::FRAC_PI_2,
            max_speed_mps: 3.0,
            noise_std_rps: 0.1,
        }
    }
}

impl GaitConfig {
    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let f = |name: &str| format!("{prefix}.{name}");
        check::positive(&f("stride_hz_at_rest"), self.stride_hz_at_rest)?;
        check::non_negative(&f("stride_hz_per_mps"), self.stride_hz_per_mps)?;
        check::non_negative(&f("hip_amplitude_at_rest_rad"), self.hip_amplitude_at_rest_rad)?;
        check::non_negative(&f("hip_amplitude_per_mps"), self.hip_amplitude_per_mps)?;
        check::non_negative(&f("knee_to_hip_ratio"), self.knee_to_hip_ratio)?;
        check::finite(&f("knee_phase_lag_rad"), self.knee_phase_lag_rad)?;
        check::non_negative(&f("max_speed_mps"), self.max_speed_mps)?;
        check::non_negative(&f("noise_std_rps"), self.noise_std_rps)
    }
}

/// A synthetic walking gait for the joint-free proxy: the velocities of
/// left/right hip pitch and knee as phase oscillators whose stride frequency
/// and amplitude rise with forward speed, left and right in anti-phase.
///
/// Why: on the robot, dead reckoning works because the stride rhythm of the
/// legs encodes walking speed; the DR planner sees only those joint
/// velocities (no body velocity) and its velocity head learns to read speed
/// from them. The proxy integrates planar velocity directly, so without this
/// signal the DR variant would be blind to its own speed and could not be
/// trained or compared on the proxy at all. With joint angle
/// `q = A(v) sin(phi)` and `phi' = 2 pi f(v)`, the velocity is
/// `q' = 2 pi f(v) A(v) cos(phi)`: its amplitude grows with speed through
/// both factors, as on the robot.
#[derive(Debug, Clone)]
pub struct GaitOscillator {
    cfg: GaitConfig,
    /// Stride phase of the left leg, rad in [0, 2 pi); the right leg is pi behind.
    phase: f32,
    rng: NavRng,
}

impl GaitOscillator {
    pub fn new(cfg: GaitConfig, seed: u64) -> Result<Self, ConfigError> {
        cfg.validate("gait")?;
        Ok(Self { cfg, phase: 0.0, rng: seeded_rng(seed) })
    }

    pub fn config(&self) -> &GaitConfig {
        &self.cfg
    }

    /// Left-leg stride phase, rad.
    pub fn phase(&self) -> f32 {
        self.phase
    }

    /// Back to phase zero (a new episode, legs together).
    pub fn reset(&mut self) {
        self.phase = 0.0;
    }

    pub fn reseed(&mut self, seed: u64) {
        self.rng = seeded_rng(seed);
    }

    /// Stride frequency at forward speed `vx`, Hz. Backward or sideways
    /// motion steps like standing: only the forward component is walked.
    pub fn stride_hz(&self, vx: f32) -> f32 {
        self.cfg.stride_hz_at_rest + self.cfg.stride_hz_per_mps * self.speed(vx)
    }

    /// Hip-pitch amplitude at forward speed `vx`, rad.
    pub fn hip_amplitude(&self, vx: f32) -> f32 {
        self.cfg.hip_amplitude_at_rest_rad + self.cfg.hip_amplitude_per_mps * self.speed(vx)
    }

    /// Peak hip-pitch velocity at forward speed `vx`, rad/s.
    pub fn hip_velocity_amplitude(&self, vx: f32) -> f32 {
        std::f32::consts::TAU * self.stride_hz(vx) * self.hip_amplitude(vx)
    }

    fn speed(&self, vx: f32) -> f32 {
        if vx.is_finite() {
            vx.clamp(0.0, self.cfg.max_speed_mps)
        } else {
            0.0
        }
    }

    /// Advances the phase by `dt` at forward speed `vx` and returns the four
    /// joint velocities (left hip, left knee, right hip, right knee), rad/s.
    pub fn step(&mut self, vx: f32, dt: f32) -> [f32; GAIT_JOINTS] {
        let omega = std::f32::consts::TAU * self.stride_hz(vx);
        let dt = if dt.is_finite() { dt.max(0.0) } else { 0.0 };
        self.phase = (self.phase + omega * dt).rem_euclid(std::f32::consts::TAU);
        let hip = omega * self.hip_amplitude(vx);
        let knee = hip * self.cfg.knee_to_hip_ratio;
        let lag = self.cfg.knee_phase_lag_rad;
        let right = self.phase + std::f32::consts::PI;
        let mut out = [
            hip * self.phase.cos(),
            knee * (self.phase - lag).cos(),
            hip * right.cos(),
            knee * (right - lag).cos(),
        ];
        if self.cfg.noise_std_rps > 0.0 {
            for v in &mut out {
                *v += self.cfg.noise_std_rps * standard_normal(&mut self.rng);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::angles::{body_bearing, distance};
    use lpnav_proto::layout::{BoxObstacle, LayoutFamily};

    fn scene(obstacles: Vec<BoxObstacle>, goal: [f32; 2]) -> LayoutSpec {
        LayoutSpec {
            family: LayoutFamily::OpenWall,
            seed: 0,
            bounds: [-2.0, -6.0, 12.0, 6.0],
            obstacles,
            spawn: Pose2::default(),
            goal,
        }
    }

    #[test]
    fn reaches_a_goal_in_the_open_field() {
        let layout = scene(vec![], [8.0, 3.0]);
        let mut body = ProxyBody::new(&NavConfig::default()).unwrap();
        // Start facing away from the goal: needs an in-place turn first.
        body.reset(Pose2 { x: 0.0, y: 0.0, yaw: -2.5 });
        let mut reached_at = None;
        for k in 0..1000 {
            let pose = body.pose();
            let cmd = Command { dpsi: body_bearing(pose, layout.goal), speed: 1.0 };
            let s = body.step(cmd, &layout, 0.02);
            assert!(!s.contact_brush && !s.hard_collision);
            assert!(!s.filter.braking, "nothing to brake for");
            assert!(s.v_body[0] <= 1.0 + 1e-4);
            if distance([s.pose.x, s.pose.y], layout.goal) < 0.3 {
                reached_at = Some(k as f32 * 0.02);
                break;
            }
        }
        // 8.5 m at 1 m/s plus a ~2.5 rad turn and the speed lag.
        let t = reached_at.expect("goal not reached in 20 s");
        assert!((8.5..13.0).contains(&t), "arrived after {t} s");
    }

    fn wall_run(safety: SafetyFilterConfig) -> (Vec<ProxyStep>, LayoutSpec) {
        // Wall face at x = 4.0, 4 m wide, 2 m high.
        let layout = scene(vec![BoxObstacle::aabb([4.1, 0.0], [0.1, 2.0], 2.0)], [8.0, 0.0]);
        let cfg = NavConfig { safety, ..NavConfig::default() };
        let mut body = ProxyBody::new(&cfg).unwrap();
        body.reset(Pose2::default());
        let mut steps = Vec::new();
        for _ in 0..750 {
            let s = body.step(Command { dpsi: 0.0, speed: 1.5 }, &layout, 0.02);
            let stop = s.hard_collision;
            steps.push(s);
            if stop {
                break;
            }
        }
        (steps, layout)
    }

    #[test]
    fn stops_before_a_wall_with_the_safety_filter() {
        let (steps, _) = wall_run(SafetyFilterConfig::default());
        assert_eq!(steps.len(), 750, "no hard collision");
        assert!(steps.iter().all(|s| !s.contact_brush && !s.hard_collision));
        assert!(steps.iter().any(|s| s.filter.braking));
        let last = steps.last().unwrap();
        assert!(last.v_body[0].abs() < 0.05, "stopped: {:?}", last.v_body);
        // Stopped near the 0.40 m margin ahead of the sensor (x + 0.10).
        let sensor_gap = 4.0 - (last.pose.x + 0.10);
        assert!((0.2..0.6).contains(&sensor_gap), "gap {sensor_gap}, pose {:?}", last.pose);
        assert!(last.clearance_m > 0.1, "{}", last.clearance_m);
        // The reported clearance is the held front return.
        assert!((last.filter.front_clearance - sensor_gap).abs() < 0.05);
    }

    #[test]
    fn without_the_filter_it_runs_into_the_wall() {
        let cfg = SafetyFilterConfig { enabled: false, ..Default::default() };
        let (steps, _) = wall_run(cfg);
        assert!(steps.last().unwrap().hard_collision);
        assert!(steps.iter().any(|s| s.contact_brush), "brushes before the crash");
        assert!(steps.iter().all(|s| !s.filter.braking));
    }

    #[test]
    fn rays_see_the_wall_and_are_held_between_readings() {
        let layout = scene(vec![BoxObstacle::aabb([2.1, 0.0], [0.1, 2.0], 2.0)], [8.0, 0.0]);
        let mut body = ProxyBody::new(&NavConfig::default()).unwrap();
        body.reset(Pose2::default());
        let s0 = body.step(Command::default(), &layout, 0.02);
        assert!(s0.fresh_rays);
        // Front centre zones: the wall is 1.9 m ahead of the sensor.
        let centre = s0.rays[27] * 4.0;
        assert!((centre - 1.9 / 0.99).abs() < 0.05, "{centre}");
        // The side cones (+-22.5 deg about +-y) never reach x = 2 within 4 m:
        // their lower rows see only the floor, which the obstacle view drops.
        assert!(s0.obstacle_rays[64..].iter().all(|&r| r == 1.0));
        assert!(s0.rays[64..].iter().any(|&r| r < 1.0), "the side groups' bottom rows meet the floor");
        let s1 = body.step(Command::default(), &layout, 0.02);
        assert!(!s1.fresh_rays);
        assert_eq!(s1.rays, s0.rays);
    }

    /// Largest |velocity| of the left hip over `steps` at constant speed.
    fn peak_hip_velocity(gait: &mut GaitOscillator, vx: f32, steps: usize) -> f32 {
        (0..steps).map(|_| gait.step(vx, 0.02)[0].abs()).fold(0.0, f32::max)
    }

    #[test]
    fn gait_amplitude_grows_with_forward_speed() {
        let cfg = GaitConfig { noise_std_rps: 0.0, ..GaitConfig::default() };
        let mut gait = GaitOscillator::new(cfg, 0).unwrap();
        // 3 s covers at least three strides at every speed.
        let peaks: Vec<f32> = [0.0, 0.5, 1.0, 2.0].iter().map(|&v| peak_hip_velocity(&mut gait, v, 150)).collect();
        for w in peaks.windows(2) {
            assert!(w[1] > 1.5 * w[0], "peaks must rise clearly with speed: {peaks:?}");
        }
        // The peak is the analytic 2 pi f(v) A(v) (sampled at 50 Hz, so within a few %).
        let expect = std::f32::consts::TAU * 1.5 * 0.35;
        assert!((peaks[2] - expect).abs() < 0.05 * expect, "{} vs {expect}", peaks[2]);
        assert!((gait.hip_velocity_amplitude(1.0) - expect).abs() < 1e-5);
        // Stride frequency rises too.
        assert!(gait.stride_hz(1.2) > gait.stride_hz(0.5));
    }

    #[test]
    fn gait_legs_are_in_anti_phase_and_speed_is_readable_from_one_sample() {
        let cfg = GaitConfig { noise_std_rps: 0.0, ..GaitConfig::default() };
        let ratio = cfg.knee_to_hip_ratio;
        let mut gait = GaitOscillator::new(cfg, 0).unwrap();
        for k in 0..200 {
            let v = 0.3 + 0.004 * k as f32;
            let [lh, lk, rh, rk] = gait.step(v, 0.02);
            assert!((lh + rh).abs() < 1e-4 && (lk + rk).abs() < 1e-4, "left/right opposite: {lh} {rh} {lk} {rk}");
            // Quadrature knee: hip^2 + (knee/ratio)^2 is the squared amplitude.
            let amp = (lh * lh + (lk / ratio).powi(2)).sqrt();
            assert!((amp - gait.hip_velocity_amplitude(v)).abs() < 1e-3 * amp, "{amp}");
        }
    }

    #[test]
    fn proxy_steps_carry_the_gait_and_noise_is_seeded() {
        let layout = scene(vec![], [8.0, 0.0]);
        let run = |seed: u64| {
            let mut body = ProxyBody::new(&NavConfig::default()).unwrap();
            body.reset(Pose2::default());
            body.reseed(seed);
            (0..100).map(|_| body.step(Command { dpsi: 0.0, speed: 1.0 }, &layout, 0.02).joint_vel).collect::<Vec<_>>()
        };
        let (a, b, c) = (run(1), run(1), run(2));
        assert_eq!(a, b, "same seed, same gait");
        assert_ne!(a, c, "noise follows the seed");
        // At ~1 m/s the swing is far above the 0.1 rad/s noise.
        assert!(a[60..].iter().any(|j| j[0].abs() > 2.0), "{:?}", &a[60..65]);
        let e = GaitOscillator::new(GaitConfig { stride_hz_at_rest: 0.0, ..Default::default() }, 0).unwrap_err();
        assert!(e.to_string().contains("gait.stride_hz_at_rest"), "{e}");
    }

    #[test]
    fn safety_filter_switches_without_rebuilding() {
        let layout = scene(vec![BoxObstacle::aabb([2.1, 0.0], [0.1, 2.0], 2.0)], [8.0, 0.0]);
        let mut body = ProxyBody::new(&NavConfig::default()).unwrap();
        body.reset(Pose2::default());
        body.set_safety_filter(false).unwrap();
        assert!(!body.safety_filter());
        let crashed = (0..250).any(|_| body.step(Command { dpsi: 0.0, speed: 1.5 }, &layout, 0.02).hard_collision);
        assert!(crashed, "unfiltered: drives into the wall");
        body.set_safety_filter(true).unwrap();
        body.reset(Pose2::default());
        let hit = (0..250).any(|_| body.step(Command { dpsi: 0.0, speed: 1.5 }, &layout, 0.02).contact_brush);
        assert!(!hit, "filtered again: stops short");
    }

    #[test]
    fn negative_time_constant_is_rejected_by_name() {
        let proxy = ProxyBodyConfig { speed_time_constant_s: -0.1, ..Default::default() };
        let e = ProxyBody::from_parts(proxy, &SensorConfig::default(), SafetyFilterConfig::default()).unwrap_err();
        assert!(e.to_string().contains("proxy.speed_time_constant_s"), "{e}");
    }
}
