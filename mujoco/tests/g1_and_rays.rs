//! Drives the real MuJoCo 4.0 library: the menagerie G1 and ray casting.
use lpnav_mujoco::{check_version, compare_versions, Data, MjError, Model, ObjType};
use std::path::PathBuf;

fn g1_dir() -> PathBuf {
    let base = std::env::var("LPNAV_ASSETS").unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/../.deps/assets").into());
    PathBuf::from(base).join("unitree_g1")
}

#[test]
fn library_matches_headers() {
    check_version().expect("runtime libmujoco must be 4.0.0");
    assert_eq!(lpnav_mujoco::library_version_string(), "4.0.0");
    let err = compare_versions(3_001_007, 4_000_000).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, MjError::Version { .. }));
    assert!(text.contains("scripts/setup.sh"), "error must say what to run: {text}");
}

#[test]
fn g1_compiles_to_mjb_reloads_and_stands_two_seconds() {
    let xml = g1_dir().join("scene.xml");
    let model = Model::from_xml(&xml).expect("load G1 scene.xml");
    assert_eq!(model.nu(), 29, "G1 has 29 actuated joints");
    let dir = tempfile::tempdir().unwrap();
    let mjb = dir.path().join("g1.mjb");
    model.save_mjb(&mjb).unwrap();
    let reloaded = Model::from_mjb(&mjb).unwrap();
    assert_eq!((reloaded.nq(), reloaded.nv(), reloaded.nu(), reloaded.ngeom()), (model.nq(), model.nv(), model.nu(), model.ngeom()));
    drop(model);

    let stand = reloaded.id(ObjType::Key, "stand").expect("stand keyframe");
    let pelvis = reloaded.id(ObjType::Body, "pelvis").expect("pelvis body");
    let mut data = Data::new(&reloaded);
    data.reset_keyframe(&reloaded, stand);
    // The keyframe's ctrl holds the position-actuator targets (kp = 500).
    let targets: Vec<f64> = data.ctrl().to_vec();
    assert!(targets.iter().any(|&t| t != 0.0));
    let steps = (2.0 / reloaded.timestep()).round() as usize;
    let mut min_z = f64::INFINITY;
    for _ in 0..steps {
        data.ctrl_mut().copy_from_slice(&targets);
        data.step(&reloaded);
        min_z = min_z.min(data.xpos(pelvis)[2]);
    }
    assert!((data.time() - 2.0).abs() < 1e-6);
    assert!(min_z > 0.7, "pelvis dropped to {min_z:.3} m");
    assert!(!data.diverged());
}

#[test]
fn corrupt_mjb_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.mjb");
    std::fs::write(&bad, b"definitely not a model").unwrap();
    let err = Model::from_mjb(&bad).unwrap_err().to_string();
    assert!(err.contains("bad.mjb") && err.contains("not a compiled MuJoCo"), "{err}");
    let err = Model::from_xml(dir.path().join("missing.xml")).unwrap_err().to_string();
    assert!(err.contains("missing.xml"), "{err}");
}

#[test]
fn xml_errors_carry_mujocos_message() {
    let dir = tempfile::tempdir().unwrap();
    let err = Model::from_xml_string("<mujoco><worldbody><geom type='box'/></worldbody></mujoco>", dir.path())
        .unwrap_err()
        .to_string();
    assert!(err.to_lowercase().contains("size"), "MuJoCo's complaint should come through: {err}");
}

const WALL: &str = r#"
<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" group="0"/>
    <geom name="wall" type="box" pos="2.0 0 1.0" size="0.05 1 1" group="0"/>
    <body name="robot" pos="0 0 1">
      <freejoint/>
      <geom name="torso" type="capsule" size="0.1 0.3" group="3"/>
    </body>
  </worldbody>
</mujoco>"#;

