//! Synthetic telemetry for trying the tools without a robot: a base walking
//! a 2 m circle around a pillar in a 6 m square room, with ToF returns cast
//! against both, a goal controller steering tangentially, a planner nudge
//! and a safety filter braking near obstacles.
use crate::error::TelemetryError;
use crate::rays::RayTable;
use lpnav_bus::Bus;
use lpnav_proto::keys::Keys;
use lpnav_proto::messages::{Command, FilterState, Telemetry};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

const ROOM_HALF_M: f32 = 3.0;
const PILLAR_RADIUS_M: f32 = 0.4;
const CIRCLE_RADIUS_M: f32 = 2.0;
const BASE_HEIGHT_M: f32 = 0.78;

/// Distance along a horizontal ray from `p` with unit direction `d` to the
/// room walls or the pillar at the origin.
fn cast(p: [f32; 2], d: [f32; 2]) -> f32 {
    let mut best = f32::INFINITY;
    for (pos, dir) in [(p[0], d[0]), (p[1], d[1])] {
        if dir.abs() > 1e-6 {
            for wall in [-ROOM_HALF_M, ROOM_HALF_M] {
                let t = (wall - pos) / dir;
                if t > 0.0 {
                    best = best.min(t);
                }
            }
        }
    }
    // Pillar: |p + t d|^2 = r^2.
    let b = p[0] * d[0] + p[1] * d[1];
    let c = p[0] * p[0] + p[1] * p[1] - PILLAR_RADIUS_M * PILLAR_RADIUS_M;
    let disc = b * b - c;
    if disc >= 0.0 {
        let t = -b - disc.sqrt();
        if t > 0.0 {
            best = best.min(t);
        }
    }
    best
}

/// Telemetry of demo stream `stream` at control step `step` (50 Hz).
pub fn demo_telemetry(stream: usize, step: u64, rays: &RayTable) -> Telemetry {
    let dt = 0.02f32;
    let time_s = step as f64 * f64::from(dt);
    let speed = 0.6f32;
    let omega = speed / CIRCLE_RADIUS_M;
    let phase = stream as f32 * 2.1 + omega * time_s as f32;
    let pos = [CIRCLE_RADIUS_M * phase.cos(), CIRCLE_RADIUS_M * phase.sin()];
    // Counter-clockwise walk: heading is the tangent.
    let yaw = phase + std::f32::consts::FRAC_PI_2;
    let (sy, cy) = yaw.sin_cos();

    let range = rays.range_m();
    let normalised: Vec<f32> = rays
        .origins()
        .iter()
        .zip(rays.directions())
        .map(|(o, d)| {
            let start = [pos[0] + cy * o[0] - sy * o[1], pos[1] + sy * o[0] + cy * o[1]];
            // Cast the ray's horizontal part in the world (the demo room has
            // vertical walls, so elevation only matters for the floor, ignored).
            let norm = (d[0] * d[0] + d[1] * d[1]).sqrt().max(1e-6);
            let world = [(cy * d[0] - sy * d[1]) / norm, (sy * d[0] + cy * d[1]) / norm];
            (cast(start, world) / range).clamp(0.0, 1.0)
        })
        .collect();
    let front_clearance = normalised[..64].iter().copied().fold(1.0f32, f32::min) * range;

    let goal_angle = phase + 0.8;
    let goal_world = [CIRCLE_RADIUS_M * goal_angle.cos(), CIRCLE_RADIUS_M * goal_angle.sin()];
    let (gx, gy) = (goal_world[0] - pos[0], goal_world[1] - pos[1]);
    let goal_body = [cy * gx + sy * gy, -sy * gx + cy * gy];
    let cmd_goal = Command { dpsi: goal_body[1].atan2(goal_body[0]), speed };
    let cmd_planner = Command { dpsi: cmd_goal.dpsi + 0.1 * (time_s as f32 * 0.7).sin(), speed };
    let speed_cap = (front_clearance - 0.3).max(0.0) * 0.8;
    let braking = speed_cap < cmd_planner.speed;
    let cmd_filtered = Command { dpsi: cmd_planner.dpsi, speed: cmd_planner.speed.min(speed_cap) };
    let half = yaw * 0.5;
    let left_down = (step / 20).is_multiple_of(2);

    Telemetry {
        time_s,
        step,
        base_pos: [pos[0], pos[1], BASE_HEIGHT_M + 0.01 * (time_s as f32 * 12.0).sin()],
        base_quat: [half.cos(), 0.0, 0.0, half.sin()],
        base_lin_vel: [cmd_filtered.speed, 0.0, 0.0],
        base_ang_vel: [0.0, 0.0, omega],
        yaw,
        cmd_goal,
        cmd_planner,
        cmd_filtered,
        filter: FilterState { braking, yaw_damped: false, speed_cap, front_clearance },
        rays: normalised,
        goal_body,
        goal_world,
        contact_brush: false,
        hard_collision: false,
        foot_contacts: [left_down, !left_down],
        backbone_version: 1,
        planner_version: 1,
        loop_compute_us: 850.0 + 50.0 * (step % 7) as f32,
        loop_period_us: 20000.0,
        mode: if braking { "walk (braking)".into() } else { "walk".into() },
    }
}

