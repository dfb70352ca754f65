//! The joint mirror table against the MJCF: mirroring a random pose with
//! the table puts every body where the reflection of the original pose
//! puts its twin (forward kinematics of the real model), the nominal pose
//! is its own mirror image, and the table is an involution.
use lpnav_mujoco::{Data, ObjType};
use lpnav_sim::robot::{RobotConfig, G1};
use lpnav_sim::scene;
use lpnav_sim::symmetry::{twin_name as twin, JointMirror};
use rand::{Rng, SeedableRng};

#[test]
fn the_mirror_table_maps_a_pose_onto_the_reflection_of_its_twin() {
    let base = scene::load_training_model(16, &std::env::temp_dir().join("lpnav-test-cache")).unwrap();
    let mut model = base.try_clone().unwrap();
    let g1 = G1::configure(&mut model, &RobotConfig::default()).unwrap();
    let mirror = JointMirror::from_model(&model, &g1).unwrap();
    let index = |n: &str| g1.joint_names.iter().position(|j| j == n).unwrap();
    for (joint, sign) in [("left_hip_pitch_joint", 1.0), ("left_hip_roll_joint", -1.0), ("left_hip_yaw_joint", -1.0), ("waist_yaw_joint", -1.0), ("waist_pitch_joint", 1.0), ("left_elbow_joint", 1.0)] {
        let i = index(joint);
        assert_eq!((g1.joint_names[mirror.source[i]].clone(), mirror.sign[i]), (twin(joint), sign), "{joint}");
    }
    let q0: Vec<f32> = g1.q0.iter().map(|&q| q as f32).collect();
    assert_eq!(mirror.apply(&q0), q0, "the nominal pose is symmetric, so q - q0 mirrors with the same table");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let q: Vec<f32> = q0.iter().map(|q| q + rng.random_range(-0.3..0.3)).collect();
    assert_eq!(mirror.apply(&mirror.apply(&q)), q, "mirroring twice is the identity");

    // Forward kinematics of q and of its mirror image, base at the origin.
    let pose = |joints: &[f32]| {
        let mut data = Data::new(&model);
        g1.reset_pose(&model, &mut data, 0.0, 0.0, 0.0);
        for (k, &adr) in g1.qpos_adr.iter().enumerate() {
            data.qpos_mut()[adr] = joints[k] as f64;
        }
        data.forward(&model);
        data
    };
    let (a, b) = (pose(&q), pose(&mirror.apply(&q)));
    let mut checked = 0;
    for body in 1..model.nbody() {
        if model.body_mocapid()[body] >= 0 {
            continue; // the obstacle pool, not the robot
        }
        let Some(name) = model.name(ObjType::Body, body) else { continue };
        let Some(other) = model.id(ObjType::Body, &twin(&name)) else { continue };
        let (p, m) = (a.xpos(body), b.xpos(other));
        let reflected = [p[0], -p[1], p[2]];
        let err = (0..3).map(|k| (reflected[k] - m[k]).abs()).fold(0.0, f64::max);
        assert!(err < 1e-5, "{name}: reflected {reflected:?}, mirrored twin `{}` at {m:?} ({err} m)", twin(&name));
        checked += 1;
    }
    assert!(checked >= 29, "every linked body compared: {checked}");
}

