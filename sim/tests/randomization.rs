//! Domain randomisation on the real MuJoCo G1: each term moves exactly the
//! model values it names, inside its range, a fresh draw per episode; pushes
//! kick the base; a config without randomisation draws nothing; bad ranges
//! are refused by name.
use lpnav_mujoco::{Data, Model, ObjType};
use lpnav_nav::seeded_rng;
use lpnav_sim::randomize::{DomainRandomization, Randomizer};
use lpnav_sim::robot::{RobotConfig, G1};
use lpnav_sim::scene;
use rand::Rng;

fn g1_model() -> (Model, G1) {
    let base = scene::load_training_model(16, &std::env::temp_dir().join("lpnav-test-cache")).unwrap();
    let mut model = base.try_clone().unwrap();
    let g1 = G1::configure(&mut model, &RobotConfig::default()).unwrap();
    (model, g1)
}

fn every_term() -> DomainRandomization {
    DomainRandomization {
        reset_joint_noise_rad: 0.05,
        friction_scale: [0.4, 1.2],
        floor_contact_timeconst_s: [0.01, 0.03],
        joint_frictionloss_nm: [0.05, 0.4],
        armature_scale: [0.5, 2.0],
        torso_mass_add_kg: [-1.0, 3.0],
        pd_gain_scale: [0.9, 1.1],
        push_interval_s: [1.0, 2.0],
        push_speed_mps: 0.4,
        point_feet_share: 0.5,
        // Checked on its own below: settling moves the start pose.
        settled_start_share: 0.0,
        settled_start_s: [1.0, 1.0],
        settled_start_hold_kp_kd: [500.0, 10.0],
    }
}

