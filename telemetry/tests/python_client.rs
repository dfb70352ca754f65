//! `examples/python/telemetry_client.py` against a Rust publisher on
//! 127.0.0.1, with the project venv's interpreter (`LPNAV_PYTHON_VENV`,
//! default `<repo>/.deps/pyvenv/bin/python`). Fails, naming the set-up
//! command, when that interpreter is absent.
mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[test]
fn python_client_decodes_live_telemetry() {
    let python = common::python();
    let (hub, endpoint) = common::hub("robot-sim");
    let publishers = common::demo_publishers(&hub, "pyrobot", 1);
    let stop = Arc::new(AtomicBool::new(false));
    let publishing = common::publish_until(publishers, 50.0, Arc::clone(&stop));

    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/python/telemetry_client.py");
    let mut child = Command::new(&python)
        .arg(&script)
        .args(["--connect", &endpoint, "--key", "lpnav/pyrobot/telemetry/**", "--count", "5"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the python client");
    let stdout = child.stdout.take().expect("stdout");
    let lines = std::thread::spawn(move || BufReader::new(stdout).lines().map_while(Result::ok).collect::<Vec<_>>());
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(status) = child.try_wait().expect("poll python") {
            break status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("python client did not print 5 messages within 30 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    stop.store(true, Ordering::Relaxed);
    let sent = publishing.join().expect("publisher thread");
    let lines = lines.join().expect("stdout reader");
    let mut stderr = String::new();
    if let Some(mut e) = child.stderr.take() {
        let _ = std::io::Read::read_to_string(&mut e, &mut stderr);
    }
    assert!(status.success(), "python client failed: {stderr}");
    assert_eq!(lines.len(), 5, "{lines:?}");
    let mut last_seq = None;
    for line in &lines {
        let v: serde_json::Value = serde_json::from_str(line).unwrap_or_else(|e| panic!("{line}: {e}"));
        assert_eq!(v["key"], "lpnav/pyrobot/telemetry/s0");
        assert_eq!(v["kind"], 5);
        assert_eq!(v["run_id"], "test");
        assert_eq!(v["sender_id"], "s0");
        assert_eq!(v["mode"].as_str().map(|m| m.starts_with("walk")), Some(true), "{line}");
        let seq = v["seq"].as_u64().expect("seq");
        assert_eq!(v["step"].as_u64(), Some(seq), "demo step equals seq");
        if let Some(prev) = last_seq {
            assert_eq!(seq, prev + 1, "consecutive messages");
        }
        last_seq = Some(seq);
        assert!(v["latency_ms"].as_f64().is_some_and(|l| l < 1000.0), "{line}");
        assert!(v["nearest_ray"].as_f64().is_some_and(|r| (0.0..=1.0).contains(&r)), "{line}");
    }
    println!("python client decoded {} of {sent} messages: {}", lines.len(), lines[0]);
    let _ = hub.close();
}