#[test]
fn multi_ray_agrees_with_ray_on_192_rays_and_cuts_off() {
    let dir = tempfile::tempdir().unwrap();
    let model = Model::from_xml_string(WALL, dir.path()).unwrap();
    let mut data = Data::new(&model);
    data.forward(&model);
    let robot = model.id(ObjType::Body, "robot").unwrap() as i32;
    let wall = model.id(ObjType::Geom, "wall").unwrap();
    let floor = model.id(ObjType::Geom, "floor").unwrap();
    let cutoff = 4.0;
    let origin = [0.0, 0.0, 1.0];
    // 3 groups x 8x8 zones fanned from -60..60 deg yaw and -40..+20 deg pitch:
    // some hit the wall, some the floor near and far, some nothing.
    let mut dirs = Vec::new();
    for g in 0..3 {
        for i in 0..8 {
            for j in 0..8 {
                let yaw = (-60.0 + 40.0 * g as f64 + 5.0 * j as f64).to_radians();
                let pitch = (-40.0 + 8.0 * i as f64).to_radians();
                dirs.extend_from_slice(&[pitch.cos() * yaw.cos(), pitch.cos() * yaw.sin(), pitch.sin()]);
            }
        }
    }
    assert_eq!(dirs.len(), 192 * 3);
    let mut dist = vec![0.0; 192];
    let mut geom = vec![0; 192];
    data.multi_ray(&model, origin, &dirs, None, true, robot, cutoff, &mut dist, &mut geom);
    let (mut wall_hits, mut floor_hits, mut misses) = (0, 0, 0);
    for k in 0..192 {
        let d = [dirs[3 * k], dirs[3 * k + 1], dirs[3 * k + 2]];
        let single = data.ray(&model, origin, d, None, true, robot).filter(|h| h.dist <= cutoff);
        match single {
            Some(h) => {
                assert_eq!(geom[k], h.geom as i32, "ray {k}");
                assert!((dist[k] - h.dist).abs() < 1e-9, "ray {k}: {} vs {}", dist[k], h.dist);
                assert!(dist[k] <= cutoff);
                if h.geom == wall {
                    wall_hits += 1;
                    // The wall face is at x = 1.95: distance = 1.95 / dx.
                    assert!((h.dist - 1.95 / d[0]).abs() < 1e-6, "ray {k}");
                } else {
                    assert_eq!(h.geom, floor);
                    floor_hits += 1;
                }
            }
            None => {
                assert_eq!((dist[k], geom[k]), (-1.0, -1), "ray {k} must be a miss");
                misses += 1;
            }
        }
    }
    assert!(wall_hits > 20 && floor_hits > 10 && misses > 10, "fan should see all three: {wall_hits} {floor_hits} {misses}");
    // A shallow ray hits the infinite floor far beyond the cutoff: a miss.
    let far = [(-5.0f64).to_radians().cos(), 0.0, (-5.0f64).to_radians().sin()];
    let back = [-far[0], 0.0, far[2]];
    let raw = data.ray(&model, origin, back, None, true, robot).expect("floor is infinite");
    assert!(raw.dist > cutoff);
    let mut d1 = [0.0];
    let mut g1 = [0];
    data.multi_ray(&model, origin, &back, None, true, robot, cutoff, &mut d1, &mut g1);
    assert_eq!((d1[0], g1[0]), (-1.0, -1));
    // Group masks: excluding group 0 sees nothing (the robot is group 3 and excluded anyway).
    let mut groups = [true; lpnav_mujoco::NGROUP];
    groups[0] = false;
    assert!(data.ray(&model, origin, [1.0, 0.0, 0.0], Some(&groups), true, robot).is_none());
}

#[test]
fn box_geoms_move_without_recompiling() {
    let dir = tempfile::tempdir().unwrap();
    let mut model = Model::from_xml_string(WALL, dir.path()).unwrap();
    let wall = model.id(ObjType::Geom, "wall").unwrap();
    model.set_box_geom(wall, [3.0, 0.0, 0.5], [0.1, 2.0, 0.5]);
    let robot = model.id(ObjType::Body, "robot").unwrap() as i32;
    let mut data = Data::new(&model);
    data.forward(&model);
    let hit = data.ray(&model, [0.0, 0.0, 0.3], [1.0, 0.0, 0.0], None, true, robot).unwrap();
    assert_eq!(hit.geom, wall);
    assert!((hit.dist - 2.9).abs() < 1e-9, "{}", hit.dist);
}

