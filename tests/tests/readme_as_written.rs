//! The README's commands exactly as written, with no endpoint flags: every
//! process joins the default single-machine bus (configs/zenoh/local.json5,
//! hub port 7448) and must find the others.
//!
//! - `lpnav train --config configs/train/smoke.toml` (the main job) and
//!   `lpnav telemetry --json`: the watcher sees the actors' telemetry;
//! - "watching a simulated deployment from three terminals": `lpnav deploy`
//!   with the checkpoint that training wrote, `lpnav goal`, `lpnav record`:
//!   the recording holds >= 95% of the 50 Hz stream and the robot got the
//!   goals.
//!
//! The commands run in a scratch directory whose `configs` is the
//! repository's, so `runs/` and `deploy.mcap` land there. They use the real
//! hub port: run no other default lpnav process with run id `smoke` or
//! source `sim` beside this test.
use lpnav_proto::messages::Telemetry;
use lpnav_tests::{repo_root, ChildGuard};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const DRIVER: &str = env!("CARGO_BIN_EXE_lpnav-driver");

/// `lpnav ARGS` in `dir`, its output going to `dir/<log>.out` / `.err`
/// (an unread pipe would block a chatty child).
fn lpnav(dir: &Path, log: &str, args: &[&str]) -> ChildGuard {
    let file = |ext: &str| std::fs::File::create(dir.join(format!("{log}.{ext}"))).expect("log file");
    ChildGuard::spawn(
        Command::new(DRIVER).current_dir(dir).args(args).stdout(Stdio::from(file("out"))).stderr(Stdio::from(file("err"))),
    )
}

fn log(dir: &Path, name: &str) -> String {
    let read = |ext: &str| std::fs::read_to_string(dir.join(format!("{name}.{ext}"))).unwrap_or_default();
    format!("--- lpnav {name} ---\n{}{}", read("out"), read("err"))
}

/// SIGINT, then the exit status within `within`.
fn interrupt(mut child: ChildGuard, what: &str, within: Duration) -> std::process::ExitStatus {
    child.signal(libc::SIGINT);
    child.wait_timeout(within).unwrap_or_else(|| panic!("{what} did not stop within {within:?} of SIGINT"))
}