#[test]
fn each_term_moves_its_model_values_inside_its_range_and_redraws_per_episode() {
    let (mut model, g1) = g1_model();
    let nominal = model.try_clone().unwrap();
    let floor = model.id(ObjType::Geom, "floor").unwrap();
    let cfg = every_term();
    cfg.validate("env.randomization").unwrap();
    let mut randomizer = Randomizer::new(&model, &g1, &cfg);
    let mut rng = seeded_rng(3);
    let mut torso_masses = vec![];
    for _episode in 0..4 {
        randomizer.randomize_model(&mut model, &mut rng);
        let scale = model.geom_friction()[3 * floor] / nominal.geom_friction()[3 * floor];
        assert!((0.4..=1.2).contains(&scale), "floor friction scale {scale}");
        for &g in &g1.collider_geoms {
            let s = model.geom_friction()[3 * g] / nominal.geom_friction()[3 * g];
            assert!((s - scale).abs() < 1e-12, "collider {g} scaled {s}, the floor {scale}: one draw for both sides");
        }
        for &d in &g1.dof_adr {
            let loss = model.dof_frictionloss()[d];
            assert!((0.05..=0.4).contains(&loss), "dof {d} frictionloss {loss}");
            let a = model.dof_armature()[d] / nominal.dof_armature()[d];
            assert!((0.5..=2.0).contains(&a), "dof {d} armature scale {a}");
        }
        let added = model.body_mass()[g1.torso] - nominal.body_mass()[g1.torso];
        assert!((-1.0..=3.0).contains(&added), "torso mass added {added}");
        torso_masses.push(added);
        for (a, &kp) in g1.kp.iter().enumerate() {
            let s = model.actuator_gainprm()[10 * a] / kp;
            assert!((0.9..=1.1).contains(&s), "actuator {a} kp scale {s}");
            let kd = -model.actuator_biasprm()[10 * a + 2] / g1.kd[a];
            assert!((s - kd).abs() < 1e-9, "actuator {a}: kp and kd scale together ({s} vs {kd})");
        }
        // The feet meet the floor through explicit contact pairs, whose
        // friction overrides the geoms': the same draw must reach them.
        let mut floor_pairs = 0;
        for p in 0..model.pair_geom1().len() {
            if [model.pair_geom1()[p], model.pair_geom2()[p]].contains(&(floor as i32)) {
                floor_pairs += 1;
                for k in 0..2 {
                    let s = model.pair_friction()[5 * p + k] / nominal.pair_friction()[5 * p + k];
                    assert!((s - scale).abs() < 1e-12, "floor pair {p} tangent {k} scaled {s}, the floor {scale}");
                }
                assert_eq!(model.pair_friction()[5 * p + 2..5 * p + 5], nominal.pair_friction()[5 * p + 2..5 * p + 5]);
                let timeconst = model.pair_solref()[2 * p];
                assert!((0.01..=0.03).contains(&timeconst), "floor pair {p} time constant {timeconst}");
                assert_eq!(timeconst, model.pair_solref()[0], "one ground softness per episode");
                assert_eq!(model.pair_solref()[2 * p + 1], nominal.pair_solref()[2 * p + 1], "damping ratio kept");
            }
        }
        assert!(floor_pairs >= 14, "three foot capsules and four corner spheres a side touch the floor by pairs: {floor_pairs}");
        // And MuJoCo applies it: the standing robot's foot contacts carry it.
        let mut standing = Data::new(&model);
        g1.reset_pose(&model, &mut standing, 0.0, 0.0, 0.0);
        for _ in 0..100 {
            standing.step(&model);
        }
        let feet: Vec<f64> = standing
            .contacts()
            .filter(|c| c.geom1 == floor || c.geom2 == floor)
            .filter(|c| [c.geom1, c.geom2].iter().any(|&g| model.name(ObjType::Geom, g).is_some_and(|n| n.contains("foot"))))
            .map(|c| c.friction[0])
            .collect();
        assert!(!feet.is_empty(), "the standing G1 touches the floor with its feet");
        for f in &feet {
            assert!((f - scale * nominal.pair_friction()[0]).abs() < 1e-9, "foot contact friction {f}, drawn scale {scale}");
        }
        // The pelvis (free joint) dofs are not actuated joints: untouched.
        assert_eq!(&model.dof_armature()[..6], &nominal.dof_armature()[..6]);
    }
    torso_masses.dedup();
    assert_eq!(torso_masses.len(), 4, "a fresh draw each episode: {torso_masses:?}");

    // Start pose and pushes.
    let mut data = Data::new(&model);
    g1.reset_pose(&model, &mut data, 0.0, 0.0, 0.0);
    randomizer.randomize_start(&mut model, &mut data, &g1, &mut rng);
    let offsets: Vec<f64> = g1.qpos_adr.iter().zip(&g1.q0).map(|(&adr, q0)| data.qpos()[adr] - q0).collect();
    assert!(offsets.iter().all(|o| o.abs() <= 0.05), "{offsets:?}");
    assert!(offsets.iter().any(|o| o.abs() > 1e-4), "the start pose moved");
    let mut pushes = 0;
    for _ in 0..(3.0 / model.timestep()) as usize {
        let before = [data.qvel()[0], data.qvel()[1]];
        if randomizer.maybe_push(&mut data, &mut rng) {
            pushes += 1;
            let kick = [data.qvel()[0] - before[0], data.qvel()[1] - before[1]];
            assert!(kick.iter().all(|k| k.abs() <= 0.4) && kick.iter().any(|k| k.abs() > 0.0), "{kick:?}");
        }
        data.step(&model);
    }
    assert!((1..=3).contains(&pushes), "pushes every 1-2 s over 3 s: {pushes}");
}

#[test]
fn without_randomisation_nothing_changes_and_nothing_is_drawn() {
    let (mut model, g1) = g1_model();
    let nominal = model.try_clone().unwrap();
    let mut randomizer = Randomizer::new(&model, &g1, &DomainRandomization::default());
    let mut rng = seeded_rng(9);
    let mut untouched = seeded_rng(9);
    randomizer.randomize_model(&mut model, &mut rng);
    let mut data = Data::new(&model);
    g1.reset_pose(&model, &mut data, 0.0, 0.0, 0.0);
    randomizer.randomize_start(&mut model, &mut data, &g1, &mut rng);
    for _ in 0..100 {
        assert!(!randomizer.maybe_push(&mut data, &mut rng));
        data.step(&model);
    }
    assert_eq!(model.geom_friction(), nominal.geom_friction());
    assert_eq!(model.pair_friction(), nominal.pair_friction());
    assert_eq!(model.pair_solref(), nominal.pair_solref());
    assert_eq!(model.dof_armature(), nominal.dof_armature());
    assert_eq!(model.dof_frictionloss(), nominal.dof_frictionloss());
    assert_eq!(model.body_mass(), nominal.body_mass());
    assert_eq!(model.actuator_gainprm(), nominal.actuator_gainprm());
    assert_eq!(rng.random::<u64>(), untouched.random::<u64>(), "the env's random stream is as before");
}