const MOCAP: &str = r#"
<mujoco>
  <worldbody>
    <body name="box" mocap="true" pos="10 10 0"><geom name="box" type="box" size="0.1 0.1 0.1"/></body>
  </worldbody>
</mujoco>"#;

#[test]
fn mocap_boxes_move_and_rotate_without_recompiling() {
    let dir = tempfile::tempdir().unwrap();
    let mut model = Model::from_xml_string(MOCAP, dir.path()).unwrap();
    let body = model.id(ObjType::Body, "box").unwrap();
    let geom = model.id(ObjType::Geom, "box").unwrap();
    // A 2 m x 0.2 m plank centred 3 m ahead, turned 90 degrees: seen end-on.
    model.set_mocap_box(body, geom, [3.0, 0.0, 0.5], std::f64::consts::FRAC_PI_2, [1.0, 0.1, 0.5]);
    let mut data = Data::new(&model);
    data.reset(&model);
    data.forward(&model);
    let hit = data.ray(&model, [0.0, 0.0, 0.5], [1.0, 0.0, 0.0], None, true, -1).unwrap();
    assert!((hit.dist - 2.9).abs() < 1e-9, "rotated plank face at 2.9 m, got {}", hit.dist);
    // A live Data moves it through the mocap pose: 1 m further, unturned.
    data.set_mocap_pose(&model, body, [4.0, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0]);
    data.forward(&model);
    let hit = data.ray(&model, [0.0, 0.0, 0.5], [1.0, 0.0, 0.0], None, true, -1).unwrap();
    assert!((hit.dist - 3.0).abs() < 1e-9, "{}", hit.dist);
    data.set_mocap_pose(&model, body, [3.0, 0.0, 0.5], [std::f64::consts::FRAC_PI_4.cos(), 0.0, 0.0, std::f64::consts::FRAC_PI_4.sin()]);
    data.forward(&model);
    // Turned, the plank spans y = +-1 m: a ray 0.5 m to the side still hits
    // (it would miss the unturned plank), one 1.2 m to the side misses.
    let side = data.ray(&model, [0.0, 0.5, 0.5], [1.0, 0.0, 0.0], None, true, -1).unwrap();
    assert!((side.dist - 2.9).abs() < 1e-9);
    assert!(data.ray(&model, [0.0, 1.2, 0.5], [1.0, 0.0, 0.0], None, true, -1).is_none());
}

#[test]
fn threads_saving_one_compiled_model_at_once_all_succeed() {
    // Test threads of one process compile and cache the same scene at once
    // (CI run of 2026-12-17: one of them failed with "No such file").
    let model = std::sync::Arc::new(Model::from_xml(g1_dir().join("scene.xml")).expect("load G1 scene.xml"));
    let dir = tempfile::tempdir().unwrap();
    let mjb = dir.path().join("shared.mjb");
    let results: Vec<Result<(), String>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..8)
            .map(|_| {
                let (model, mjb) = (model.clone(), mjb.clone());
                s.spawn(move || (0..5).try_for_each(|_| model.save_mjb(&mjb).map_err(|e| e.to_string())))
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("saving thread panicked")).collect()
    });
    for r in &results {
        assert!(r.is_ok(), "{r:?}");
    }
    let reloaded = Model::from_mjb(&mjb).expect("the file left behind is a whole model");
    assert_eq!(reloaded.nu(), model.nu());
    let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().filter_map(|e| e.ok()).map(|e| e.file_name()).collect();
    assert_eq!(leftovers.len(), 1, "no temp files left behind: {leftovers:?}");
}
