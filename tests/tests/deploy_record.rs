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