fn wait_for(what: &str, timeout: Duration, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + timeout;
    while !done() {
        assert!(Instant::now() < deadline, "{what} within {timeout:?}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn train_telemetry_deploy_goal_record_as_the_readme_writes_them() {
    let dir = tempfile::tempdir().expect("tempdir");
    let dir = dir.path();
    std::os::unix::fs::symlink(repo_root().join("configs"), dir.join("configs")).expect("link configs/");

    // Terminal 1: the main job. Terminal 2: the live view, started after it.
    let train = lpnav(dir, "train", &["train", "--config", "configs/train/smoke.toml"]);
    let mut watch = ChildGuard::spawn(
        Command::new(DRIVER).current_dir(dir).args(["telemetry", "--json"]).stdout(Stdio::piped()).stderr(Stdio::null()),
    );
    let (lines_tx, lines) = mpsc::channel::<String>();
    let stdout = watch.0.as_mut().and_then(|c| c.stdout.take()).expect("watcher stdout");
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if lines_tx.send(line).is_err() {
                break;
            }
        }
    });
    let deadline = Instant::now() + Duration::from_secs(180);
    let actor_line = loop {
        assert!(Instant::now() < deadline, "`lpnav telemetry --json` saw no actor telemetry in 180 s\n{}", log(dir, "train"));
        let Ok(line) = lines.recv_timeout(Duration::from_millis(500)) else { continue };
        let v: serde_json::Value = serde_json::from_str(&line).unwrap_or_else(|e| panic!("not JSON ({e}): {line}"));
        if v["key"].as_str().is_some_and(|k| k.starts_with("lpnav/smoke/telemetry/")) {
            break v;
        }
    };
    assert_eq!(actor_line["kind"], "telemetry", "{actor_line}");
    assert_eq!(actor_line["header"]["run_id"], "smoke", "{actor_line}");
    assert_eq!(actor_line["telemetry"]["rays"].as_array().map(Vec::len), Some(192), "a whole telemetry message");
    let watch_status = interrupt(watch, "lpnav telemetry", Duration::from_secs(10));
    assert!(watch_status.success(), "lpnav telemetry exit {watch_status}");

    // The deploy command names the 50th-iteration checkpoint: train that far.
    let weights = "runs/smoke/checkpoints/ckpt-000050.safetensors";
    wait_for("the smoke run writes its 50th-iteration checkpoint", Duration::from_secs(600), || {
        dir.join(weights).is_file()
    });
    let train_status = interrupt(train, "lpnav train", Duration::from_secs(15));
    assert!(train_status.success(), "lpnav train exit {train_status}\n{}", log(dir, "train"));

    // Terminals 1-3 of "watching a simulated deployment", in the README's order.
    let deploy = lpnav(
        dir,
        "deploy",
        &["deploy", "--weights", weights, "--family", "open_wall", "--seed", "3", "--out", "runs/deploy"],
    );
    let goal = lpnav(dir, "goal", &["goal", "--goal", "6,0.5", "--speed", "0.8"]);
    wait_for("lpnav deploy writes runs/deploy/layout.json", Duration::from_secs(120), || {
        dir.join("runs/deploy/layout.json").is_file()
    });
    // A person takes a moment to reach the third terminal.
    std::thread::sleep(Duration::from_secs(2));
    let record = lpnav(dir, "record", &["record", "deploy.mcap", "--layout", "runs/deploy/layout.json"]);
    let started = Instant::now();
    std::thread::sleep(Duration::from_secs(12));
    let record_status = interrupt(record, "lpnav record", Duration::from_secs(15));
    let goal_status = interrupt(goal, "lpnav goal", Duration::from_secs(10));
    let deploy_status = interrupt(deploy, "lpnav deploy", Duration::from_secs(15));
    let logs = format!("{}\n{}\n{}", log(dir, "deploy"), log(dir, "goal"), log(dir, "record"));
    println!("{logs}");
    assert!(record_status.success() && goal_status.success() && deploy_status.success(), "exits: {logs}");

    let contents = lpnav_telemetry::replay::read_recording(&dir.join("deploy.mcap")).expect("read deploy.mcap");
    assert!(contents.complete, "SIGINT lets the recorder write its footer");
    let key = "lpnav/sim/telemetry/state";
    let recorded: Vec<(u64, Telemetry)> = contents
        .raw
        .iter()
        .filter(|m| m.topic == key)
        .map(|m| (m.log_time, lpnav_proto::envelope::decode::<Telemetry>(&m.data).expect("lossless channel").message))
        .collect();
    assert!(recorded.len() > 100, "{} messages on {key} in {:?}: {logs}", recorded.len(), started.elapsed());
    // >= 95% of the 50 Hz stream over the recorded span: of the steps the
    // runtime published between the first and last recorded one, and of
    // 50 per second of log time.
    let (first, last) = (&recorded[0].1, &recorded[recorded.len() - 1].1);
    let published = last.step - first.step + 1;
    let n = recorded.len() as u64;
    assert!(n as f64 >= 0.95 * published as f64, "recorded {n} of the {published} steps published meanwhile");
    let span_s = (recorded[recorded.len() - 1].0 - recorded[0].0) as f64 / 1e9;
    assert!((n - 1) as f64 / span_s >= 0.95 * 50.0, "{n} messages in {span_s:.2} s is under 95% of 50 Hz");
    for (suffix, schema) in [("pose", "foxglove.PoseInFrame"), ("rays", "foxglove.PointCloud")] {
        let topic = format!("{key}/{suffix}");
        assert_eq!(contents.per_topic.get(&topic), Some(&n), "{topic}");
        assert_eq!(contents.schemas[&topic], schema);
    }
    // The robot had the streamed goal and kept it fresh (no stale-command
    // stop) while the stream ran. A body-frame goal is placed in the world
    // once, from the pose the robot has when it arrives (the deploy says
    // where on stderr): that is the robot's first steps near its spawn,
    // since the goal streams from before the recorder joined; how far the
    // untrained robot drifted meanwhile is the machine's load, not the
    // frame's arithmetic, so the placement pose is checked loosely and the
    // goal against it exactly. The body-frame offset changes as it moves.
    let has_goal = |t: &Telemetry| t.goal_body[0].hypot(t.goal_body[1]) > 1.0;
    let since = recorded.iter().position(|(_, t)| has_goal(t)).unwrap_or_else(|| panic!("no recorded message carries a goal: {logs}"));
    let layout: lpnav_proto::layout::LayoutSpec =
        serde_json::from_str(&std::fs::read_to_string(dir.join("runs/deploy/layout.json")).expect("layout.json"))
            .expect("layout.json parses");
    let spawn = layout.spawn;
    let placed: Vec<lpnav_deploy::goal::Placement> = logs.lines().filter_map(lpnav_deploy::goal::parse_placement_line).collect();
    assert_eq!(placed.len(), 1, "one goal, placed once (the rest are heartbeats): {logs}");
    let at = placed[0];
    assert_eq!(at.goal_body, [6.0, 0.5], "the goal as `lpnav goal --goal 6,0.5` sent it");
    let (s, c) = at.pose[2].sin_cos();
    let want = [at.pose[0] + c * 6.0 - s * 0.5, at.pose[1] + s * 6.0 + c * 0.5];
    assert!((at.world[0] - want[0]).hypot(at.world[1] - want[1]) < 1e-3, "6,0.5 from {:?} is {want:?}, placed at {:?}", at.pose, at.world);
    let yaw_off = (at.pose[2] - spawn.yaw).sin().atan2((at.pose[2] - spawn.yaw).cos()).abs();
    assert!(
        (at.pose[0] - spawn.x).hypot(at.pose[1] - spawn.y) < 1.0 && yaw_off < 0.6,
        "the goal arrived near the spawn {spawn:?}: placed from {:?}",
        at.pose
    );
    let g = recorded[since].1.goal_world;
    assert!((g[0] - at.world[0]).hypot(g[1] - at.world[1]) < 1e-3, "telemetry's goal in the world {g:?} is the placed {:?}", at.world);
    assert!(
        recorded[since..].iter().filter(|(_, t)| has_goal(t) && !t.mode.starts_with("stopped")).all(|(_, t)| t.goal_world == g),
        "a heartbeat does not move the placed goal"
    );
    let after = &recorded[since..];
    let with_goal = after.iter().filter(|(_, t)| has_goal(t) && !t.mode.starts_with("stopped")).count();
    assert!(with_goal as f64 >= 0.95 * after.len() as f64, "{with_goal} of {} messages had a fresh goal", after.len());
    assert!(after.len() as f64 >= 0.8 * n as f64, "the goal arrived late: message {since} of {n}");
    let goals_received: u64 = logs
        .lines()
        .find_map(|l| l.split("goals received ").nth(1)?.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok())
        .expect("the deploy summary counts goals");
    assert!(goals_received >= 50, "lpnav goal streams at 10 Hz for over 12 s: {goals_received} arrived");
}

