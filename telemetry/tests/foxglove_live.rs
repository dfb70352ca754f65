//! The Foxglove live view (`lpnav-telemetry --connect EP watch --foxglove`,
//! the binary a laptop runs) against a real Foxglove WebSocket client: a
//! Python `websockets` client (project venv, pinned in scripts/setup.sh)
//! speaking Foxglove's v1 protocol (negotiated as `foxglove.sdk.v1`, the name
//! the foxglove 0.30 server accepts) sees the channel advertisements with the
//! SDK's protobuf schemas, subscribes to the pose and ray channels, and
//! decodes the messages (protobuf, from the advertised descriptors) at the
//! published rate. Skips with a notice when the venv is absent.
mod common;

use lpnav_telemetry::demo::demo_telemetry;
use lpnav_telemetry::RayTable;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

const RATE_HZ: f64 = 50.0;

#[test]
fn a_foxglove_websocket_client_decodes_pose_and_rays_at_the_published_rate() {
    let python = common::python();
    let (hub, endpoint) = common::hub("robot-sim");
    let mut server = Command::new(env!("CARGO_BIN_EXE_lpnav-telemetry"))
        .args(["--connect", &endpoint, "--no-listen", "watch", "--foxglove", "--port", "0", "--key", "lpnav/fxrobot/telemetry/**"])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start lpnav-telemetry watch --foxglove");
    // The server prints its address once it accepts connections.
    let mut lines = BufReader::new(server.stdout.take().expect("stdout")).lines();
    let url = lines
        .by_ref()
        .map_while(Result::ok)
        .find_map(|line| line.split_whitespace().find(|w| w.starts_with("ws://")).map(str::to_string))
        .expect("the server prints its ws:// address");
    assert!(url.starts_with("ws://127.0.0.1:"), "binds loopback by default: {url}");

    let publishers = common::demo_publishers(&hub, "fxrobot", 1);
    let key = publishers[0].0.clone();
    common::await_subscribers(&publishers);
    let stop = Arc::new(AtomicBool::new(false));
    let publishing = common::publish_until(publishers, RATE_HZ, Arc::clone(&stop));

    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/foxglove_ws_client.py");
    let started = Instant::now();
    let client = Command::new(&python).arg(&script).args([url.as_str(), key.as_str(), "4"]).output().expect("run the client");
    stop.store(true, Ordering::Relaxed);
    let sent = publishing.join().expect("publisher");
    let _ = server.kill();
    let _ = server.wait();
    assert!(client.status.success(), "Foxglove client failed: {}", String::from_utf8_lossy(&client.stderr));
    let v: serde_json::Value = serde_json::from_slice(&client.stdout).expect("client json");
    println!("client ran {:.1} s, {sent} telemetry messages published", started.elapsed().as_secs_f64());

    assert_eq!(v["subprotocol"], "foxglove.sdk.v1", "the v1 protocol with inline schemas");
    // Every channel of the stream advertised with the SDK's protobuf schema.
    let advertised: Vec<Vec<String>> = serde_json::from_value(v["advertised"].clone()).expect("advertised");
    for (suffix, schema) in [
        ("pose", "foxglove.PoseInFrame"),
        ("tf", "foxglove.FrameTransform"),
        ("rays", "foxglove.PointCloud"),
        ("scene", "foxglove.SceneUpdate"),
    ] {
        let topic = format!("{key}/{suffix}");
        assert!(
            advertised.iter().any(|c| c[0] == topic && c[1] == schema && c[2] == "protobuf" && c[3] == "protobuf"),
            "{topic} ({schema}, protobuf) not advertised: {advertised:?}"
        );
    }

    // Decoded at the published rate, with the published values.
    let rays = RayTable::builtin();
    let steps = sent + 50;
    let positions: Vec<[f64; 3]> =
        (0..steps).map(|s| demo_telemetry(0, s, &rays).base_pos.map(f64::from)).collect();
    let cloud_bytes: Vec<usize> = (0..steps).map(|s| rays.points(&demo_telemetry(0, s, &rays).rays).len() * 12).collect();
    for suffix in ["pose", "rays"] {
        let s = &v["streams"][format!("{key}/{suffix}")];
        let (count, rate) = (s["count"].as_u64().unwrap_or(0), s["rate_log_time"].as_f64().unwrap_or(0.0));
        let wall = s["rate_wall"].as_f64().unwrap_or(0.0);
        println!("{suffix}: {count} messages decoded, {rate:.2} Hz by log time, {wall:.2} Hz by the client's clock");
        assert!(count >= 150, "{suffix}: only {count} messages in 4 s");
        assert!((rate - RATE_HZ).abs() / RATE_HZ < 0.05, "{suffix}: {rate:.2} Hz, published at {RATE_HZ} Hz");
        assert!((wall - RATE_HZ).abs() / RATE_HZ < 0.1, "{suffix}: {wall:.2} Hz at the client, published at {RATE_HZ} Hz");
        for sample in s["samples"].as_array().expect("samples") {
            if suffix == "pose" {
                assert_eq!(sample["frame_id"], "world");
                let p: [f64; 3] = serde_json::from_value(sample["position"].clone()).expect("position");
                let nearest = positions
                    .iter()
                    .map(|q| (0..3).map(|k| (q[k] - p[k]).abs()).fold(0.0, f64::max))
                    .fold(f64::INFINITY, f64::min);
                assert!(nearest < 1e-6, "decoded position {p:?} was never published (nearest off by {nearest})");
            } else {
                assert_eq!(sample["frame_id"].as_str(), Some(format!("{key}/base").as_str()));
                assert_eq!(sample["point_stride"], 12);
                assert_eq!(sample["fields"], serde_json::json!(["x", "y", "z"]));
                let bytes = sample["bytes"].as_u64().expect("bytes") as usize;
                assert!(bytes > 0 && cloud_bytes.contains(&bytes), "a cloud of {bytes} bytes was never published");
            }
        }
    }
    let _ = hub.close();
}
