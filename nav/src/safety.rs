//! The command-side safety filter every inference condition shares (paper
//! II-B): it caps forward speed from the front rays' stopping time and damps
//! yaw commands that turn toward a near side obstacle, between the command
//! source (goal controller, teacher, local planner) and the backbone. It only
//! ever lowers speed and shrinks turns. The module also owns the "sustained
//! safety-envelope braking" detector behind the *any brush* metric.
use crate::error::{check, ConfigError};
use crate::raygrid::{group, RayFrame, RaycastGrid, FRONT, LEFT, RIGHT};
use lpnav_proto::messages::{Command, FilterState, RAY_ZONES};
use serde::{Deserialize, Serialize};

/// Parameters of the [`SafetyFilter`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyFilterConfig {
    /// Apply the filter. `false` is the "no safety filter" ablation: commands
    /// pass through unchanged, while the reported cap and clearance are still
    /// computed for the logs.
    pub enabled: bool,
    /// Stopping time t_stop, s: v_cap = max(0, d_front - margin) / t_stop.
    /// 1.0 s: the robot must brake from v with deceleration a ~ 2 m/s^2 after
    /// ~0.2 s of sensing and policy latency, i.e. t_stop >= v / 2a + 0.2
    /// = 0.95 s at 3 m/s; and at 3 m/s the cap already acts at 3.4 m,
    /// inside the 4 m range.
    pub stop_time_s: f32,
    /// Front clearance the cap aims to keep at standstill, m. 0.40: the
    /// footprint edge is ~0.2 m ahead of the chest sensor, and the approach
    /// overshoots the margin by ~0.05 m per m/s of approach speed (speed lag
    /// and the 12 Hz hold, measured on the proxy body), so the footprint
    /// stays >= 0.05 m clear even from 3 m/s; from the 0.5-1.2 m/s of the
    /// navigation tasks the front range at rest reads 0.33-0.37 m, near the
    /// 0.28 m closest front range of the paper's hardware trace.
    pub stop_margin_m: f32,
    /// Half-open row range `[first, end)` of the front group used for
    /// d_front. All rows by default: at zero pitch no row sees the floor in
    /// simulation; a deployment whose lower rows see the floor narrows it.
    pub front_rows: [usize; 2],
    /// Half-open column range `[first, end)` of the front group used for
    /// d_front. All columns by default: at 1 m the 45 deg cone is 0.83 m
    /// wide, only a little wider than the 0.6 m footprint.
    pub front_cols: [usize; 2],
    /// A turn toward a side whose clearance is below this is damped, m.
    /// 0.5: the side sensor sits 0.2 m inside the 0.3 m footprint, leaving
    /// ~0.3 m of body clearance, about the hip's lateral sweep in a turning step.
    pub side_clearance_m: f32,
    /// Factor applied to dpsi when a turn is damped, in [0, 1]. 0.3 keeps the
    /// turn's direction (the planner's intent) while slowing the sweep.
    pub yaw_damping: f32,
    /// Heading errors smaller than this are not "turning toward" a side, rad.
    /// 0.05 rad (3 deg): ordinary heading corrections on a straight approach.
    pub yaw_deadband_rad: f32,
    /// A ray frame older than this stops the robot, s (fail closed, also with
    /// `enabled = false`). 0.25: three periods of the 12 Hz sensors, so one
    /// late frame passes while a dead sensor link halts within 0.25 s.
    pub max_frame_age_s: f32,
}

impl Default for SafetyFilterConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            stop_time_s: 1.0,
            stop_margin_m: 0.40,
            front_rows: [0, 8],
            front_cols: [0, 8],
            side_clearance_m: 0.5,
            yaw_damping: 0.3,
            yaw_deadband_rad: 0.05,
            max_frame_age_s: 0.25,
        }
    }
}

