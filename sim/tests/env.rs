//! The batched G1 env on the real MuJoCo: rays, terminations, safety filter,
//! determinism.
use lpnav_mujoco::Model;
use lpnav_nav::raygrid::RayGeometry;
const RAY_ZONES_PER_GROUP: usize = lpnav_proto::messages::RAY_ZONES;
use lpnav_proto::layout::{BoxObstacle, LayoutFamily};
use lpnav_sim::env::{Driver, EnvConfig, G1Env, VecEnv};
use lpnav_sim::robot::GainPreset;
use lpnav_sim::scene;
use std::sync::OnceLock;

fn base() -> &'static Model {
    static M: OnceLock<Model> = OnceLock::new();
    M.get_or_init(|| scene::load_training_model(16, &std::env::temp_dir().join("lpnav-test-cache")).unwrap())
}

fn stiff() -> EnvConfig {
    let mut cfg = EnvConfig::default();
    cfg.robot.gains = GainPreset::Uniform { kp: 500.0, kd: 10.0 };
    cfg
}

/// A single wall 2 m ahead of the spawn, perpendicular to the heading.
fn wall_env(cfg: &mut EnvConfig, distance: f32) -> G1Env {
    cfg.family = LayoutFamily::OpenWall;
    cfg.layouts.wall_distance = [distance, distance];
    cfg.layouts.wall_offset = [0.0, 0.0];
    cfg.layouts.wall_length = [6.0, 6.0];
    cfg.driver = Driver::GoalSeeking;
    G1Env::new(base(), cfg, 0).unwrap()
}

#[test]
fn front_rays_hit_a_known_wall_where_geometry_says() {
    let mut cfg = stiff();
    let mut env = wall_env(&mut cfg, 2.0);
    let zero = [0.0f32; 29];
    env.step(&zero).unwrap(); // first step takes a fresh reading
    let layout = env.layout().clone();
    let wall: BoxObstacle = layout.obstacles[0];
    let face = wall.center[0] - wall.half_extents[0];
    assert!((face - 2.0).abs() < 1e-5);
    let geo = RayGeometry::new(&cfg.nav.sensors.grid, &cfg.nav.sensors.mounts);
    let s = env.state();
    let rot = s.base_rot;
    let range = cfg.nav.sensors.grid.range_m;
    let rays = *env.obstacle_rays();
    let mut checked = 0;
    for z in 0..RAY_ZONES_PER_GROUP {
        let d = geo.dirs_base[z];
        let o = geo.origins_base[0];
        // Base frame -> world with the pelvis rotation (row-major).
        let w = |v| lpnav_nav::raygrid::rotation_from_row_major(&rot) * v;
        let (dw, ow) = (w(d), w(o));
        let origin_x = s.base_pos[0] as f32 + ow[0];
        let origin_z = s.base_pos[2] as f32 + ow[2];
        let t = (face - origin_x) / dw[0];
        let hit_z = origin_z + t * dw[2];
        let expected = if t <= range && hit_z > 0.0 && hit_z < wall.height { t / range } else { 1.0 };
        assert!((rays[z] - expected).abs() < 2e-3, "zone {z}: got {} expected {expected}", rays[z]);
        checked += (expected < 1.0) as usize;
    }
    assert!(checked > 40, "most front zones should see the wall ({checked})");
    // Zone 0 is the top-left one: it points up and to the left.
    let d0 = geo.dirs_base[0];
    assert!(d0[1] > 0.0 && d0[2] > 0.0, "zone (0,0) = top-left, got {d0:?}");
    // FOV edge: outermost zone centres sit 45/2 - 45/16 deg off axis.
    let edge = (d0[1] / d0[0]).atan().to_degrees();
    assert!((edge - (22.5 - 45.0 / 16.0)).abs() < 0.05, "{edge}");
    // Side groups see nothing (no side walls in this layout).
    assert!(rays[64..].iter().all(|&r| r == 1.0));
}

