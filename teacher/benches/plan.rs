//! Planning throughput on the 20 m x 20 m indoor layout at 0.05 m
//! resolution, single thread: grid build time, full plan time (A-star,
//! shortcutting, waypoints) median and p90, plans per second, and whether a
//! full replan fits well inside one 20 ms policy step.
//!
//! `cargo bench -p lpnav-teacher --bench plan` (prints a markdown table).

use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

use lpnav_teacher::{load_layout, OccupancyGrid, Planner, TeacherConfig};

/// One policy step at 50 Hz.
const POLICY_STEP: Duration = Duration::from_millis(20);
/// "Well under" a step: a replan may take at most a quarter of it, leaving
/// the rest for the env step and the other envs of the actor.
const WELL_UNDER: Duration = Duration::from_millis(5);
const GRID_REPEATS: usize = 30;
const RANDOM_PLANS: usize = 300;
const SPAWN_GOAL_REPEATS: usize = 50;

/// Small deterministic generator (xorshift64*), so every run plans the
/// same start/goal pairs without a dependency.
struct Xorshift(u64);

impl Xorshift {
    fn next_unit(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f32 / (1u64 << 24) as f32
    }
}

fn percentile(sorted: &[Duration], q: f64) -> Duration {
    let i = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn main() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/layouts/indoor.toml");
    let layout = match load_layout(&path) {
        Ok(layout) => layout,
        Err(e) => {
            eprintln!("benchmark layout unavailable: {e}");
            std::process::exit(1);
        }
    };
    let cfg = TeacherConfig::default();

    let mut build_times = Vec::with_capacity(GRID_REPEATS);
    let mut grid = None;
    for _ in 0..GRID_REPEATS {
        let t = Instant::now();
        let built = OccupancyGrid::from_layout(black_box(&layout), &cfg.grid);
        build_times.push(t.elapsed());
        grid = Some(built);
    }
    let grid = match grid {
        Some(Ok(grid)) => grid,
        Some(Err(e)) => {
            eprintln!("cannot build the grid: {e}");
            std::process::exit(1);
        }
        None => unreachable!("GRID_REPEATS > 0"),
    };
    build_times.sort();

    // Random free start/goal pairs anywhere in the room (most need the
    // opening in the central wall or a detour round a box), plus the
    // layout's own spawn -> goal route.
    let bounds = grid.bounds();
    let mut rng = Xorshift(0x1234_5678_9abc_def1);
    let mut free_point = || loop {
        let p = [bounds[0] + rng.next_unit() * (bounds[2] - bounds[0]), bounds[1] + rng.next_unit() * (bounds[3] - bounds[1])];
        if grid.world_to_cell(p).is_some_and(|c| !grid.is_blocked(c)) {
            return p;
        }
    };
    let pairs: Vec<([f32; 2], [f32; 2])> = (0..RANDOM_PLANS).map(|_| (free_point(), free_point())).collect();

    let mut planner = Planner::new();
    // Warm-up: allocate the planner's buffers outside the timed loop, as
    // in an actor where the planner lives for many episodes.
    let _ = planner.plan_route(&grid, pairs[0].0, pairs[0].1, &cfg.route);

    let mut plan_times = Vec::with_capacity(RANDOM_PLANS);
    let mut found = 0usize;
    let mut expanded = 0usize;
    let wall_clock = Instant::now();
    for &(start, goal) in &pairs {
        let t = Instant::now();
        let result = planner.plan_route(&grid, black_box(start), black_box(goal), &cfg.route);
        plan_times.push(t.elapsed());
        if let Ok(plan) = black_box(result) {
            found += 1;
            expanded += plan.grid_path.expanded;
        }
    }
    let total = wall_clock.elapsed();
    plan_times.sort();

    let spawn = [layout.spawn.x, layout.spawn.y];
    let mut spawn_times = Vec::with_capacity(SPAWN_GOAL_REPEATS);
    let mut route_length = 0.0;
    let mut spawn_expanded = 0;
    for _ in 0..SPAWN_GOAL_REPEATS {
        let t = Instant::now();
        let result = planner.plan_route(&grid, black_box(spawn), black_box(layout.goal), &cfg.route);
        spawn_times.push(t.elapsed());
        if let Ok(plan) = result {
            route_length = plan.route_length();
            spawn_expanded = plan.grid_path.expanded;
        }
    }
    spawn_times.sort();
    let mut search_times = Vec::with_capacity(SPAWN_GOAL_REPEATS);
    for _ in 0..SPAWN_GOAL_REPEATS {
        let t = Instant::now();
        let result = planner.plan_cells(&grid, black_box(spawn), black_box(layout.goal));
        search_times.push(t.elapsed());
        let _ = black_box(result);
    }
    search_times.sort();

    // The teacher's replans: the first one of an episode builds the goal's
    // cost-to-go field, later ones walk it from wherever the robot is.
    let goal_cell = grid.world_to_cell(layout.goal);
    let mut field_times = Vec::with_capacity(GRID_REPEATS);
    let mut field = None;
    for _ in 0..GRID_REPEATS {
        let t = Instant::now();
        let built = goal_cell.map(|g| planner.goal_field(&grid, g));
        field_times.push(t.elapsed());
        field = black_box(built);
    }
    field_times.sort();
    let mut walk_times = Vec::with_capacity(RANDOM_PLANS);
    if let Some(field) = &field {
        for &(start, _) in &pairs {
            let t = Instant::now();
            let route = grid.world_to_cell(start).and_then(|c| field.path_from(c)).map(|p| lpnav_teacher::route_from_cells(&grid, p, start, layout.goal, &cfg.route));
            walk_times.push(t.elapsed());
            let _ = black_box(route);
        }
    }
    walk_times.sort();

    let p90 = percentile(&plan_times, 0.9);
    let worst = *plan_times.last().unwrap_or(&Duration::ZERO);
    let spawn_median = percentile(&spawn_times, 0.5);
    let verdict = |d: Duration| {
        if d <= WELL_UNDER {
            "yes"
        } else if d <= POLICY_STEP {
            "fits, not well under"
        } else {
            "no"
        }
    };

    println!("### lpnav-teacher planning benchmark");
    println!();
    println!(
        "Layout `configs/layouts/indoor.toml`: {:.0} m x {:.0} m, {} x {} cells at {} m ({} cells), {} obstacles, single thread.",
        bounds[2] - bounds[0],
        bounds[3] - bounds[1],
        grid.width(),
        grid.height(),
        grid.resolution(),
        grid.cell_count(),
        layout.obstacles.len()
    );
    println!();
    println!("| measurement | value |");
    println!("|---|---|");
    println!("| grid build (rasterise + EDT + inflation + cost), median of {GRID_REPEATS} | {:.2} ms |", ms(percentile(&build_times, 0.5)));
    println!("| full plan (A-star + shortcut + waypoints), {RANDOM_PLANS} random free pairs: median | {:.2} ms |", ms(percentile(&plan_times, 0.5)));
    println!("| full plan, random pairs: p90 | {:.2} ms |", ms(p90));
    println!("| full plan, random pairs: max | {:.2} ms |", ms(worst));
    println!("| plans/s (random pairs, {found}/{RANDOM_PLANS} found, mean {:.0} cells expanded) | {:.0} |", expanded as f64 / found.max(1) as f64, RANDOM_PLANS as f64 / total.as_secs_f64());
    println!("| spawn -> goal ({route_length:.1} m route, {spawn_expanded} cells expanded): median of {SPAWN_GOAL_REPEATS} | {:.2} ms |", ms(spawn_median));
    println!("| spawn -> goal: best of {SPAWN_GOAL_REPEATS} (least disturbed by other load) | {:.2} ms |", ms(spawn_times[0]));
    println!("| spawn -> goal, A-star search alone: median | {:.2} ms |", ms(percentile(&search_times, 0.5)));
    println!("| teacher replan, first of an episode (builds the goal's cost-to-go field): median of {GRID_REPEATS} | {:.2} ms |", ms(percentile(&field_times, 0.5)));
    println!("| teacher replan, later (field walk + shortcut + waypoints), {RANDOM_PLANS} random starts: median | {:.3} ms |", ms(percentile(&walk_times, 0.5)));
    println!("| teacher replan, later: p90 / max | {:.3} / {:.3} ms |", ms(percentile(&walk_times, 0.9)), ms(*walk_times.last().unwrap_or(&Duration::ZERO)));
    println!("| fresh A-star replan well under one 20 ms policy step (p90 <= 5 ms)? | {} |", verdict(p90));
    println!("| fresh A-star spawn -> goal well under one 20 ms step? | {} |", verdict(spawn_median));
    println!("| teacher replan (field) well under one 20 ms step: first / later (p90)? | {} / {} |", verdict(percentile(&field_times, 0.5)), verdict(percentile(&walk_times, 0.9)));
}