impl SafetyFilterConfig {
    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str, grid: &RaycastGrid) -> Result<(), ConfigError> {
        check::positive(&format!("{prefix}.stop_time_s"), self.stop_time_s)?;
        check::non_negative(&format!("{prefix}.stop_margin_m"), self.stop_margin_m)?;
        check::non_negative(&format!("{prefix}.side_clearance_m"), self.side_clearance_m)?;
        check::unit_interval(&format!("{prefix}.yaw_damping"), self.yaw_damping)?;
        check::non_negative(&format!("{prefix}.yaw_deadband_rad"), self.yaw_deadband_rad)?;
        check::positive(&format!("{prefix}.max_frame_age_s"), self.max_frame_age_s)?;
        for (name, [a, b], n) in
            [("front_rows", self.front_rows, grid.rows), ("front_cols", self.front_cols, grid.cols)]
        {
            if a >= b || b > n {
                return Err(ConfigError::Inconsistent {
                    field: format!("{prefix}.{name}"),
                    reason: format!("[{a}, {b}) must be a non-empty range within the grid's {n}"),
                });
            }
        }
        Ok(())
    }
}

/// Why a ray frame cannot be trusted: the filter then stops the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FrameFault {
    /// A reading is NaN or infinite (a sensor or driver fault, not "no return").
    NonFinite { zone: usize, value: f32 },
    /// A reading is below 0 (normalised readings lie in [0, 1]).
    Negative { zone: usize, value: f32 },
    /// The newest frame is older than `max_frame_age_s`.
    Stale { age_s: f32, max_age_s: f32 },
}

impl std::fmt::Display for FrameFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FrameFault::NonFinite { zone, value } => write!(f, "ray zone {zone} reads {value} (not finite)"),
            FrameFault::Negative { zone, value } => write!(f, "ray zone {zone} reads {value} (negative)"),
            FrameFault::Stale { age_s, max_age_s } => {
                write!(f, "the newest ray frame is {age_s:.3} s old (max_frame_age_s = {max_age_s})")
            }
        }
    }
}

/// The command-side safety filter. Built once per robot from the grid it
/// reads; `filter` is a pure function of the command and the held rays.
#[derive(Debug, Clone)]
pub struct SafetyFilter {
    cfg: SafetyFilterConfig,
    range_m: f32,
    /// Forward component (sensor x) of each zone direction: distances are
    /// projected on the sensor axis, because an oblique zone's obstacle is
    /// nearer along the axis than its slant range.
    axis_cos: [f32; RAY_ZONES],
    front_mask: [bool; RAY_ZONES],
}

impl SafetyFilter {
    pub fn new(cfg: SafetyFilterConfig, grid: &RaycastGrid) -> Result<Self, ConfigError> {
        grid.validate("sensors.grid")?;
        cfg.validate("safety", grid)?;
        let mut axis_cos = [1.0; RAY_ZONES];
        for (c, d) in axis_cos.iter_mut().zip(grid.zone_directions()) {
            *c = d[0];
        }
        let mut front_mask = [false; RAY_ZONES];
        for r in cfg.front_rows[0]..cfg.front_rows[1] {
            for c in cfg.front_cols[0]..cfg.front_cols[1] {
                front_mask[grid.zone_index(r, c)] = true;
            }
        }
        Ok(Self { cfg, range_m: grid.range_m, axis_cos, front_mask })
    }

    pub fn config(&self) -> &SafetyFilterConfig {
        &self.cfg
    }

    /// Nearest return of one group along its sensor axis, m; the range when
    /// no selected zone has a return (a normalised 1). Invalid readings never
    /// reach here: [`filter`](Self::filter) stops on them first.
    fn clearance(&self, zones: &[f32], mask: Option<&[bool; RAY_ZONES]>) -> f32 {
        zones
            .iter()
            .enumerate()
            .filter(|(i, rho)| rho.is_finite() && **rho < 1.0 && mask.is_none_or(|m| m[*i]))
            .map(|(i, rho)| rho.max(0.0) * self.range_m * self.axis_cos[i])
            .fold(self.range_m, f32::min)
    }

    /// Nearest front return used for the speed cap, m.
    pub fn front_clearance(&self, rays: &RayFrame) -> f32 {
        self.clearance(group(rays, FRONT), Some(&self.front_mask))
    }

    /// The first reason not to trust `rays`, a frame `age_s` seconds old
    /// (NaN age counts as stale), or None.
    pub fn frame_fault(&self, rays: &RayFrame, age_s: f32) -> Option<FrameFault> {
        for (zone, &value) in rays.iter().enumerate() {
            if !value.is_finite() {
                return Some(FrameFault::NonFinite { zone, value });
            }
            if value < 0.0 {
                return Some(FrameFault::Negative { zone, value });
            }
        }
        let max_age_s = self.cfg.max_frame_age_s;
        if !(age_s <= max_age_s) {
            return Some(FrameFault::Stale { age_s, max_age_s });
        }
        None
    }