#[test]
fn mujoco_rays_agree_with_the_analytic_box_caster() {
    let mut cfg = stiff();
    cfg.family = LayoutFamily::Indoor;
    for seed in 0..5 {
        cfg.seed = seed;
        let mut env = G1Env::new(base(), &cfg, 0).unwrap();
        env.step(&[0.0; 29]).unwrap();
        let geo = RayGeometry::new(&cfg.nav.sensors.grid, &cfg.nav.sensors.mounts);
        let s = env.state();
        let rot = lpnav_nav::raygrid::rotation_from_row_major(&s.base_rot);
        let mut analytic = [0f32; 192];
        geo.cast_frame(nalgebra::Vector3::from(s.base_pos).cast::<f32>(), &rot, &env.layout().obstacles, cfg.nav.sensors.grid.range_m, cfg.nav.sensors.floor.returns, &mut analytic);
        let range = cfg.nav.sensors.grid.range_m;
        let mut hits = 0;
        for i in 0..192 {
            let want = if analytic[i].is_finite() && analytic[i] <= range { analytic[i] / range } else { 1.0 };
            assert!((env.rays()[i] - want).abs() < 1e-3, "seed {seed} zone {i}: mujoco {} analytic {want}", env.rays()[i]);
            hits += (want < 1.0) as usize;
        }
        assert!(hits > 0, "indoor rooms are visible from the spawn");
    }
}

#[test]
fn rays_update_at_12_hz_with_sample_and_hold() {
    let mut cfg = stiff();
    let mut env = wall_env(&mut cfg, 3.0);
    let mut fresh = 0;
    let mut prev = *env.rays();
    let mut gaps = vec![];
    let mut last = 0;
    // Sway the arms so the rays change every reading.
    for k in 1..=50 {
        let mut a = [0.0f32; 29];
        a[15] = (k as f32 * 0.7).sin();
        env.step(&a).unwrap();
        if *env.rays() != prev {
            fresh += 1;
            gaps.push(k - last);
            last = k;
            prev = *env.rays();
        }
    }
    assert!((11..=12).contains(&fresh), "50 policy steps (1 s) should see 12 readings, saw {fresh}");
    assert!(gaps[1..].iter().all(|&g| g == 4 || g == 5), "readings 4-5 steps apart: {gaps:?}");
}

#[test]
fn soft_gains_fall_terminates_and_reset_restores_the_nominal_pose() {
    let cfg = EnvConfig::default();
    let mut env = G1Env::new(base(), &cfg, 0).unwrap();
    let q0: Vec<f64> = env.state().joint_pos.clone();
    let mut ended = None;
    for k in 0..250 {
        let info = env.step(&[0.0; 29]).unwrap();
        if info.done {
            ended = Some((k, info, env.take_finished().unwrap()));
            break;
        }
    }
    let (k, info, ep) = ended.expect("an uncontrolled G1 on soft gains falls within 5 s");
    assert!(!info.timeout, "a fall is not a time-out");
    assert_eq!(ep.summary.end, lpnav_proto::messages::EpisodeEnd::Fall);
    assert!(ep.summary.total_reward < -1.0, "is_terminated penalty applies: {}", ep.summary.total_reward);
    assert!(k > 10, "it should not fall instantly");
    let s = env.state();
    assert!((s.base_pos[2] - 0.78).abs() < 0.02, "reset puts the base back at 0.78 m");
    for (a, b) in s.joint_pos.iter().zip(&q0) {
        assert!((a - b).abs() < 1e-6);
    }
}

#[test]
fn stiff_gains_stand_five_seconds_and_time_out_is_bootstrappable() {
    let mut cfg = stiff();
    cfg.nav.termination.time_limit_s = 5.0;
    let mut env = G1Env::new(base(), &cfg, 0).unwrap();
    for k in 0..250 {
        let info = env.step(&[0.0; 29]).unwrap();
        if k < 249 {
            assert!(!info.done, "fell at step {k}");
        } else {
            assert!(info.done && info.timeout, "5 s limit ends the episode as a time-out");
        }
    }
    // The critic observation of the time-out state was kept for bootstrapping.
    assert!(env.terminal_critic_obs.iter().any(|&v| v != 0.0));
}

