//! The training model on the real MuJoCo: PD tracking and standing/falling.
use lpnav_mujoco::{Data, Model};
use lpnav_sim::robot::{GainPreset, RobotConfig, G1};
use lpnav_sim::scene;

fn model(cfg: &RobotConfig) -> (Model, G1) {
    let dir = tempfile::tempdir().unwrap();
    let mut m = scene::load_training_model(8, dir.path()).expect("training model");
    m.set_timestep(0.005);
    let g1 = G1::configure(&mut m, cfg).unwrap();
    (m, g1)
}

#[test]
fn training_model_is_mesh_free_and_has_the_pool() {
    let (m, g1) = model(&RobotConfig::default());
    assert_eq!(m.nu(), 29);
    assert!(m.id(lpnav_mujoco::ObjType::Geom, "obstacle_07").is_some());
    assert!(m.id(lpnav_mujoco::ObjType::Geom, "obstacle_08").is_none());
    assert!(m.raw().nmesh == 0, "training model must not load meshes");
    assert!(g1.collider_geoms.len() > 20);
    assert_eq!(g1.foot_geoms[0].len(), 8, "the foot box, three capsules and four parked corner spheres");
    // mjlab's gains: hip pitch 40.2/2.6, knee 99.1/6.3, ankle 28.5/1.8.
    let idx = |n: &str| g1.joint_names.iter().position(|j| j == n).unwrap();
    for (joint, kp, kd) in [("left_hip_pitch_joint", 40.2, 2.6), ("left_knee_joint", 99.1, 6.3), ("right_ankle_pitch_joint", 28.5, 1.8)] {
        let i = idx(joint);
        assert!((g1.kp[i] - kp).abs() < 0.1 && (g1.kd[i] - kd).abs() < 0.1, "{joint}: {} {}", g1.kp[i], g1.kd[i]);
        assert!((g1.action_scale[i] - 0.25 * g1.effort_limit[i] / g1.kp[i]).abs() < 1e-12);
    }
}

#[test]
fn pd_tracks_step_targets_with_the_base_held() {
    let (m, g1) = model(&RobotConfig::default());
    let mut d = Data::new(&m);
    g1.reset_pose(&m, &mut d, 0.0, 0.0, 0.0);
    // Hold the floating base in the air so only the PD loop acts.
    let action: Vec<f32> = (0..29).map(|i| if i % 2 == 0 { 0.6 } else { -0.6 }).collect();
    let mut targets = vec![0.0; 29];
    g1.targets(&action, &mut targets);
    for _ in 0..400 {
        d.ctrl_mut().copy_from_slice(&targets);
        let q = d.qpos_mut();
        q[0..7].copy_from_slice(&[0.0, 0.0, 1.5, 1.0, 0.0, 0.0, 0.0]);
        d.qvel_mut()[0..6].fill(0.0);
        d.step(&m);
    }
    for i in 0..29 {
        let q = d.qpos()[g1.qpos_adr[i]];
        let lo = g1.limits[i][0];
        let hi = g1.limits[i][1];
        let want = targets[i].clamp(lo, hi);
        // Gravity on the soft gains leaves a steady-state error: allow 25% of the step.
        let tol = 0.25 * (targets[i] - g1.q0[i]).abs() + 0.02;
        assert!((q - want).abs() < tol, "{}: q {q:.3} target {want:.3} (tol {tol:.3})", g1.joint_names[i]);
    }
}

fn pelvis_height_after(cfg: &RobotConfig, seconds: f64) -> (f64, f64) {
    let (m, g1) = model(cfg);
    let mut d = Data::new(&m);
    g1.reset_pose(&m, &mut d, 0.0, 0.0, 0.0);
    let zero = vec![0.0f32; 29];
    let mut targets = vec![0.0; 29];
    g1.targets(&zero, &mut targets);
    let mut min_z = f64::INFINITY;
    let mut fell_at = f64::INFINITY;
    for _ in 0..(seconds / 0.005) as usize {
        d.ctrl_mut().copy_from_slice(&targets);
        d.step(&m);
        let z = d.xpos(g1.pelvis)[2];
        min_z = min_z.min(z);
        if z < 0.5 && fell_at.is_infinite() {
            fell_at = d.time();
        }
    }
    (min_z, fell_at)
}

#[test]
fn soft_gains_without_a_policy_fall_stiff_gains_stand() {
    let (_, fell_at) = pelvis_height_after(&RobotConfig::default(), 5.0);
    assert!(fell_at < 5.0, "with mjlab's soft gains and no policy the G1 should fall within 5 s");
    let stiff = RobotConfig { gains: GainPreset::Uniform { kp: 500.0, kd: 10.0 }, ..Default::default() };
    let (min_z, _) = pelvis_height_after(&stiff, 5.0);
    assert!(min_z > 0.7, "stiff gains should hold the pose for 5 s, pelvis reached {min_z:.3}");
}