    /// Filters one command against the held normalised rays, taken as fresh.
    /// A non-finite command component is treated as zero (stop, go
    /// straight); a frame holding a NaN, infinite or negative reading stops
    /// the robot (speed and turn 0), as [`filter_aged`](Self::filter_aged) does.
    pub fn filter(&self, cmd: Command, rays: &RayFrame) -> (Command, FilterState) {
        self.filter_aged(cmd, rays, 0.0)
    }

    /// [`filter`](Self::filter) for a frame `age_s` seconds old: a frame older
    /// than `max_frame_age_s`, or an invalid one, stops the robot whether or
    /// not the filter is enabled (a blind robot does not walk). The state
    /// then reports braking with a zero cap and zero clearance.
    pub fn filter_aged(&self, cmd: Command, rays: &RayFrame, age_s: f32) -> (Command, FilterState) {
        if self.frame_fault(rays, age_s).is_some() {
            let turning = cmd.dpsi.is_finite() && cmd.dpsi != 0.0;
            let state = FilterState { braking: true, yaw_damped: turning, speed_cap: 0.0, front_clearance: 0.0 };
            return (Command { dpsi: 0.0, speed: 0.0 }, state);
        }
        let speed = if cmd.speed.is_finite() { cmd.speed } else { 0.0 };
        let dpsi = if cmd.dpsi.is_finite() { cmd.dpsi } else { 0.0 };
        let front = self.front_clearance(rays);
        let speed_cap = (front - self.cfg.stop_margin_m).max(0.0) / self.cfg.stop_time_s;
        let mut state = FilterState { braking: false, yaw_damped: false, speed_cap, front_clearance: front };
        if !self.cfg.enabled {
            return (Command { dpsi, speed }, state);
        }
        let mut out = Command { dpsi, speed };
        if speed > speed_cap {
            out.speed = speed_cap;
            state.braking = true;
        }
        let side = if dpsi > self.cfg.yaw_deadband_rad {
            Some(LEFT)
        } else if dpsi < -self.cfg.yaw_deadband_rad {
            Some(RIGHT)
        } else {
            None
        };
        if let Some(g) = side {
            if self.clearance(group(rays, g), None) < self.cfg.side_clearance_m {
                out.dpsi = dpsi * self.cfg.yaw_damping;
                state.yaw_damped = true;
            }
        }
        (out, state)
    }
}

/// Parameters of the [`BrushTracker`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BrushTrackerConfig {
    /// Consecutive braking steps that count as "sustained" braking. 25 steps
    /// (0.5 s at 50 Hz): six sensor frames, so one near reading or the brief
    /// cap of a deliberate approach does not count, while pressing against
    /// the envelope for half a second does.
    pub sustained_braking_steps: u32,
}

impl Default for BrushTrackerConfig {
    fn default() -> Self {
        Self { sustained_braking_steps: 25 }
    }
}

impl BrushTrackerConfig {
    /// Range-checks every field; an error names it as `{prefix}.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        if self.sustained_braking_steps == 0 {
            return Err(ConfigError::Invalid {
                field: format!("{prefix}.sustained_braking_steps"),
                requirement: ">= 1",
                value: "0".into(),
            });
        }
        Ok(())
    }
}

/// Detects sustained safety-envelope braking over an episode.
#[derive(Debug, Clone)]
pub struct BrushTracker {
    needed: u32,
    run: u32,
    events: u32,
}

impl BrushTracker {
    pub fn new(cfg: &BrushTrackerConfig) -> Result<Self, ConfigError> {
        cfg.validate("metrics.brush")?;
        Ok(Self::with_steps(cfg.sustained_braking_steps))
    }

    /// A tracker for an already validated step count (0 is read as 1).
    pub(crate) fn with_steps(steps: u32) -> Self {
        Self { needed: steps.max(1), run: 0, events: 0 }
    }

    pub fn reset(&mut self) {
        self.run = 0;
        self.events = 0;
    }