/// The observation of the mirrored robot (every joint, the base pose and
/// velocities reflected, rays cast against the floor) is the mirror table
/// applied to the observation of the original: the table augmentation
/// trusts, checked against MuJoCo rather than against itself.
#[test]
fn the_observation_mirror_is_the_observation_of_the_mirrored_robot() {
    use lpnav_nav::raygrid::{RayGeometry, RayMounts, RaycastGrid};
    use lpnav_proto::messages::Command;
    use lpnav_sim::obs::{self, BackboneInputs};
    use lpnav_sim::state::RobotState;
    use lpnav_sim::symmetry::ObsMirror;
    use lpnav_sim::tof::TofCaster;

    let base = scene::load_training_model(16, &std::env::temp_dir().join("lpnav-test-cache")).unwrap();
    let mut model = base.try_clone().unwrap();
    let g1 = G1::configure(&mut model, &RobotConfig::default()).unwrap();
    let geometry = RayGeometry::new(&RaycastGrid::default(), &RayMounts::default());
    let mirror = ObsMirror::new(&model, &g1, &geometry).unwrap();
    assert_eq!(mirror.actor.len(), obs::backbone_actor().dim());
    assert_eq!(mirror.critic.len(), obs::backbone_critic().dim());
    assert_eq!(mirror.action.len(), 29);
    assert!(mirror.actor.is_involution() && mirror.critic.is_involution() && mirror.action.is_involution());
    // The critic starts with the actor's terms, mirrored alike.
    assert_eq!(&mirror.critic.source[..mirror.actor.len()], &mirror.actor.source[..]);

    let caster = TofCaster::from_geometry(&geometry, 4.0).with_floor(true);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let joints: Vec<f32> = g1.q0.iter().map(|&q| q as f32 + rng.random_range(-0.3..0.3)).collect();
    let joint_vel: Vec<f32> = (0..29).map(|_| rng.random_range(-2.0..2.0)).collect();
    let base_vel: Vec<f64> = (0..6).map(|_| rng.random_range(-1.0..1.0)).collect();
    let last_action: Vec<f32> = (0..29).map(|_| rng.random_range(-1.0..1.0)).collect();
    // Rolled 9 deg and pitched 6 deg, yawed 25 deg: the left and right
    // groups see the floor at different ranges, the front one off-centre.
    let attitude = {
        let (roll, pitch, yaw) = (9f64.to_radians(), 6f64.to_radians(), 25f64.to_radians());
        let q = |angle: f64, axis: [f64; 3]| {
            let (s, c) = (0.5 * angle).sin_cos();
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(c, s * axis[0], s * axis[1], s * axis[2]))
        };
        q(yaw, [0.0, 0.0, 1.0]) * q(pitch, [0.0, 1.0, 0.0]) * q(roll, [1.0, 0.0, 0.0])
    };

    // One robot state -> (o_ll, the rays in it).
    let observe = |mirrored: bool| -> Vec<f32> {
        let mut data = Data::new(&model);
        g1.reset_pose(&model, &mut data, 0.0, 0.0, 0.0);
        let s = if mirrored { -1.0 } else { 1.0 };
        let q = attitude.quaternion();
        let qpos = data.qpos_mut();
        qpos[..7].copy_from_slice(&[0.4, s * 0.3, 0.85, q.w, s * q.i, q.j, s * q.k]);
        let joints = if mirrored { mirror.action.apply(&joints) } else { joints.clone() };
        for (k, &adr) in g1.qpos_adr.iter().enumerate() {
            qpos[adr] = joints[k] as f64;
        }
        let qvel = data.qvel_mut();
        // Free joint: linear velocity in the world frame (polar: y flips),
        // angular in the body frame (axial: x and z flip).
        qvel[..6].copy_from_slice(&[base_vel[0], s * base_vel[1], base_vel[2], s * base_vel[3], base_vel[4], s * base_vel[5]]);
        let joint_vel = if mirrored { mirror.action.apply(&joint_vel) } else { joint_vel.clone() };
        for (k, &adr) in g1.dof_adr.iter().enumerate() {
            qvel[adr] = joint_vel[k] as f64;
        }
        data.forward(&model);
        let mut state = RobotState::default();
        RobotState::read(&model, &data, &g1, &mut state);
        let mut rays = vec![0.0f32; 192];
        caster.cast(&model, &data, state.base_pos, &state.base_rot, &[], &[], &mut rays);
        // Metres (inf = no return) -> the observation's [0, 1], 1 = none.
        rays.iter_mut().for_each(|r| *r = (*r / 4.0).min(1.0));
        let action = if mirrored { mirror.action.apply(&last_action) } else { last_action.clone() };
        let phase = 1.3 + if mirrored { std::f32::consts::PI } else { 0.0 };
        let inputs = BackboneInputs {
            ang_vel_body: state.ang_vel_body,
            projected_gravity: state.projected_gravity,
            command: Command { dpsi: s as f32 * 0.4, speed: 0.6 },
            joint_pos: &state.joint_pos,
            q0: &g1.q0,
            joint_vel: &state.joint_vel,
            last_action: &action,
            gait_phase: phase,
            rays: &rays,
        };
        let mut out = vec![0.0f32; obs::BACKBONE_ACTOR_DIM];
        obs::write_backbone_actor(&inputs, &mut out);
        out
    };
    let (original, of_mirrored) = (observe(false), observe(true));
    let predicted = mirror.actor.apply(&original);
    let layout = obs::backbone_actor();
    let mut floor_returns = 0;
    for term in &layout.terms {
        let (at, n) = layout.span(term.name).unwrap();
        for i in at..at + n {
            let err = (predicted[i] - of_mirrored[i]).abs();
            assert!(err < 1e-4, "{} [{}]: mirror table {} vs the mirrored robot {}", term.name, i - at, predicted[i], of_mirrored[i]);
        }
        if term.name.starts_with("rays_") {
            floor_returns += original[at..at + n].iter().filter(|&&r| r < 1.0).count();
        }
    }
    // The check saw something: floor returns in the rays, and they are not
    // left-right symmetric on their own (else any ray table would pass).
    assert!(floor_returns >= 24, "{floor_returns} floor returns");
    let (left, right) = (layout.span("rays_left").unwrap().0, layout.span("rays_right").unwrap().0);
    assert_ne!(original[left..left + 64], original[right..right + 64], "a rolled robot's side groups differ");
}
