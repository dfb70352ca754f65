//! The deploy runtime as users run it: `lpnav deploy` on the sim robot and
//! `lpnav record` as separate OS processes on 127.0.0.1 for 10 s of sim,
//! then `lpnav replay` of the file into a fresh subscriber.
use lpnav_bus::{Bus, BusConfig};
use lpnav_model::{BackboneActorCritic, BackboneConfig, NamedState};
use lpnav_proto::messages::Telemetry;
use lpnav_tests::{loopback_endpoint, ChildGuard};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const DRIVER: &str = env!("CARGO_BIN_EXE_lpnav-driver");
const SECONDS: f64 = 10.0;
const RATE_HZ: f64 = 50.0;

fn output(mut g: ChildGuard, what: &str) -> String {
    let child = g.0.take().expect("running child");
    let out = child.wait_with_output().expect("child output");
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{what} failed ({}):\n{text}", out.status);
    text
}

fn weights_file(dir: &std::path::Path) -> std::path::PathBuf {
    tch::manual_seed(7);
    let cfg = BackboneConfig { obs_layout: lpnav_deploy::weights::runtime_layout(), ..Default::default() };
    let net = BackboneActorCritic::new(cfg, tch::Device::Cpu).expect("backbone");
    let path = dir.join("backbone.safetensors");
    net.save_safetensors(&path, "backbone", 3).expect("write weights");
    path
}