#[test]
fn bad_ranges_are_refused_by_name() {
    let cases: [(&str, DomainRandomization); 10] = [
        ("point_feet_share", DomainRandomization { point_feet_share: 1.5, ..Default::default() }),
        ("settled_start_share", DomainRandomization { settled_start_share: -0.1, ..Default::default() }),
        ("settled_start_s", DomainRandomization { settled_start_share: 0.5, settled_start_s: [2.0, 1.0], ..Default::default() }),
        ("friction_scale", DomainRandomization { friction_scale: [1.2, 0.4], ..Default::default() }),
        ("armature_scale", DomainRandomization { armature_scale: [f64::NAN, 1.0], ..Default::default() }),
        ("joint_frictionloss_nm", DomainRandomization { joint_frictionloss_nm: [-0.1, 0.2], ..Default::default() }),
        ("floor_contact_timeconst_s", DomainRandomization { floor_contact_timeconst_s: [0.0, 0.02], ..Default::default() }),
        ("reset_joint_noise_rad", DomainRandomization { reset_joint_noise_rad: -0.01, ..Default::default() }),
        ("push_interval_s", DomainRandomization { push_speed_mps: 0.5, push_interval_s: [0.0, 1.0], ..Default::default() }),
        ("pd_gain_scale", DomainRandomization { pd_gain_scale: [0.0, 1.0], ..Default::default() }),
    ];
    for (field, cfg) in cases {
        let err = cfg.validate("env.randomization").unwrap_err();
        assert!(err.contains(field), "{field}: {err}");
        assert!(err.contains("env.randomization"), "{err}");
    }
}

/// The drawn ground softness is physics, not a number in a table: the
/// standing G1 sinks deeper into a floor of time constant 0.03 s than into
/// one of 0.01 s.
#[test]
fn a_softer_floor_draw_lets_the_standing_robot_sink_deeper() {
    let sink = |timeconst: f64| -> f64 {
        let (mut model, g1) = g1_model();
        let cfg = DomainRandomization { floor_contact_timeconst_s: [timeconst, timeconst], ..DomainRandomization::default() };
        Randomizer::new(&model, &g1, &cfg).randomize_model(&mut model, &mut seeded_rng(1));
        let floor = model.id(ObjType::Geom, "floor").unwrap();
        let mut data = Data::new(&model);
        g1.reset_pose(&model, &mut data, 0.0, 0.0, 0.0);
        for _ in 0..200 {
            data.step(&model);
        }
        let depths: Vec<f64> = data.contacts().filter(|c| c.geom1 == floor || c.geom2 == floor).map(|c| -c.dist).collect();
        assert!(!depths.is_empty(), "standing on the floor");
        depths.iter().sum::<f64>() / depths.len() as f64
    };
    let (stiff, soft) = (sink(0.01), sink(0.03));
    assert!(soft > 2.0 * stiff, "mean penetration {soft:.5} m at 0.03 s against {stiff:.5} m at 0.01 s");
}

/// The robot geoms touching the floor after `seconds` standing at the
/// nominal pose.
fn floor_contacts_standing(model: &Model, g1: &G1, seconds: f64) -> Vec<usize> {
    let floor = model.id(ObjType::Geom, "floor").unwrap();
    let mut data = Data::new(model);
    g1.reset_pose(model, &mut data, 0.0, 0.0, 0.0);
    for _ in 0..(seconds / model.timestep()) as usize {
        data.step(model);
    }
    let mut geoms: Vec<usize> = data
        .contacts()
        .filter_map(|c| if c.geom1 == floor { Some(c.geom2) } else if c.geom2 == floor { Some(c.geom1) } else { None })
        .collect();
    geoms.sort_unstable();
    geoms.dedup();
    geoms
}