#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// The `<source>` key segment.
    pub source: String,
    /// Number of streams `demo-0`, `demo-1`, ...
    pub streams: usize,
    pub rate_hz: f64,
    pub duration: Option<Duration>,
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self { source: "demo".into(), streams: 1, rate_hz: 50.0, duration: None }
    }
}

/// Publishes demo telemetry on `lpnav/<source>/telemetry/demo-<i>` until
/// `stop` or the duration; returns the number of messages sent.
pub fn publish_demo(bus: &Bus, options: &DemoOptions, stop: &AtomicBool) -> Result<u64, TelemetryError> {
    if !(options.rate_hz.is_finite() && options.rate_hz > 0.0) {
        return Err(TelemetryError::InvalidOption { option: "--rate", reason: format!("{} Hz is not > 0", options.rate_hz) });
    }
    let keys = Keys::new(&options.source)
        .map_err(|e| TelemetryError::InvalidOption { option: "--source", reason: e.to_string() })?;
    let publishers = (0..options.streams.max(1))
        .map(|i| {
            let stream = format!("demo-{i}");
            bus.publisher_as::<Telemetry>(&keys.telemetry(&stream), &stream)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let rays = RayTable::builtin();
    let period = Duration::from_secs_f64(1.0 / options.rate_hz);
    let started = Instant::now();
    let mut sent = 0u64;
    let mut step = 0u64;
    while !stop.load(Ordering::Relaxed) && options.duration.is_none_or(|d| started.elapsed() < d) {
        for (i, p) in publishers.iter().enumerate() {
            p.send(&demo_telemetry(i, step, &rays))?;
            sent += 1;
        }
        step += 1;
        // Absolute schedule: no drift from the time spent sending.
        let due = started + period.mul_f64(step as f64);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    Ok(sent)
}

#[cfg(test)]
mod tests {
    use super::*;
    use lpnav_proto::envelope::WireMessage;

    #[test]
    fn demo_messages_are_valid_and_see_the_room() {
        let rays = RayTable::builtin();
        for step in [0, 1, 100, 1000] {
            let t = demo_telemetry(0, step, &rays);
            t.validate().unwrap();
            assert!(t.rays.iter().any(|&r| r < 1.0), "the room is 6 m wide: some ray must return");
        }
    }

    #[test]
    fn cast_hits_walls_and_pillar() {
        assert!((cast([2.0, 0.0], [1.0, 0.0]) - 1.0).abs() < 1e-5);
        assert!((cast([2.0, 0.0], [-1.0, 0.0]) - (2.0 - PILLAR_RADIUS_M)).abs() < 1e-5);
    }
}