    /// Feeds one step's braking flag; returns whether braking is sustained now.
    pub fn update(&mut self, braking: bool) -> bool {
        self.run = if braking { self.run.saturating_add(1) } else { 0 };
        if self.run == self.needed {
            self.events += 1;
        }
        self.run >= self.needed
    }

    /// Sustained braking episodes so far (each run counted once).
    pub fn events(&self) -> u32 {
        self.events
    }

    /// Any sustained braking so far this episode.
    pub fn any(&self) -> bool {
        self.events > 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clear_frame() -> RayFrame {
        [1.0; 192]
    }

    fn filter() -> SafetyFilter {
        SafetyFilter::new(SafetyFilterConfig::default(), &RaycastGrid::default()).unwrap()
    }

    #[test]
    fn open_field_passes_commands_through() {
        let f = filter();
        let cmd = Command { dpsi: 0.8, speed: 3.0 };
        let (out, st) = f.filter(cmd, &clear_frame());
        assert_eq!(out, cmd);
        assert!(!st.braking && !st.yaw_damped);
        assert_eq!(st.front_clearance, 4.0);
        assert!((st.speed_cap - 3.6).abs() < 1e-5);
    }

    #[test]
    fn wall_ahead_caps_speed_by_stopping_time() {
        let f = filter();
        let mut rays = clear_frame();
        // A return at 1.40 m on the centre zone (row 3, col 3): its axis
        // projection is 1.35 * cos of its small off-axis angle.
        let grid = RaycastGrid::default();
        let i = grid.zone_index(3, 3);
        rays[i] = 1.4 / 4.0;
        let along = 1.4 * grid.zone_directions()[i][0];
        let (out, st) = f.filter(Command { dpsi: 0.0, speed: 2.0 }, &rays);
        assert!(st.braking);
        assert!((st.front_clearance - along).abs() < 1e-5);
        assert!((out.speed - (along - 0.40) / 1.0).abs() < 1e-5, "{}", out.speed);
        // Slower than the cap: untouched, never raised.
        let (out, st) = f.filter(Command { dpsi: 0.0, speed: 0.2 }, &rays);
        assert_eq!(out.speed, 0.2);
        assert!(!st.braking);
        // Inside the margin: full stop.
        rays[i] = 0.3 / 4.0;
        let (out, _) = f.filter(Command { dpsi: 0.0, speed: 1.0 }, &rays);
        assert_eq!(out.speed, 0.0);
    }

    #[test]
    fn column_window_ignores_returns_outside_it() {
        let cfg = SafetyFilterConfig { front_cols: [2, 6], ..Default::default() };
        let f = SafetyFilter::new(cfg, &RaycastGrid::default()).unwrap();
        let mut rays = clear_frame();
        rays[0] = 0.1; // row 0, col 0: outside
        let (out, st) = f.filter(Command { dpsi: 0.0, speed: 1.0 }, &rays);
        assert_eq!(out.speed, 1.0);
        assert_eq!(st.front_clearance, 4.0);
        rays[3] = 0.1; // row 0, col 3: inside
        assert!(f.filter(Command { dpsi: 0.0, speed: 1.0 }, &rays).1.braking);
    }

    #[test]
    fn turns_toward_a_near_side_are_damped_and_away_are_not() {
        let f = filter();
        let mut rays = clear_frame();
        // Left group centre zone at 0.3 m.
        rays[64 + 27] = 0.3 / 4.0;
        let (out, st) = f.filter(Command { dpsi: 1.0, speed: 1.0 }, &rays);
        assert!(st.yaw_damped);
        assert!((out.dpsi - 0.3).abs() < 1e-6);
        let (out, st) = f.filter(Command { dpsi: -1.0, speed: 1.0 }, &rays);
        assert!(!st.yaw_damped, "turning right, away from the left wall");
        assert_eq!(out.dpsi, -1.0);
        let (_, st) = f.filter(Command { dpsi: 0.02, speed: 1.0 }, &rays);
        assert!(!st.yaw_damped, "inside the deadband");
        // Right side mirrors.
        let mut rays = clear_frame();
        rays[128 + 27] = 0.3 / 4.0;
        assert!(f.filter(Command { dpsi: -1.0, speed: 1.0 }, &rays).1.yaw_damped);
    }

    #[test]
    fn disabled_filter_passes_through_but_reports() {
        let cfg = SafetyFilterConfig { enabled: false, ..Default::default() };
        let f = SafetyFilter::new(cfg, &RaycastGrid::default()).unwrap();
        let mut rays = clear_frame();
        rays[27] = 0.1;
        rays[64 + 27] = 0.05;
        let cmd = Command { dpsi: 1.0, speed: 2.0 };
        let (out, st) = f.filter(cmd, &rays);
        assert_eq!(out, cmd);
        assert!(!st.braking && !st.yaw_damped);
        assert!(st.speed_cap < 0.1 && st.front_clearance < 0.5);
    }

    #[test]
    fn non_finite_commands_stop_the_robot() {
        let (out, _) = filter().filter(Command { dpsi: f32::NAN, speed: f32::NAN }, &clear_frame());
        assert_eq!(out, Command { dpsi: 0.0, speed: 0.0 });
    }

    #[test]
    fn invalid_or_stale_frames_stop_the_robot_even_with_the_filter_off() {
        let cmd = Command { dpsi: 0.5, speed: 1.5 };
        for enabled in [true, false] {
            let f = SafetyFilter::new(SafetyFilterConfig { enabled, ..Default::default() }, &RaycastGrid::default()).unwrap();
            for (zone, bad) in [(3, f32::NAN), (70, f32::INFINITY), (150, f32::NEG_INFINITY), (5, -0.01)] {
                let mut rays = clear_frame();
                rays[zone] = bad;
                let (out, st) = f.filter(cmd, &rays);
                assert_eq!(out, Command { dpsi: 0.0, speed: 0.0 }, "zone {zone} = {bad}, enabled {enabled}");
                assert!(st.braking && st.speed_cap == 0.0 && st.front_clearance == 0.0);
                let fault = f.frame_fault(&rays, 0.0).expect("fault").to_string();
                assert!(fault.contains(&format!("ray zone {zone}")), "{fault}");
            }
            // A clean frame passes while young, and stops once it is stale.
            assert_eq!(f.filter_aged(cmd, &clear_frame(), 0.2).0, cmd);
            let (out, st) = f.filter_aged(cmd, &clear_frame(), 0.3);
            assert_eq!(out.speed, 0.0);
            assert!(st.braking);
            assert!(f.frame_fault(&clear_frame(), 0.3).unwrap().to_string().contains("max_frame_age_s = 0.25"));
            assert_eq!(f.filter_aged(cmd, &clear_frame(), f32::NAN).0.speed, 0.0, "an unknown age is stale");
            assert_eq!(f.filter_aged(cmd, &clear_frame(), f32::INFINITY).0.speed, 0.0, "no frame yet");
        }
    }

    #[test]
    fn bad_windows_are_rejected_with_the_field_name() {
        let cfg = SafetyFilterConfig { front_cols: [4, 9], ..Default::default() };
        let e = SafetyFilter::new(cfg, &RaycastGrid::default()).unwrap_err().to_string();
        assert!(e.contains("safety.front_cols"), "{e}");
        let cfg = SafetyFilterConfig { stop_time_s: -1.0, ..Default::default() };
        let e = SafetyFilter::new(cfg, &RaycastGrid::default()).unwrap_err().to_string();
        assert!(e.contains("safety.stop_time_s"), "{e}");
        let cfg = SafetyFilterConfig { max_frame_age_s: 0.0, ..Default::default() };
        let e = SafetyFilter::new(cfg, &RaycastGrid::default()).unwrap_err().to_string();
        assert!(e.contains("safety.max_frame_age_s"), "{e}");
    }

    #[test]
    fn brush_tracker_needs_consecutive_braking() {
        let mut t = BrushTracker::new(&BrushTrackerConfig { sustained_braking_steps: 3 }).unwrap();
        assert!(!t.update(true));
        assert!(!t.update(true));
        assert!(!t.update(false), "interrupted");
        assert!(!t.any());
        assert!(!t.update(true) && !t.update(true));
        assert!(t.update(true), "third in a row");
        assert!(t.update(true));
        assert_eq!(t.events(), 1, "one run counts once");
        t.update(false);
        for _ in 0..3 {
            t.update(true);
        }
        assert_eq!(t.events(), 2);
        t.reset();
        assert!(!t.any());
    }
}