/// The foot's contact shape is drawn per episode: on a point-feet episode
/// the standing robot touches the floor with the mesh G1's corner spheres
/// only (at their mesh-model places), on the others with the capsules
/// only, and the model's values come back exactly; without the term the
/// parked spheres touch nothing.
#[test]
fn the_foot_shape_draw_puts_one_shape_down_and_parks_the_other() {
    let (mut model, g1) = g1_model();
    let nominal = model.try_clone().unwrap();
    let points: Vec<usize> = g1.point_foot_geoms.concat();
    assert_eq!(points.len(), 8, "four corner spheres a foot");
    for &g in &points {
        assert_eq!(model.geom_conaffinity()[g], 0, "a parked sphere has no obstacle affinity");
        assert!(!g1.collider_geoms.contains(&g));
    }
    // Without the term: the capsules alone, as before the spheres existed.
    let touching = floor_contacts_standing(&model, &g1, 0.3);
    assert!(!touching.is_empty() && touching.iter().all(|g| !points.contains(g)), "{touching:?}");

    let cfg = DomainRandomization { point_feet_share: 0.5, ..DomainRandomization::default() };
    cfg.validate("env.randomization").unwrap();
    let mut randomizer = Randomizer::new(&model, &g1, &cfg);
    let mut rng = seeded_rng(5);
    let (mut on_points, mut on_capsules) = (0, 0);
    for _episode in 0..12 {
        randomizer.randomize_model(&mut model, &mut rng);
        let touching = floor_contacts_standing(&model, &g1, 0.3);
        let feet: Vec<usize> = g1.foot_geoms.concat();
        assert!(touching.iter().all(|g| feet.contains(g)), "only the feet touch the floor: {touching:?}");
        if randomizer.on_point_feet() {
            on_points += 1;
            assert!(touching.iter().all(|g| points.contains(g)), "point-feet episode, touching {touching:?}");
            for side in &g1.point_foot_geoms {
                let down = side.iter().filter(|g| touching.contains(g)).count();
                assert!(down >= 2, "a standing foot rests on at least 2 of its 4 corners: {down}");
            }
            // Where the mesh G1 has them: heel and toe corners of a sole
            // 0.17 m long, 0.035 m below the ankle.
            let z: Vec<f64> = points.iter().map(|&g| model.geom_pos()[3 * g + 2]).collect();
            assert!(z.iter().all(|z| (z + 0.03).abs() < 1e-9), "{z:?}");
        } else {
            on_capsules += 1;
            assert!(touching.iter().all(|g| !points.contains(g)), "capsule episode, touching {touching:?}");
            assert_eq!(model.geom_pos(), nominal.geom_pos(), "the capsules come back exactly");
            assert_eq!(model.geom_conaffinity(), nominal.geom_conaffinity());
        }
    }
    assert!(on_points >= 2 && on_capsules >= 2, "both shapes drawn over 12 episodes: {on_points} / {on_capsules}");
}

/// A settled start hands the policy a robot at rest on both feet after the
/// drawn hold, as a gantry release does, with the episode's own gains back
/// in the servos.
#[test]
fn a_settled_start_stands_at_rest_on_both_feet() {
    let (mut model, g1) = g1_model();
    let nominal = model.try_clone().unwrap();
    let floor = model.id(ObjType::Geom, "floor").unwrap();
    let cfg = DomainRandomization { settled_start_share: 1.0, settled_start_s: [0.8, 1.2], ..DomainRandomization::default() };
    cfg.validate("env.randomization").unwrap();
    let mut randomizer = Randomizer::new(&model, &g1, &cfg);
    let mut rng = seeded_rng(2);
    for _episode in 0..3 {
        let mut data = Data::new(&model);
        g1.reset_pose(&model, &mut data, 0.0, 0.0, 0.0);
        let drop_height = data.qpos()[2];
        let settled = randomizer.randomize_start(&mut model, &mut data, &g1, &mut rng);
        assert!((0.8..=1.2 + model.timestep()).contains(&settled), "held {settled} s");
        assert!((data.time() - settled).abs() < 1e-9);
        let speed = data.qvel()[..6].iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(speed < 0.05, "the base is at rest after the hold: |v| {speed:.4}");
        let height = data.qpos()[2];
        assert!((height - drop_height).abs() < 0.02, "standing at {height:.3} m (reset pose {drop_height:.3} m)");
        let mut feet_down = [false; 2];
        for c in data.contacts().filter(|c| c.geom1 == floor || c.geom2 == floor) {
            let g = if c.geom1 == floor { c.geom2 } else { c.geom1 };
            for side in 0..2 {
                feet_down[side] |= g1.foot_geoms[side].contains(&g);
            }
        }
        assert_eq!(feet_down, [true, true], "both feet on the floor");
        assert_eq!(model.actuator_gainprm(), nominal.actuator_gainprm(), "the hold hands the episode's gains back");
        assert_eq!(model.actuator_biasprm(), nominal.actuator_biasprm());
    }
}
