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