#[test]
fn safety_filter_brakes_before_a_wall() {
    let mut caps = vec![];
    for d in [0.5f32, 0.8, 1.2] {
        let mut cfg = stiff();
        let mut env = wall_env(&mut cfg, d);
        env.step(&[0.0; 29]).unwrap();
        let (raw, filtered, state) = env.command();
        assert!(raw.speed >= 0.5, "R1 asks to walk at the commanded speed");
        assert!(state.braking && filtered.speed < raw.speed, "{d} m from a wall the filter must brake: {filtered:?} {state:?}");
        assert_eq!(filtered.speed, state.speed_cap);
        caps.push(state.speed_cap);
    }
    assert!(caps[0] < 0.1, "half a metre from the wall the robot is stopped: {caps:?}");
    assert!(caps[0] < caps[1] && caps[1] < caps[2], "the cap falls as the wall nears: {caps:?}");
    let mut far = stiff();
    let mut env = wall_env(&mut far, 3.9);
    env.step(&[0.0; 29]).unwrap();
    let (raw, filtered, state) = env.command();
    assert!(!state.braking && filtered.speed == raw.speed, "4 m away nothing brakes: {state:?}");
}

#[test]
fn same_seed_same_rollout() {
    let mut cfg = EnvConfig::default();
    cfg.family = LayoutFamily::Indoor;
    cfg.seed = 42;
    let run = || {
        let mut v = VecEnv::new(base(), &cfg, 3).unwrap();
        let mut trace = vec![];
        for k in 0..60 {
            let a: Vec<f32> = (0..87).map(|i| ((i * 7 + k) as f32 * 0.1).sin() * 0.5).collect();
            v.step(&a).unwrap();
            trace.extend_from_slice(&v.obs);
            trace.extend_from_slice(&v.rewards);
        }
        trace
    };
    let (a, b) = (run(), run());
    assert_eq!(a.len(), b.len());
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "rollouts differ");
    assert!(a.iter().all(|v| v.is_finite()));
}

#[test]
fn fast_ray_path_equals_mj_ray_over_the_obstacle_group() {
    let mut cfg = stiff();
    for family in [LayoutFamily::Indoor, LayoutFamily::OpenWall] {
        cfg.family = family;
        for seed in 0..4 {
            cfg.seed = seed;
            let mut env = G1Env::new(base(), &cfg, 0).unwrap();
            env.step(&[0.0; 29]).unwrap();
            let s = env.state();
            let (caster, geoms) = env.tof();
            let (mut fast, mut reference) = ([0f32; 192], [0f32; 192]);
            caster.cast(env.model(), env.data(), s.base_pos, &s.base_rot, &env.layout().obstacles, geoms, &mut fast);
            caster.cast_reference(env.model(), env.data(), s.base_pos, &s.base_rot, &mut reference);
            for i in 0..192 {
                let same = (fast[i].is_infinite() && reference[i].is_infinite()) || (fast[i] - reference[i]).abs() < 1e-6;
                assert!(same, "{family:?} seed {seed} zone {i}: fast {} vs mj_ray {}", fast[i], reference[i]);
            }
        }
    }
}

/// Stage 2's driver: with a wall across the direct route the A-star
/// teacher (waypoint-only: the route through intermediate waypoints) heads
/// for the way around it, where R1 heads straight at the goal behind it;
/// the env's command is, step for step, what the teacher computes from the
/// env's pose and obstacle rays.
#[test]
fn the_teacher_driver_steers_around_a_wall_that_r1_walks_into() {
    let mut r1_cfg = stiff();
    let mut r1 = wall_env(&mut r1_cfg, 2.0);
    let mut cfg = stiff();
    cfg.family = LayoutFamily::OpenWall;
    cfg.layouts = r1_cfg.layouts.clone();
    cfg.driver = Driver::Teacher;
    cfg.teacher.mode = lpnav_teacher::TeacherMode::WaypointOnly;
    let mut env = G1Env::new(base(), &cfg, 0).unwrap();
    assert_eq!(env.layout(), r1.layout(), "the same wall");
    // A twin of the env's teacher, fed the same inputs from the reset on.
    let mut twin = lpnav_teacher::Teacher::new(cfg.teacher.clone(), env.layout()).unwrap();
    let mut twin_step = |env: &G1Env| {
        let rays = env.obstacle_rays().to_vec();
        let input = lpnav_teacher::TeacherInput::from_stacked(env.pose(), &rays, env.layout().goal, None).unwrap();
        twin.step(&input).unwrap()
    };
    let mut out = twin_step(&env);
    assert_eq!(env.command().0.dpsi, out.heading_command, "at reset");
    let mut deviations = vec![];
    for step in 0..25 {
        env.step(&[0.0; 29]).unwrap();
        r1.step(&[0.0; 29]).unwrap();
        out = twin_step(&env);
        let (raw, _, _) = env.command();
        assert_eq!(raw.dpsi, out.heading_command, "step {step}: the env's command is the teacher's");
        assert_eq!(raw.speed, env.nav_speed());
        deviations.push((raw.dpsi - r1.command().0.dpsi).abs());
    }
    assert!(r1.command().0.dpsi.abs() < 0.2, "R1 heads at the goal behind the wall: {:?}", r1.command().0);
    assert!(out.d_front < 3.0, "the front rays see the wall: {out:?}");
    assert!(out.waypoint_bearing.abs() > 0.5, "the route goes round the wall's end: {out:?}");
    let widest = deviations.iter().cloned().fold(0.0f32, f32::max);
    assert!(widest > 0.5, "the teacher turns away from the 6 m wall 2 m ahead (3 s): {deviations:?} {out:?}");
    assert_eq!(env.teacher_failures(), 0);
}

