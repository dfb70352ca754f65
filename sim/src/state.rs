//! Reading the physical state of the G1 out of MuJoCo, once per policy step.
use crate::robot::G1;
use crate::scene::OBSTACLE_GROUP;
use lpnav_mujoco::{Data, Model};
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

/// MuJoCo's row-major `xmat` (body -> world) as a rotation: the MuJoCo
/// boundary converts once, the geometry after it is nalgebra's.
pub fn rotation_of(r: &[f64; 9]) -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::from_row_slice(r))
}

/// Rotates world vector `v` into the frame of rotation matrix `r` (row-major).
pub fn world_to_body(r: &[f64; 9], v: [f64; 3]) -> [f64; 3] {
    rotation_of(r).inverse_transform_vector(&Vector3::from(v)).into()
}

/// Rotates body vector `v` into the world frame.
pub fn body_to_world(r: &[f64; 9], v: [f64; 3]) -> [f64; 3] {
    (rotation_of(r) * Vector3::from(v)).into()
}

/// Yaw of a (w, x, y, z) quaternion (normalised here): the z angle of its
/// z-y-x Euler decomposition.
pub fn yaw_of(q: [f64; 4]) -> f64 {
    let [w, x, y, z] = q;
    UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)).euler_angles().2
}

/// The robot's state after a policy step.
#[derive(Debug, Clone, Default)]
pub struct RobotState {
    pub base_pos: [f64; 3],
    pub base_quat: [f64; 4],
    pub base_rot: [f64; 9],
    pub yaw: f64,
    /// Base linear velocity, body frame.
    pub lin_vel_body: [f64; 3],
    /// Base angular velocity, body frame.
    pub ang_vel_body: [f64; 3],
    /// Gravity direction in the body frame (0, 0, -1 when upright).
    pub projected_gravity: [f64; 3],
    /// Actuated joint positions and velocities, actuator order.
    pub joint_pos: Vec<f64>,
    pub joint_vel: Vec<f64>,
    /// Left/right foot touching the floor.
    pub foot_contact: [bool; 2],
    /// Linear velocity of each foot, world frame, m/s.
    pub foot_vel_w: [[f64; 3]; 2],
    /// Total contact force on each foot (floor and obstacles), world frame, N.
    pub foot_force_w: [[f64; 3]; 2],
    /// Largest normal force of any robot-obstacle contact, N (0 = none).
    pub obstacle_force: f64,
    /// Deepest robot-obstacle penetration, m (0 = none).
    pub obstacle_penetration: f64,
    /// A foot (not the body) touches an obstacle.
    pub foot_obstacle_contact: bool,
    /// Horizontal force on the feet from obstacles, N (feet_collision term).
    pub foot_obstacle_force_xy: f64,
    /// Any non-foot robot geom touches an obstacle.
    pub body_obstacle_contact: bool,
}

impl RobotState {
    pub fn read(model: &Model, data: &Data, g1: &G1, out: &mut RobotState) {
        let p = g1.pelvis;
        out.base_pos = data.xpos(p);
        out.base_quat = data.xquat(p);
        out.base_rot = data.xmat(p);
        out.yaw = yaw_of(out.base_quat);
        let v = data.body_velocity(model, p, true);
        out.ang_vel_body = [v[0], v[1], v[2]];
        out.lin_vel_body = [v[3], v[4], v[5]];
        out.projected_gravity = world_to_body(&out.base_rot, [0.0, 0.0, -1.0]);
        out.joint_pos.clear();
        out.joint_vel.clear();
        let (q, qd) = (data.qpos(), data.qvel());
        for i in 0..g1.qpos_adr.len() {
            out.joint_pos.push(q[g1.qpos_adr[i]]);
            out.joint_vel.push(qd[g1.dof_adr[i]]);
        }
        for side in 0..2 {
            let fv = data.body_velocity(model, g1.feet[side], false);
            out.foot_vel_w[side] = [fv[3], fv[4], fv[5]];
        }
        out.foot_force_w = [[0.0; 3]; 2];
        out.foot_contact = [false, false];
        out.obstacle_force = 0.0;
        out.obstacle_penetration = 0.0;
        out.foot_obstacle_contact = false;
        out.foot_obstacle_force_xy = 0.0;
        out.body_obstacle_contact = false;
        let groups = model.geom_group();
        let bodies = model.geom_bodyid();
        for c in data.contacts() {
            let (g1_, g2_) = (c.geom1, c.geom2);
            let robot_geom = if bodies[g1_] != 0 { Some(g1_) } else if bodies[g2_] != 0 { Some(g2_) } else { None };
            let Some(rg) = robot_geom else { continue };
            let other = if rg == g1_ { g2_ } else { g1_ };
            let foot_side = (0..2).find(|&s| g1.foot_geoms[s].contains(&rg));
            let f = data.contact_force(model, &c);
            if let Some(side) = foot_side {
                // Contact-frame force to world: the frame's rows are its axes.
                let fr = c.frame;
                for k in 0..3 {
                    out.foot_force_w[side][k] += f[0] * fr[k] + f[1] * fr[3 + k] + f[2] * fr[6 + k];
                }
            }
            if groups[other] == OBSTACLE_GROUP {
                out.obstacle_force = out.obstacle_force.max(f[0].abs());
                out.obstacle_penetration = out.obstacle_penetration.max((-c.dist).max(0.0));
                if foot_side.is_some() {
                    out.foot_obstacle_contact = true;
                    // Horizontal part of the normal force.
                    let n = c.normal;
                    out.foot_obstacle_force_xy += f[0].abs() * (n[0] * n[0] + n[1] * n[1]).sqrt();
                } else {
                    out.body_obstacle_contact = true;
                }
            } else if bodies[other] == 0 {
                if let Some(s) = foot_side {
                    out.foot_contact[s] = true;
                }
            }
        }
    }
}
