//! Distillation as users run it: `lpnav collect` (teacher rollouts on the
//! proxy body, DAgger on) and `lpnav distill` as separate OS processes on
//! 127.0.0.1. The distiller trains on the collector's demo chunks and
//! broadcasts planner weights; the collector's student picks them up; the
//! final weights load into the deploy runtime's planner.
use lpnav_tests::{loopback_endpoint, repo_root, ChildGuard};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const DRIVER: &str = env!("CARGO_BIN_EXE_lpnav-driver");

#[test]
fn collector_and_distiller_processes_train_a_planner_that_deploys() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = dir.path().join("distill.toml");
    std::fs::write(
        &cfg,
        "window = 16\nburn_in = 8\nwindows_per_batch = 8\nmin_replay_steps = 400\nbroadcast_every = 5\ncheckpoint_every = 10\nlog_every = 5\n",
    )
    .expect("write config");
    let run_dir = dir.path().join("distill-run");
    // Logs go to files: an unread pipe would block a chatty child.
    let log_file = |name: &str| std::fs::File::create(dir.path().join(name)).expect("log file");
    let ep = loopback_endpoint();
    let mut distiller = ChildGuard::spawn(
        Command::new(DRIVER)
            .args(["distill", "--config"])
            .arg(&cfg)
            .arg("--run-dir")
            .arg(&run_dir)
            .args(["--variant", "dr", "--run", "demotest", "--steps", "40", "--listen", &ep])
            .stdout(Stdio::from(log_file("distill.out")))
            .stderr(Stdio::from(log_file("distill.err"))),
    );
    let collector = ChildGuard::spawn(
        Command::new(DRIVER)
            .current_dir(repo_root())
            .args(["collect", "--config", "configs/eval/smoke.toml", "--run", "demotest", "--actor-id", "col-a"])
            .args(["--variants", "dr,odom", "--episodes", "2", "--envs", "4", "--dagger", "0.5"])
            .args(["--connect", &ep, "--no-listen"])
            .stdout(Stdio::from(log_file("collect.out")))
            .stderr(Stdio::from(log_file("collect.err"))),
    );
    let status = distiller.wait_timeout(Duration::from_secs(240)).expect("the distiller reaches 40 steps within 240 s");
    let started = Instant::now();
    // Let the collector finish a round with the final weights.
    std::thread::sleep(Duration::from_secs(3));
    collector.signal(libc::SIGINT);
    let mut collector = collector;
    let collector_status = collector.wait_timeout(Duration::from_secs(30)).expect("SIGINT ends the collector");
    let read = |name: &str| std::fs::read_to_string(dir.path().join(name)).unwrap_or_default();
    let log = format!("{}{}", read("collect.out"), read("collect.err"));
    println!("{log}\n--- distiller ---\n{}{}", read("distill.out"), read("distill.err"));
    assert!(status.success(), "distiller exit {status}");
    assert!(collector_status.success(), "collector exit {collector_status}: {log}");
    assert!(started.elapsed() < Duration::from_secs(30), "SIGINT ends the collector");

    // The distiller wrote its outputs; its scalars show training.
    let rows = lpnav_distill::read_distill_csv(&run_dir.join("distill.csv")).expect("distill.csv");
    assert!(rows.len() >= 2, "{rows:?}");
    assert!(run_dir.join("config.toml").is_file());
    let weights = run_dir.join("planner-dr.safetensors");
    assert!(weights.is_file(), "final planner weights");

    // The collector published real chunks, and under DAgger its student
    // was a broadcast planner (version > 0) that drove some episodes.
    assert!(log.contains("chunks"), "{log}");
    let student_versions: Vec<u64> = log
        .lines()
        .filter_map(|l| l.split("student v").nth(1))
        .filter_map(|rest| rest.split_whitespace().next()?.parse().ok())
        .collect();
    assert!(student_versions.iter().any(|&v| v > 0), "the student followed the broadcast: {student_versions:?}");

    // The weights are stamped with the shared planner layout: the deploy
    // runtime's planner accepts them.
    let model = lpnav_sim::scene::load_training_model(16, &lpnav_sim::scene::default_cache_dir()).expect("model");
    let mut m = model;
    let g1 = lpnav_sim::robot::G1::configure(&mut m, &Default::default()).expect("g1");
    let driver = lpnav_deploy::planner::PlannerDriver::load(&weights, &g1.joint_names).expect("the deploy runtime loads the distilled planner");
    assert!(driver.version() >= 40);
}
