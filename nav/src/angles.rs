//! Planar angle and frame conventions shared by every navigation component.
//! The body frame has x forward and y to the left; yaw is measured
//! counter-clockwise from world x. Commands, goals, rays and rewards all use
//! these helpers so that a sign convention is decided exactly once.
use lpnav_proto::layout::Pose2;
use std::f32::consts::{PI, TAU};

/// Wraps an angle into `[-pi, pi]`: the signed shortest rotation.
///
/// Non-finite input is returned unchanged so that a NaN upstream stays visible
/// instead of being laundered into a plausible angle.
pub fn wrap_pi(a: f32) -> f32 {
    if !a.is_finite() {
        return a;
    }
    let w = (a + PI).rem_euclid(TAU) - PI;
    // `rem_euclid` can round up to TAU itself, which would give +pi; both ends
    // are the same heading, and the closed interval keeps that legal.
    w.clamp(-PI, PI)
}

/// Signed heading error `wrap(target - current)`: positive means turn left.
pub fn heading_error(target_heading: f32, current_heading: f32) -> f32 {
    wrap_pi(target_heading - current_heading)
}

/// Distance from `p` to the segment `a`-`b`.
pub fn distance_to_segment(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if len2 > 0.0 { (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0) } else { 0.0 };
    distance(p, [a[0] + ab[0] * t, a[1] + ab[1] * t])
}

/// World-frame direction (heading) from `from` to `to`, rad.
pub fn world_bearing(from: [f32; 2], to: [f32; 2]) -> f32 {
    (to[1] - from[1]).atan2(to[0] - from[0])
}

/// Signed bearing of a world point as seen from `pose`, in the body frame:
/// 0 straight ahead, positive to the left. This is the `dpsi` a pure
/// go-to-goal controller commands.
pub fn body_bearing(pose: Pose2, target: [f32; 2]) -> f32 {
    heading_error(world_bearing([pose.x, pose.y], target), pose.yaw)
}

/// Signed bearing of a body-frame offset (e.g. a `NavGoal::goal_body`):
/// `atan2(y, x)`, 0 ahead, positive to the left.
pub fn offset_bearing(offset_body: [f32; 2]) -> f32 {
    offset_body[1].atan2(offset_body[0])
}

/// Planar Euclidean distance.
pub fn distance(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Rotates a body-frame vector into the world frame (rotation by `yaw`).
pub fn rotate_body_to_world(yaw: f32, v_body: [f32; 2]) -> [f32; 2] {
    let (s, c) = yaw.sin_cos();
    [c * v_body[0] - s * v_body[1], s * v_body[0] + c * v_body[1]]
}

/// Rotates a world-frame vector into the body frame (rotation by `-yaw`).
pub fn rotate_world_to_body(yaw: f32, v_world: [f32; 2]) -> [f32; 2] {
    let (s, c) = yaw.sin_cos();
    [c * v_world[0] + s * v_world[1], -s * v_world[0] + c * v_world[1]]
}

/// A body-frame point expressed in the world frame.
pub fn body_to_world(pose: Pose2, p_body: [f32; 2]) -> [f32; 2] {
    let r = rotate_body_to_world(pose.yaw, p_body);
    [pose.x + r[0], pose.y + r[1]]
}

/// A world-frame point expressed in the body frame of `pose`.
pub fn world_to_body(pose: Pose2, p_world: [f32; 2]) -> [f32; 2] {
    rotate_world_to_body(pose.yaw, [p_world[0] - pose.x, p_world[1] - pose.y])
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f32::consts::FRAC_PI_2;

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() < 1e-5
    }

    #[test]
    fn wrap_maps_known_angles() {
        assert!(close(wrap_pi(0.0), 0.0));
        assert!(close(wrap_pi(3.0 * PI / 2.0), -FRAC_PI_2));
        assert!(close(wrap_pi(-3.0 * PI / 2.0), FRAC_PI_2));
        assert!(close(wrap_pi(4.0 * PI + 0.25), 0.25));
        assert!(wrap_pi(f32::NAN).is_nan());
    }

    #[test]
    fn heading_error_takes_the_short_way_round() {
        // From 170 deg to -170 deg is a 20 deg left turn, not 340 deg right.
        let e = heading_error((-170f32).to_radians(), 170f32.to_radians());
        assert!(close(e, 20f32.to_radians()), "{e}");
    }

    #[test]
    fn body_bearing_is_positive_to_the_left() {
        let pose = Pose2 { x: 1.0, y: 1.0, yaw: FRAC_PI_2 }; // facing +y
                                                             // World +x from there is on the robot's right.
        assert!(close(body_bearing(pose, [2.0, 1.0]), -FRAC_PI_2));
        assert!(close(body_bearing(pose, [1.0, 5.0]), 0.0));
        assert!(close(body_bearing(pose, [0.0, 1.0]), FRAC_PI_2));
    }

    #[test]
    fn offset_bearing_agrees_with_body_bearing() {
        let pose = Pose2 { x: -1.0, y: 2.0, yaw: 0.7 };
        let goal = [3.0, -1.0];
        assert!(close(offset_bearing(world_to_body(pose, goal)), body_bearing(pose, goal)));
        assert!(close(offset_bearing([0.0, 2.0]), FRAC_PI_2));
    }

    #[test]
    fn body_frame_x_is_forward_y_is_left() {
        let pose = Pose2 { x: 2.0, y: -1.0, yaw: FRAC_PI_2 };
        let ahead = body_to_world(pose, [1.0, 0.0]);
        let left = body_to_world(pose, [0.0, 1.0]);
        assert!(close(ahead[0], 2.0) && close(ahead[1], 0.0), "{ahead:?}");
        assert!(close(left[0], 1.0) && close(left[1], -1.0), "{left:?}");
    }

    proptest! {
        #[test]
        fn wrap_stays_in_range_and_preserves_heading(a in -100.0f32..100.0) {
            let w = wrap_pi(a);
            prop_assert!((-PI..=PI).contains(&w));
            prop_assert!((w.sin() - a.sin()).abs() < 1e-3 && (w.cos() - a.cos()).abs() < 1e-3);
        }

        #[test]
        fn body_world_round_trip(x in -50.0f32..50.0, y in -50.0f32..50.0, yaw in -10.0f32..10.0,
                                 px in -20.0f32..20.0, py in -20.0f32..20.0) {
            let pose = Pose2 { x, y, yaw };
            let back = world_to_body(pose, body_to_world(pose, [px, py]));
            prop_assert!((back[0] - px).abs() < 1e-3 && (back[1] - py).abs() < 1e-3);
        }
    }
}