/// Curriculum stages side by side: the mix's shares take the last envs of
/// each batch with their own family and driver, the rest keep the main
/// ones; a mix past 100% is refused by name.
#[test]
fn a_mix_puts_its_share_of_envs_on_obstacle_layouts_under_the_teacher() {
    use lpnav_sim::env::EnvShare;
    let mut cfg = stiff();
    cfg.mix = vec![EnvShare { share: 0.25, family: LayoutFamily::OpenWall, driver: Driver::Teacher }];
    let v = VecEnv::new(base(), &cfg, 8).unwrap();
    for (i, env) in v.envs.iter().enumerate() {
        let (family, driver) = if i >= 6 { (LayoutFamily::OpenWall, Driver::Teacher) } else { (LayoutFamily::Flat, Driver::TrainingCommand) };
        assert_eq!((env.layout().family, env.driver()), (family, driver), "env {i}");
        assert_eq!(env.layout().obstacles.is_empty(), family == LayoutFamily::Flat, "env {i}");
    }
    // Each finished episode names the family it ran on (the learner logs
    // the obstacle share's falls apart): alternating full-scale actions
    // fell every env within a few seconds.
    let mut v = v;
    let mut seen: Vec<Option<LayoutFamily>> = vec![None; 8];
    for step in 0..1000 {
        let actions: Vec<f32> = (0..8 * 29).map(|k| if (k / 29 + k + step / 10) % 2 == 0 { 1.0 } else { -1.0 }).collect();
        v.step(&actions).unwrap();
        for (i, episode) in &v.finished {
            seen[*i] = Some(episode.summary.family);
        }
        if seen.iter().all(Option::is_some) {
            break;
        }
    }
    let expected: Vec<Option<LayoutFamily>> = (0..8).map(|i| Some(if i >= 6 { LayoutFamily::OpenWall } else { LayoutFamily::Flat })).collect();
    assert_eq!(seen, expected);
    let two = EnvConfig {
        mix: vec![
            EnvShare { share: 0.25, family: LayoutFamily::OpenWall, driver: Driver::Teacher },
            EnvShare { share: 0.25, family: LayoutFamily::Indoor, driver: Driver::Teacher },
        ],
        ..EnvConfig::default()
    };
    let families: Vec<LayoutFamily> = (0..64).map(|i| two.for_env(i, 64).family).collect();
    assert_eq!(families.iter().filter(|f| **f == LayoutFamily::OpenWall).count(), 16);
    assert_eq!(families.iter().filter(|f| **f == LayoutFamily::Indoor).count(), 16);
    assert!(families[..32].iter().all(|f| *f == LayoutFamily::Flat));
    let over = EnvConfig {
        mix: vec![EnvShare { share: 0.75, family: LayoutFamily::OpenWall, driver: Driver::Teacher }; 2],
        ..EnvConfig::default()
    };
    assert!(over.validate_mix().unwrap_err().contains("env.mix"));
    let zero = EnvConfig { mix: vec![EnvShare { share: 0.0, family: LayoutFamily::Indoor, driver: Driver::Teacher }], ..EnvConfig::default() };
    assert!(zero.validate_mix().unwrap_err().contains("env.mix[0].share"));
    assert!(VecEnv::new(base(), &over, 4).is_err());
}
