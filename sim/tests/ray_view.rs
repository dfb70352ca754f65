//! What the ToF groups see of the floor and of the robot itself (issue 13
//! §3), on the real MuJoCo G1 standing and pitched 10 deg forward: the
//! floor returns as a real sensor would, the obstacle view (what the safety
//! filter and the route gate read) drops exactly those returns, a low box
//! stays an obstacle, and no zone of the configured mounts sees the robot's
//! own body.
use lpnav_mujoco::{Data, Model, NGROUP};
use lpnav_nav::raygrid::{obstacle_frame, rotation_from_row_major as rotation, RayFrame, RayGeometry};
use nalgebra::Vector3;
use lpnav_nav::safety::SafetyFilter;
use lpnav_proto::layout::BoxObstacle;
use lpnav_proto::messages::Command;
use lpnav_sim::env::EnvConfig;
use lpnav_sim::robot::{GainPreset, RobotConfig, G1};
use lpnav_sim::scene;
use lpnav_sim::tof::TofCaster;

const PITCHES_DEG: [f64; 2] = [0.0, 10.0];

/// The training model with the G1 at its nominal pose, pitched forward by
/// `pitch_deg` about the pelvis (positive = nose down).
fn posed(pitch_deg: f64) -> (Model, Data, G1) {
    let base = scene::load_training_model(16, &std::env::temp_dir().join("lpnav-test-cache")).unwrap();
    let mut model = base.try_clone().unwrap();
    let robot = RobotConfig { gains: GainPreset::Uniform { kp: 500.0, kd: 10.0 }, ..Default::default() };
    let g1 = G1::configure(&mut model, &robot).unwrap();
    let mut data = Data::new(&model);
    g1.reset_pose(&model, &mut data, 0.0, 0.0, 0.0);
    let (s, c) = (pitch_deg.to_radians() / 2.0).sin_cos();
    data.qpos_mut()[3..7].copy_from_slice(&[c, 0.0, s, 0.0]);
    data.forward(&model);
    (model, data, g1)
}

#[test]
fn standing_and_pitched_the_rays_see_the_floor_and_the_filter_does_not_brake_for_it() {
    let cfg = EnvConfig::default();
    let sensors = &cfg.nav.sensors;
    assert!(sensors.floor.returns, "training casts against the floor by default");
    let geometry = RayGeometry::new(&sensors.grid, &sensors.mounts);
    let range = sensors.grid.range_m;
    let caster = TofCaster::from_geometry(&geometry, range).with_floor(true);
    let filter = SafetyFilter::new(cfg.nav.safety.clone(), &sensors.grid).unwrap();
    let walk = Command { dpsi: 0.0, speed: 1.0 };
    let mut floor_zones = vec![];
    for pitch in PITCHES_DEG {
        let (model, data, g1) = posed(pitch);
        let (pos, rot) = (data.xpos(g1.pelvis), data.xmat(g1.pelvis));
        let mut metres: RayFrame = [f32::INFINITY; 192];
        caster.cast(&model, &data, pos, &rot, &[], &[], &mut metres);
        // The fast analytic floor equals MuJoCo's own mj_ray against the floor plane.
        let mut reference: RayFrame = [f32::INFINITY; 192];
        caster.cast_reference(&model, &data, pos, &rot, &mut reference);
        for z in 0..192 {
            let (a, b) = (metres[z], reference[z]);
            assert!((a.is_infinite() && b.is_infinite()) || (a - b).abs() < 1e-4, "pitch {pitch} zone {z}: {a} vs mj_ray {b}");
        }
        let rays: RayFrame = metres.map(|d| sensors.grid.normalise(d));
        let seen: Vec<usize> = (0..192).filter(|&z| rays[z] < 1.0).collect();
        // Only lower rows can meet the floor, and the bottom front row does,
        // near the 2.9 m the mount height predicts (less when pitched).
        assert!(seen.iter().all(|&z| (z % 64) / 8 >= 4), "pitch {pitch}: an upper row sees the floor: {seen:?}");
        let bottom_front = rays[7 * 8 + 3] * range;
        assert!(bottom_front > 1.5 && bottom_front < 3.1, "pitch {pitch}: bottom front row at {bottom_front} m");
        // The obstacle view drops all of it: the filter lets the command through.
        let floor_m = geometry.floor_ranges(pos[2] as f32, &rotation(&rot), range);
        let obstacles = obstacle_frame(&rays, &floor_m, &sensors.grid, sensors.floor.tolerance_fraction);
        assert!(obstacles.iter().all(|&r| r == 1.0), "pitch {pitch}: floor left in the obstacle view");
        let (cmd, state) = filter.filter(walk, &obstacles);
        assert!(!state.braking && (cmd.speed - 1.0).abs() < 1e-6, "pitch {pitch}: the filter braked for the floor: {state:?}");
        // Read raw, the floor would have capped the speed: what the view prevents.
        let (_, raw_state) = filter.filter(walk, &rays);
        assert!(raw_state.front_clearance < range, "pitch {pitch}: {raw_state:?}");
        floor_zones.push(seen.len());
    }
    assert!(floor_zones[1] > floor_zones[0], "pitching forward shows more floor: {floor_zones:?}");
}