/// `scripts/main.sh` builds with `cargo run -p lpnav`, `scripts/test.sh` with
/// `cargo test --workspace`: each package the main job compiles must resolve
/// to the same features in the test build, or whichever runs second
/// recompiles it and everything above it (zenoh's dependents took ~3 min).
/// Dev-dependencies are what differ: proptest turned on regex-syntax's
/// Unicode tables under zenoh's tracing-subscriber (lpnav-bus now asks for
/// them itself).
#[test]
fn one_build_serves_both_readme_commands() {
    let tree = |args: &[&str]| -> std::collections::BTreeSet<String> {
        let out = lpnav_tests::cargo()
            .current_dir(repo_root())
            .args(["tree", "--locked", "--offline", "--prefix", "none", "--format", "{p}|{f}"])
            .args(args)
            .output()
            .expect("run cargo tree");
        assert!(out.status.success(), "cargo tree {args:?}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).lines().map(|l| l.trim_end_matches(" (*)").to_string()).collect()
    };
    let main_job = tree(&["-p", "lpnav", "--edges", "no-dev"]);
    let test_suite = tree(&["--workspace"]);
    let differ: Vec<&String> = main_job.iter().filter(|p| !test_suite.contains(*p)).collect();
    assert!(
        differ.is_empty(),
        "these packages get other features under `cargo test --workspace` than under `cargo run -p lpnav` \
         (package|features as the main job has them): {differ:#?}"
    );
    // The test build also links the `lpnav` binary itself (lpnav/tests/),
    // so after scripts/test.sh `cargo run` has nothing left to do.
    assert!(repo_root().join("lpnav/tests").is_dir(), "lpnav has an integration test, so cargo test builds its binary");
}
