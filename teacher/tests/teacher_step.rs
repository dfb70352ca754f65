//! Closed-loop checks of the teacher step API: a kinematic point robot that
//! follows the teacher's heading command (unicycle at 1 m/s, 50 Hz) with
//! rays from a simple 2-D raycast against the layout's boxes.

use std::f32::consts::PI;
use std::path::Path;

use lpnav_proto::layout::{BoxObstacle, LayoutSpec, Pose2};
use lpnav_teacher::{load_layout, Teacher, TeacherConfig, TeacherError, TeacherInput, TeacherMode, RAYS_PER_GROUP};

const DT: f32 = 0.02;
const SPEED: f32 = 1.0;
/// Heading-error to yaw-rate gain and limit, like the backbone's command
/// tracking (omega* = clip(k_psi * dpsi, +-omega_max)).
const K_PSI: f32 = 2.0;
const OMEGA_MAX: f32 = 1.5;
/// Horizontal field of view of each 8 x 8 ToF sensor.
const SENSOR_FOV: f32 = 60.0 * PI / 180.0;
const D_MAX: f32 = 4.0;
const GOAL_RADIUS: f32 = 0.4;

fn layout(name: &str) -> LayoutSpec {
    load_layout(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/layouts").join(name)).expect("shipped layout parses")
}

/// Distance along the ray `origin + t * dir` to the box footprint, if hit.
fn ray_box(origin: [f32; 2], dir: [f32; 2], b: &BoxObstacle) -> Option<f32> {
    let (s, c) = b.yaw.sin_cos();
    let (ox, oy) = (origin[0] - b.center[0], origin[1] - b.center[1]);
    let local_origin = [c * ox + s * oy, -s * ox + c * oy];
    let local_dir = [c * dir[0] + s * dir[1], -s * dir[0] + c * dir[1]];
    let (mut t_near, mut t_far) = (f32::NEG_INFINITY, f32::INFINITY);
    for axis in 0..2 {
        let (o, d, h) = (local_origin[axis], local_dir[axis], b.half_extents[axis]);
        if d.abs() < 1e-9 {
            if o.abs() > h {
                return None;
            }
            continue;
        }
        let (t0, t1) = ((-h - o) / d, (h - o) / d);
        t_near = t_near.max(t0.min(t1));
        t_far = t_far.min(t0.max(t1));
    }
    (t_near <= t_far && t_far >= 0.0).then_some(t_near.max(0.0))
}

/// One 8 x 8 group centred on body angle `center`: 8 columns across the
/// field of view; every row sees the same 2-D distance.
fn cast_group(layout: &LayoutSpec, pose: Pose2, center: f32) -> Vec<f32> {
    let mut grid = vec![1.0; RAYS_PER_GROUP];
    for col in 0..8 {
        let angle = pose.yaw + center + SENSOR_FOV * ((col as f32 + 0.5) / 8.0 - 0.5);
        let dir = [angle.cos(), angle.sin()];
        let hit = layout.obstacles.iter().filter_map(|b| ray_box([pose.x, pose.y], dir, b)).fold(D_MAX, f32::min);
        for row in 0..8 {
            grid[row * 8 + col] = (hit / D_MAX).clamp(0.0, 1.0);
        }
    }
    grid
}

struct Rollout {
    reached: bool,
    min_clearance: f32,
    steps: usize,
    replans: usize,
    max_abs_label: f32,
    min_alpha: f32,
}

fn roll_out(layout: &LayoutSpec, cfg: TeacherConfig, max_seconds: f32) -> Rollout {
    let mut teacher = Teacher::new(cfg, layout).expect("route exists");
    let mut pose = layout.spawn;
    let mut out = Rollout { reached: false, min_clearance: f32::INFINITY, steps: 0, replans: 0, max_abs_label: 0.0, min_alpha: 1.0 };
    for _ in 0..(max_seconds / DT) as usize {
        let front = cast_group(layout, pose, 0.0);
        let left = cast_group(layout, pose, PI / 2.0);
        let right = cast_group(layout, pose, -PI / 2.0);
        let input = TeacherInput { pose, front: &front, left: &left, right: &right, key_goal: layout.goal, measured_vx: Some(SPEED) };
        let step = teacher.step(&input).expect("valid input");
        out.replans += step.replanned as usize;
        out.max_abs_label = out.max_abs_label.max(step.label.abs());
        out.min_alpha = out.min_alpha.min(step.alpha);
        let omega = (K_PSI * step.heading_command).clamp(-OMEGA_MAX, OMEGA_MAX);
        pose.yaw += omega * DT;
        pose.x += SPEED * pose.yaw.cos() * DT;
        pose.y += SPEED * pose.yaw.sin() * DT;
        out.steps += 1;
        let clearance = layout.clearance([pose.x, pose.y]);
        out.min_clearance = out.min_clearance.min(clearance);
        if clearance <= 0.0 {
            break; // Inside an obstacle: the episode ends in collision.
        }
        if ((pose.x - layout.goal[0]).powi(2) + (pose.y - layout.goal[1]).powi(2)).sqrt() < GOAL_RADIUS {
            out.reached = true;
            break;
        }
    }
    out
}

#[test]
fn dynamic_teacher_bypasses_the_open_wall() {
    let wall = layout("open_wall.toml");
    let run = roll_out(&wall, TeacherConfig::default(), 40.0);
    assert!(run.reached, "goal not reached after {} steps", run.steps);
    let robot_radius = TeacherConfig::default().grid.robot_radius;
    assert!(run.min_clearance > robot_radius, "came within {:.3} m of the wall (robot radius {robot_radius})", run.min_clearance);
    assert!(run.min_alpha < 0.2, "the gate engaged the bypass waypoint (min alpha {})", run.min_alpha);
    // Heading for the key goal first takes the robot out of the route's
    // corridor, so the route must have been replanned on the way.
    assert!(run.replans >= 1);
    assert!(run.max_abs_label <= PI);
    // The bypass costs some distance but not a wander: at 1 m/s, well under
    // twice the 10 m route.
    assert!((run.steps as f32) * DT < 20.0, "took {:.1} s", run.steps as f32 * DT);
}

#[test]
fn waypoint_only_teacher_follows_the_route_to_the_goal() {
    let wall = layout("open_wall.toml");
    let cfg = TeacherConfig { mode: TeacherMode::WaypointOnly, ..TeacherConfig::default() };
    let run = roll_out(&wall, cfg, 40.0);
    assert!(run.reached);
    assert!(run.min_clearance > 0.3, "min clearance {}", run.min_clearance);
    assert_eq!(run.replans, 0, "following the route never leaves its corridor");
}

#[test]
fn key_goal_only_teacher_walks_into_the_wall() {
    // The control case that shows the closed loop is meaningful: with no
    // bypass supervision the robot heads straight through the wall.
    let wall = layout("open_wall.toml");
    let cfg = TeacherConfig { mode: TeacherMode::KeyGoalOnly, ..TeacherConfig::default() };
    let run = roll_out(&wall, cfg, 40.0);
    assert!(!run.reached);
    assert!(run.min_clearance <= 0.0);
}

#[test]
fn dynamic_teacher_crosses_the_indoor_room() {
    let room = layout("indoor.toml");
    let run = roll_out(&room, TeacherConfig::default(), 90.0);
    assert!(run.reached, "goal not reached after {} steps", run.steps);
    assert!(run.min_clearance > 0.3, "min clearance {}", run.min_clearance);
}

fn open_rays() -> Vec<f32> {
    vec![1.0; RAYS_PER_GROUP]
}

#[test]
fn teacher_forcing_off_sends_the_key_bearing_but_labels_the_blend() {
    let wall = layout("open_wall.toml");
    let cfg = TeacherConfig { teacher_forcing: false, ..TeacherConfig::default() };
    let mut teacher = Teacher::new(cfg, &wall).expect("route");
    let near = vec![0.2; RAYS_PER_GROUP];
    let open = open_rays();
    let pose = Pose2 { x: 3.0, y: 0.0, yaw: 0.0 };
    let out = teacher.step(&TeacherInput { pose, front: &near, left: &open, right: &open, key_goal: wall.goal, measured_vx: None }).expect("valid");
    assert_eq!(out.heading_command, out.key_bearing);
    assert!((out.label - out.waypoint_bearing).abs() < 0.1, "near the wall the label follows the waypoint");
    assert!((out.label - out.heading_command).abs() > 0.3);
}

#[test]
fn velocity_labels_pass_through_and_are_required_when_enabled() {
    let wall = layout("open_wall.toml");
    let cfg = TeacherConfig { velocity_label: true, ..TeacherConfig::default() };
    let mut teacher = Teacher::new(cfg, &wall).expect("route");
    let open = open_rays();
    let mut input = TeacherInput { pose: wall.spawn, front: &open, left: &open, right: &open, key_goal: wall.goal, measured_vx: Some(0.83) };
    assert_eq!(teacher.step(&input).expect("valid").velocity_label, Some(0.83));
    input.measured_vx = None;
    assert!(matches!(teacher.step(&input), Err(TeacherError::MissingVelocity)));
    let mut plain = Teacher::new(TeacherConfig::default(), &wall).expect("route");
    assert_eq!(plain.step(&input).expect("valid").velocity_label, None);
}

#[test]
fn malformed_inputs_are_typed_errors() {
    let wall = layout("open_wall.toml");
    let mut teacher = Teacher::new(TeacherConfig::default(), &wall).expect("route");
    let open = open_rays();
    let short = vec![1.0; 63];
    let bad = TeacherInput { pose: wall.spawn, front: &open, left: &short, right: &open, key_goal: wall.goal, measured_vx: None };
    assert!(matches!(teacher.step(&bad), Err(TeacherError::RayGridLength { group: "left", found: 63 })));
    let nan_pose = TeacherInput { pose: Pose2 { x: f32::NAN, ..wall.spawn }, front: &open, left: &open, right: &open, key_goal: wall.goal, measured_vx: None };
    assert!(matches!(teacher.step(&nan_pose), Err(TeacherError::NonFiniteInput { field: "pose.x" })));
    let stacked = vec![1.0; 3 * RAYS_PER_GROUP];
    let input = TeacherInput::from_stacked(wall.spawn, &stacked, wall.goal, None).expect("192 rays");
    assert!(teacher.step(&input).is_ok());
    assert!(matches!(TeacherInput::from_stacked(wall.spawn, &stacked[..100], wall.goal, None), Err(TeacherError::StackedRayLength { found: 100 })));
}

#[test]
fn reset_starts_a_new_episode_and_keeps_the_old_one_on_failure() {
    let wall = layout("open_wall.toml");
    let room = layout("indoor.toml");
    let mut teacher = Teacher::new(TeacherConfig::default(), &wall).expect("route");
    let wall_length = teacher.route_length();
    teacher.reset(&room).expect("indoor route");
    assert!(teacher.route_length() > 25.0, "indoor route {}", teacher.route_length());
    assert_eq!(teacher.gate().alpha(), None, "gate state cleared");
    let mut blocked = wall.clone();
    blocked.goal = [4.0, 0.0];
    assert!(matches!(teacher.reset(&blocked), Err(TeacherError::Plan(_))));
    assert!(teacher.route_length() > 25.0, "failed reset keeps the indoor episode");
    teacher.reset(&wall).expect("wall route");
    assert_eq!(teacher.route_length(), wall_length);
    assert_eq!(lpnav_teacher::route_length(&wall, &TeacherConfig::default()).expect("route"), wall_length);
}