#[test]
fn a_low_box_ahead_stays_an_obstacle_in_the_floor_free_view() {
    let cfg = EnvConfig::default();
    let sensors = &cfg.nav.sensors;
    let geometry = RayGeometry::new(&sensors.grid, &sensors.mounts);
    let range = sensors.grid.range_m;
    let filter = SafetyFilter::new(cfg.nav.safety.clone(), &sensors.grid).unwrap();
    for pitch in PITCHES_DEG {
        let (_, data, g1) = posed(pitch);
        let (pos, rot) = (data.xpos(g1.pelvis), rotation(&data.xmat(g1.pelvis)));
        let base = Vector3::new(pos[0], pos[1], pos[2]).cast::<f32>();
        // An 0.8 m box (the indoor layouts' low obstacles) 1.2 m ahead of the pelvis.
        let low_box = BoxObstacle::aabb([base.x + 1.2 + 0.25, base.y], [0.25, 1.0], 0.8);
        let mut metres: RayFrame = [f32::INFINITY; 192];
        geometry.cast_frame(base, &rot, &[low_box], range, true, &mut metres);
        let rays: RayFrame = metres.map(|d| sensors.grid.normalise(d));
        let floor_m = geometry.floor_ranges(base.z, &rot, range);
        let obstacles = obstacle_frame(&rays, &floor_m, &sensors.grid, sensors.floor.tolerance_fraction);
        let front = &obstacles[..64];
        let nearest = front.iter().copied().fold(1.0f32, f32::min) * range;
        assert!((1.05..1.6).contains(&nearest), "pitch {pitch}: nearest front obstacle at {nearest} m");
        let (_, state) = filter.filter(Command { dpsi: 0.0, speed: 2.0 }, &obstacles);
        assert!(state.braking, "pitch {pitch}: the box must slow the command: {state:?}");
    }
}

#[test]
fn no_zone_of_the_configured_mounts_sees_the_robot_itself() {
    let cfg = EnvConfig::default();
    let sensors = &cfg.nav.sensors;
    let geometry = RayGeometry::new(&sensors.grid, &sensors.mounts);
    // Robot colliders live in geom groups 3 and 4 (scene.rs).
    let mut robot_groups = [false; NGROUP];
    robot_groups[3] = true;
    robot_groups[4] = true;
    for pitch in PITCHES_DEG {
        let (model, data, g1) = posed(pitch);
        let (p, r) = (Vector3::from(data.xpos(g1.pelvis)), nalgebra::Matrix3::from_row_slice(&data.xmat(g1.pelvis)));
        // In f64, as mj_ray takes them.
        let to_world = |v: &Vector3<f32>| r * v.cast::<f64>();
        for (g, origin_base) in geometry.origins_base.iter().enumerate() {
            let origin: [f64; 3] = (p + to_world(origin_base)).into();
            for z in 0..64 {
                let dir: [f64; 3] = to_world(&geometry.dirs_base[64 * g + z]).into();
                let hit = data.ray(&model, origin, dir, Some(&robot_groups), false, -1);
                if let Some(hit) = hit.filter(|h| h.dist <= f64::from(sensors.grid.range_m)) {
                    let body = model.geom_bodyid()[hit.geom] as usize;
                    let name = model.name(lpnav_mujoco::ObjType::Body, body).unwrap_or_default();
                    panic!("pitch {pitch}: group {g} zone {z} sees the robot's {name} at {:.3} m", hit.dist);
                }
            }
        }
    }
}

