//! Planar angle helpers, as the teacher calls them. The conventions (and
//! the code) are `lpnav-nav`'s, so the teacher, the env and the deploy
//! runtime cannot disagree on a sign.
#[cfg(test)]
use std::f32::consts::{PI, TAU};

/// Wraps an angle to [-pi, pi] (`lpnav_nav::angles::wrap_pi`).
pub fn wrap_angle(angle: f32) -> f32 {
    lpnav_nav::angles::wrap_pi(angle)
}

/// Signed bearing of world point `target` seen from a robot at (`x`, `y`)
/// with heading `yaw`: positive to the left.
pub fn body_bearing(x: f32, y: f32, yaw: f32, target: [f32; 2]) -> f32 {
    lpnav_nav::angles::body_bearing(lpnav_proto::layout::Pose2 { x, y, yaw }, target)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_maps_into_half_open_interval() {
        for k in -5..=5 {
            let a = 0.3 + k as f32 * TAU;
            assert!((wrap_angle(a) - 0.3).abs() < 1e-4, "{a}");
        }
        assert_eq!(wrap_angle(PI), -PI);
        assert!(wrap_angle(-PI) >= -PI && wrap_angle(-PI) < PI);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-5);
    }

    #[test]
    fn bearing_is_relative_to_heading() {
        // Target straight north of a robot facing east: +90 degrees (left).
        assert!((body_bearing(0.0, 0.0, 0.0, [0.0, 5.0]) - PI / 2.0).abs() < 1e-6);
        // Same target, robot facing north: dead ahead.
        assert!(body_bearing(0.0, 0.0, PI / 2.0, [0.0, 5.0]).abs() < 1e-6);
        // Robot facing west, target south: left is south when facing west.
        assert!((body_bearing(0.0, 0.0, PI, [0.0, -1.0]) - PI / 2.0).abs() < 1e-5);
    }
}