#[test]
fn sim_robot_runtime_and_recorder_as_processes_then_replay() {
    let dir = tempfile::tempdir().expect("tempdir");
    let weights = weights_file(dir.path());
    let mcap = dir.path().join("deploy.mcap");
    let ep = loopback_endpoint();
    let recorder = ChildGuard::spawn(
        Command::new(DRIVER)
            .args(["record"])
            .arg(&mcap)
            .args(["--listen", &ep, "--key", "lpnav/simtest/telemetry/**", "--duration", "30"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
    );
    let deploy = ChildGuard::spawn(
        Command::new(DRIVER)
            .args(["deploy", "--weights"])
            .arg(&weights)
            .args(["--goal", "4,1", "--speed", "0.8", "--family", "open_wall", "--seed", "2", "--source", "simtest"])
            .args(["--duration", &SECONDS.to_string(), "--wait-subscribers", "20", "--connect", &ep, "--no-listen"])
            .arg("--out")
            .arg(dir.path().join("deploy-out"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
    );
    let started = Instant::now();
    let deploy_log = output(deploy, "lpnav deploy");
    println!("{deploy_log}");
    assert!(started.elapsed() >= Duration::from_secs_f64(SECONDS * 0.95), "paced to the wall clock");
    assert!(deploy_log.contains("500 steps"), "{deploy_log}");
    assert!(deploy_log.contains("safe stop (end of the run): robot `sim` in damping"), "the run ends in damping: {deploy_log}");
    assert!(dir.path().join("deploy-out/deploy_config.toml").is_file(), "resolved config written");
    std::thread::sleep(Duration::from_millis(1500));
    recorder.signal(libc::SIGINT);
    let record_log = output(recorder, "lpnav record");
    println!("{record_log}");

    let contents = lpnav_telemetry::replay::read_recording(&mcap).expect("read the recording");
    assert!(contents.complete, "SIGINT lets the recorder write its footer");
    let key = "lpnav/simtest/telemetry/state";
    let expected = (SECONDS * RATE_HZ) as u64;
    let n = contents.per_topic.get(key).copied().unwrap_or(0);
    assert!((n as f64 - expected as f64).abs() <= 0.05 * expected as f64, "{n} telemetry messages, expected {expected} +- 5%");
    for (suffix, schema) in [("pose", "foxglove.PoseInFrame"), ("tf", "foxglove.FrameTransform"), ("rays", "foxglove.PointCloud")] {
        let topic = format!("{key}/{suffix}");
        assert_eq!(contents.per_topic.get(&topic), Some(&n), "{topic}");
        assert_eq!(contents.schemas[&topic], schema);
    }
    assert_eq!(contents.schemas[key], "lpnav.Telemetry");
    // Recorded at the publish rate (by log time), within 5%.
    let times: Vec<u64> = contents.raw.iter().filter(|m| m.topic == key).map(|m| m.log_time).collect();
    let span_s = (times[times.len() - 1] - times[0]) as f64 / 1e9;
    let rate = (times.len() - 1) as f64 / span_s;
    assert!((rate - RATE_HZ).abs() / RATE_HZ < 0.05, "recorded {rate:.2} Hz");
    // The messages are the runtime's: consecutive steps, the R1 command
    // pointing at the goal, filter and versions filled in.
    let decoded: Vec<Telemetry> = contents
        .raw
        .iter()
        .filter(|m| m.topic == key)
        .map(|m| lpnav_proto::envelope::decode::<Telemetry>(&m.data).expect("lossless channel decodes").message)
        .collect();
    assert!(decoded.windows(2).all(|w| w[1].step == w[0].step + 1), "no step lost");
    let first = &decoded[0];
    assert_eq!(first.backbone_version, 3);
    assert!((first.cmd_goal.dpsi - 1.0f32.atan2(4.0)).abs() < 0.05, "R1 heads at the goal: {:?}", first.cmd_goal);
    assert!(first.rays.len() == 192 && first.loop_compute_us > 0.0);

    // Replay into a fresh subscriber reproduces the stream.
    let ep2 = loopback_endpoint();
    let watcher_bus = Bus::open(&BusConfig::loopback("replay-check", &[&ep2], &[])).expect("watcher bus");
    let watcher = watcher_bus.raw_subscriber("lpnav/simtest/telemetry/**").expect("subscribe");
    let replay = ChildGuard::spawn(
        Command::new(DRIVER)
            .args(["replay"])
            .arg(&mcap)
            .args(["--speed", "4", "--connect", &ep2, "--no-listen"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
    );
    let mut received = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while (received.len() as u64) < n && Instant::now() < deadline {
        if let Some(s) = watcher.recv_timeout(Duration::from_millis(200)).expect("recv") {
            received.push(s.payload);
        }
    }
    let replay_log = output(replay, "lpnav replay");
    println!("{replay_log}");
    let original: Vec<Vec<u8>> = contents.raw.iter().filter(|m| m.topic == key).map(|m| m.data.clone()).collect();
    assert_eq!(received.len(), original.len(), "every recorded message replayed");
    assert!(received == original, "replayed bytes equal the recorded ones, in order");
    let _ = watcher_bus.close();
}

/// Issue 13's walk table as `lpnav bench walk` measures it: per model and
/// seed a separate `lpnav deploy` and `lpnav record` on the default local
/// bus, scored from the recording. The scores must agree with what each
/// deploy reported of itself, the seeds must be different runs, and the
/// committed deploy backbone must stay up on both models.
#[test]
fn walk_bench_scores_each_recorded_deploy_and_agrees_with_the_deploys_own_report() {
    let dir = tempfile::tempdir().expect("tempdir");
    let weights = lpnav_tests::deploy_backbone().expect("the committed deploy backbone");
    let out = dir.path().join("walk");
    let run = Command::new(DRIVER)
        .args(["bench", "walk", "--weights"])
        .arg(&weights)
        .args(["--seeds", "2", "--models", "training,mesh", "--duration", "4", "--jobs", "4", "--out"])
        .arg(&out)
        .output()
        .expect("run lpnav bench walk");
    let text = format!("{}{}", String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    println!("{text}");
    assert!(run.status.success(), "lpnav bench walk failed: {text}");
    assert!(text.contains("training model:") && text.contains("mesh model:"), "a tally per model: {text}");
    let mut rows = csv::Reader::from_path(out.join("walk.csv")).expect("walk.csv");
    let rows: Vec<std::collections::HashMap<String, String>> = rows.deserialize().map(|r| r.expect("a row")).collect();
    assert_eq!(rows.len(), 4, "2 seeds x 2 models");
    let num = |row: &std::collections::HashMap<String, String>, k: &str| -> f64 { row[k].parse().unwrap_or(f64::NAN) };
    for row in &rows {
        let name = format!("{}-seed{}", row["model"], row["seed"]);
        assert!(num(row, "coverage") >= 0.95, "{name}: recorded {} of the 50 Hz stream", row["coverage"]);
        assert_eq!(row["samples"], "200", "{name}: 4 s at 50 Hz, every step recorded");
        // The deploy's own summary line: "distance to goal: D m".
        let log = std::fs::read_to_string(out.join(format!("{name}.deploy.log"))).expect("deploy log");
        let reported: f64 = log
            .lines()
            .find_map(|l| l.trim().strip_prefix("distance to goal: ")?.strip_suffix(" m")?.parse().ok())
            .unwrap_or_else(|| panic!("{name}: no distance in the deploy's summary:\n{log}"));
        let scored = num(row, "final_distance_to_goal_m");
        assert!((scored - reported).abs() < 0.05, "{name}: the recording ends {scored} m from the goal, the deploy says {reported}");
        assert!(num(row, "min_base_height_m") > 0.45, "{name}: the deploy backbone stays up: {row:?}");
        assert!(log.contains(&format!("({} model)", if row["model"] == "mesh" { "Mesh" } else { "Training" })), "{name}: {log}");
    }
    for model in ["training", "mesh"] {
        let d: Vec<f64> = rows.iter().filter(|r| r["model"] == model).map(|r| num(r, "distance_m")).collect();
        assert!((d[0] - d[1]).abs() > 1e-4, "{model}: seeds 0 and 1 walked the same path ({d:?}): the seed changes nothing");
    }
    for png in ["paths.png", "heights.png"] {
        let bytes = std::fs::read(out.join(png)).expect(png);
        assert!(bytes.starts_with(b"\x89PNG"), "{png} is a PNG");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary.json")).expect("json");
    assert_eq!(summary["rows"].as_array().map(|r| r.len()), Some(4));
}

/// `--model` picks the sim robot's MuJoCo model; on a real robot it means
/// nothing, and saying so beats silently ignoring it.
#[test]
fn deploy_refuses_a_sim_model_for_the_real_robot() {
    let out = Command::new(DRIVER)
        .args(["deploy", "--robot", "unitree", "--model", "mesh", "--goal", "1,0", "--duration", "1"])
        .output()
        .expect("run lpnav deploy");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "ran: {stderr}");
    assert!(stderr.contains("--model") && stderr.contains("--robot unitree"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// Issue 13's stage (a) as `lpnav bench stand` measures it on a checkpoint:
/// the campaign's training env with the deterministic backbone, each env's
/// first episodes whatever their length, the checkpoint's curriculum level,
/// a table whose means are the CSV's.
#[test]
fn stand_bench_runs_each_envs_first_episodes_at_the_checkpoints_curriculum() {
    let dir = tempfile::tempdir().expect("tempdir");
    let weights = lpnav_tests::deploy_backbone().expect("the committed deploy backbone");
    let out = dir.path().join("stand");
    let config = lpnav_tests::repo_root().join("configs/train/g1_backbone.toml");
    let run = Command::new(DRIVER)
        .args(["bench", "stand", "--config"])
        .arg(&config)
        .arg("--weights")
        .arg(&weights)
        .args(["--envs", "4", "--episodes", "1", "--out"])
        .arg(&out)
        .output()
        .expect("run lpnav bench stand");
    let text = format!("{}{}", String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    println!("{text}");
    assert!(run.status.success(), "lpnav bench stand failed: {text}");
    let mut rows = csv::Reader::from_path(out.join("episodes.csv")).expect("episodes.csv");
    let rows: Vec<std::collections::HashMap<String, String>> = rows.deserialize().map(|r| r.expect("a row")).collect();
    let mut envs: Vec<u64> = rows.iter().map(|r| r["env"].parse().expect("env index")).collect();
    envs.sort_unstable();
    assert_eq!(envs, [0, 1, 2, 3], "one episode of each env");
    let lengths: Vec<f64> = rows.iter().map(|r| r["length_s"].parse().expect("length")).collect();
    assert!(lengths.iter().all(|&l| l > 0.0 && l <= 20.0 + 1e-3), "{lengths:?}");
    for r in &rows {
        let timed_out = r["end"] == "time_out";
        let full = r["length_s"].parse::<f64>().expect("length") > 19.99;
        assert_eq!(timed_out, full, "only a full 20 s episode times out: {r:?}");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary.json")).expect("json");
    let table = summary["rows"].as_array().expect("rows");
    let counted: u64 = table.iter().map(|r| r["episodes"].as_u64().unwrap_or(0)).sum();
    assert_eq!(counted, 4);
    for family_row in table {
        let family = family_row["family"].as_str().expect("family");
        let of_family: Vec<f64> =
            rows.iter().filter(|r| r["family"] == family).map(|r| r["length_s"].parse().expect("length")).collect();
        let mean = of_family.iter().sum::<f64>() / of_family.len() as f64;
        assert!((family_row["mean_length_s"].as_f64().unwrap_or(f64::NAN) - mean).abs() < 1e-3, "{family}: {family_row}");
    }
    // The level the checkpoint's learner had reached, not level 0.
    let file = lpnav_model::TensorFile::read(&weights).expect("checkpoint");
    if let Some(json) = file.meta(lpnav_learner::META_CURRICULUM) {
        let saved: serde_json::Value = serde_json::from_str(json).expect("curriculum json");
        assert_eq!(summary["curriculum_level"], saved["level"], "{json}");
    }
    assert!(std::fs::read(out.join("lengths.png")).expect("lengths.png").starts_with(b"\x89PNG"));
}
