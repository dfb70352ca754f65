//! Layouts are reproducible by seed, keep the spawn and goal clear, and move
//! the model's box pool without recompiling.
use lpnav_mujoco::{Data, ObjType};
use lpnav_proto::layout::LayoutFamily;
use lpnav_sim::layouts::{generate, LayoutConfig, ObstaclePool};
use lpnav_sim::scene;

#[test]
fn same_seed_same_layout_and_spawn_area_is_clear() {
    let cfg = LayoutConfig::default();
    for family in [LayoutFamily::OpenWall, LayoutFamily::Indoor, LayoutFamily::Rough, LayoutFamily::Flat] {
        let mut distinct = std::collections::HashSet::new();
        for seed in 0..200u64 {
            let a = generate(&cfg, family, seed);
            assert_eq!(a, generate(&cfg, family, seed), "{family:?} seed {seed} not reproducible");
            let spawn = [a.spawn.x, a.spawn.y];
            for o in &a.obstacles {
                if family == LayoutFamily::Rough {
                    continue; // low steps may lie anywhere but the spawn disc
                }
                assert!(o.signed_distance(spawn) >= cfg.keep_clear - 1e-4 || family == LayoutFamily::OpenWall && o.signed_distance(spawn) > 2.0,
                    "{family:?} seed {seed}: obstacle within {} m of spawn", cfg.keep_clear);
                assert!(o.signed_distance(a.goal) > 0.5, "{family:?} seed {seed}: goal inside an obstacle");
            }
            distinct.insert(format!("{:?}", a.obstacles));
        }
        if family != LayoutFamily::Flat {
            assert!(distinct.len() > 150, "{family:?}: seeds should vary the layout");
        }
    }
    // The open wall always blocks the straight route.
    for seed in 0..100 {
        let l = generate(&cfg, LayoutFamily::OpenWall, seed);
        let w = l.obstacles[0];
        assert!(w.center[1] - w.half_extents[1] < 0.0 && w.center[1] + w.half_extents[1] > 0.0);
        assert!(w.center[0] > 0.0 && w.center[0] < l.goal[0]);
    }
}

#[test]
fn layouts_move_the_pool_and_rays_see_them() {
    let dir = tempfile::tempdir().unwrap();
    let mut model = scene::load_training_model(16, dir.path()).unwrap();
    let pool = ObstaclePool::find(&model);
    assert_eq!(pool.geoms.len(), 16);
    let layout = generate(&LayoutConfig::default(), LayoutFamily::OpenWall, 3);
    let mut data = Data::new(&model);
    pool.apply(&mut model, &mut data, &layout).unwrap();
    let pelvis = model.id(ObjType::Body, "pelvis").unwrap() as i32;
    data.forward(&model);
    let wall = layout.obstacles[0];
    let near_face = (wall.center[0] - wall.half_extents[0]) as f64;
    let mut mask = [false; lpnav_mujoco::NGROUP];
    mask[scene::OBSTACLE_GROUP as usize] = true;
    let hit = data.ray(&model, [0.0, wall.center[1] as f64, 1.0], [1.0, 0.0, 0.0], Some(&mask), true, pelvis).unwrap();
    assert_eq!(hit.geom, pool.geoms[0]);
    assert!((hit.dist - near_face).abs() < 1e-5, "{} vs {near_face}", hit.dist);
    // A second layout in the same model: the old wall is gone.
    let indoor = generate(&LayoutConfig::default(), LayoutFamily::Indoor, 1);
    pool.apply(&mut model, &mut data, &indoor).unwrap();
    data.forward(&model);
    let hit = data.ray(&model, [indoor.spawn.x as f64, indoor.spawn.y as f64, 1.0], [-1.0, 0.0, 0.0], Some(&mask), true, pelvis).unwrap();
    assert!(hit.dist < 1.5, "room wall behind the spawn: {}", hit.dist);
    // Too many obstacles is an error that names the knob.
    let mut big = indoor.clone();
    big.obstacles = vec![big.obstacles[0]; 17];
    assert!(pool.apply(&mut model, &mut data, &big).unwrap_err().to_string().contains("obstacle_pool"));
}

#[test]
fn navigation_layouts_are_reachable_with_an_obstacle_aware_route_length() {
    let cfg = LayoutConfig::default();
    let teacher = lpnav_teacher::TeacherConfig::default();
    for family in [LayoutFamily::OpenWall, LayoutFamily::Indoor] {
        for seed in 0..30 {
            let (layout, route) = lpnav_sim::layouts::generate_reachable(&cfg, family, seed, &teacher);
            let l_obj = route.unwrap_or_else(|| panic!("{family:?} seed {seed} has no route"));
            let straight = ((layout.goal[0] - layout.spawn.x).powi(2) + (layout.goal[1] - layout.spawn.y).powi(2)).sqrt();
            assert!(l_obj >= straight - 1e-3, "{family:?} seed {seed}: route {l_obj} shorter than the straight line {straight}");
            if family == LayoutFamily::OpenWall {
                assert!(l_obj > straight + 0.05, "the wall forces a detour: {l_obj} vs {straight}");
            }
        }
    }
}
