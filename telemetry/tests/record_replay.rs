//! Recording real Zenoh traffic on 127.0.0.1 to MCAP, reading it back (with
//! the mcap crate and, when the project venv exists, Python's `mcap`),
//! replaying it, and recovering the file of a recorder killed with SIGKILL.
mod common;

use lpnav_telemetry::record::{record, Compression, RecordOptions};
use lpnav_telemetry::replay::{read_recording, replay, ReplayOptions};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const RATE_HZ: f64 = 50.0;

fn per_key(sent: &[(String, u64, Instant)]) -> BTreeMap<String, u64> {
    let mut counts = BTreeMap::new();
    for (k, _, _) in sent {
        *counts.entry(k.clone()).or_insert(0) += 1;
    }
    counts
}

#[test]
fn record_read_back_and_replay_equal_the_original() {
    let (hub, endpoint) = common::hub("publisher");
    let recorder_bus = common::member(&endpoint, "recorder");
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("telemetry.mcap");

    let stop = Arc::new(AtomicBool::new(false));
    let recording = {
        let (stop, path) = (Arc::clone(&stop), path.clone());
        std::thread::spawn(move || {
            let options = RecordOptions { compression: Compression::Zstd, ..Default::default() };
            let summary = record(&recorder_bus, &path, &options, &stop).expect("record");
            (summary, recorder_bus)
        })
    };
    let publishers = common::demo_publishers(&hub, "robot", 2);
    common::await_subscribers(&publishers);
    let sent = common::publish_for(&publishers, RATE_HZ, Duration::from_secs(3));
    std::thread::sleep(Duration::from_millis(500));
    stop.store(true, Ordering::Relaxed);
    let (summary, recorder_bus) = recording.join().expect("recorder thread");
    assert_eq!(summary.messages, sent.len() as u64, "{summary}");
    assert!(summary.chunks_flushed >= 6, "chunks must end at least twice a second: {summary:?}");

    // Read back with the mcap crate (streaming, no summary needed).
    let contents = read_recording(&path).expect("read back");
    assert!(contents.stopped_early.is_none(), "a finished file reads to its end: {:?}", contents.stopped_early);
    assert!(contents.complete, "a finished recording has its footer");
    let expected = per_key(&sent);
    assert_eq!(expected.len(), 2);
    for (key, &n) in &expected {
        assert_eq!(contents.per_topic.get(key), Some(&n), "raw channel {key}");
        assert_eq!(contents.schemas[key], "lpnav.Telemetry");
        for (suffix, schema) in [
            ("pose", "foxglove.PoseInFrame"),
            ("tf", "foxglove.FrameTransform"),
            ("rays", "foxglove.PointCloud"),
        ] {
            let topic = format!("{key}/{suffix}");
            assert_eq!(contents.per_topic.get(&topic), Some(&n), "{topic}");
            assert_eq!(contents.schemas[&topic], schema);
        }
        let scene = format!("{key}/scene");
        assert!(contents.per_topic.get(&scene).is_some_and(|&c| c >= 3), "goal scene at least once a second");
        assert_eq!(contents.schemas[&scene], "foxglove.SceneUpdate");

        // Recorded rate within 5% of the publish rate, by log time.
        let times: Vec<u64> = contents.raw.iter().filter(|m| &m.topic == key).map(|m| m.log_time).collect();
        let span_s = (times[times.len() - 1] - times[0]) as f64 / 1e9;
        let rate = (times.len() - 1) as f64 / span_s;
        assert!((rate - RATE_HZ).abs() / RATE_HZ < 0.05, "{key}: recorded {rate:.2} Hz, published {RATE_HZ} Hz");
    }

    // The same file through Python's mcap reader.
    let python = common::python();
    let script = "import sys, json\nfrom mcap.reader import make_reader\n\
                  counts = {}\n\
                  with open(sys.argv[1], 'rb') as f:\n    r = make_reader(f)\n    \
                  for schema, channel, message in r.iter_messages():\n        \
                  counts[channel.topic] = counts.get(channel.topic, 0) + 1\n    \
                  s = r.get_summary()\n    \
                  print(json.dumps({'counts': counts, 'chunks': len(s.chunk_indexes), 'schemas': sorted(x.name for x in s.schemas.values())}))\n";
    let out = std::process::Command::new(&python).arg("-c").arg(script).arg(&path).output().expect("run python");
    assert!(out.status.success(), "python mcap failed: {}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("python json");
    let counts: BTreeMap<String, u64> = serde_json::from_value(v["counts"].clone()).expect("counts");
    assert_eq!(counts, contents.per_topic, "Python mcap sees what the Rust reader sees");
    assert!(v["chunks"].as_u64().is_some_and(|c| c >= 6));
    println!("python mcap: {} topics, {} chunks, schemas {}", counts.len(), v["chunks"], v["schemas"]);

    // Replay into a fresh subscriber at the recorded pace.
    let watcher = recorder_bus.raw_subscriber("lpnav/robot/telemetry/**").expect("subscribe");
    let replayer = common::member(&endpoint, "replayer");
    let started = Instant::now();
    let options = ReplayOptions { speed: 1.0, wait_for_subscriber: Duration::from_secs(10), progress: false };
    let replayed = replay(&replayer, &path, &options, &AtomicBool::new(false)).expect("replay");
    let took = started.elapsed();
    assert_eq!(replayed.messages, sent.len() as u64);
    let span = replayed.recorded_span.as_secs_f64();
    assert!((replayed.elapsed.as_secs_f64() - span).abs() < 0.1 * span + 0.3, "replay took {took:?} for a {span:.2} s recording");

    let mut received = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    while received.len() < sent.len() && Instant::now() < deadline {
        if let Some(s) = watcher.recv_timeout(Duration::from_millis(200)).expect("recv") {
            received.push((s.key, s.payload));
        }
    }
    let original: Vec<(String, Vec<u8>)> = contents.raw.iter().map(|m| (m.topic.clone(), m.data.clone())).collect();
    common::assert_same_stream(&common::decode_all(&received), &common::decode_all(&original), "replay vs recording");
    let sent_order: Vec<(String, u64)> = sent.iter().map(|(k, s, _)| (k.clone(), *s)).collect();
    let replayed_order: Vec<(String, u64)> =
        common::decode_all(&received).into_iter().map(|(k, e)| (k, e.header.seq)).collect();
    assert_eq!(replayed_order, sent_order, "same keys and sequence numbers, in publish order");
    let _ = replayer.close();
    let _ = hub.close();
}

#[test]
fn a_recorder_killed_with_sigkill_leaves_its_flushed_chunks() {
    let (hub, endpoint) = common::hub("publisher");
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("killed.mcap");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_lpnav-telemetry"))
        .args(["--connect", &endpoint, "--no-listen", "record"])
        .arg(&path)
        .args(["--compression", "lz4"])
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("spawn the recorder");
    let publishers = common::demo_publishers(&hub, "robot", 1);
    common::await_subscribers(&publishers);
    let sent = common::publish_for(&publishers, RATE_HZ, Duration::from_secs(3));
    let killed_at = Instant::now();
    child.kill().expect("SIGKILL the recorder");
    let _ = child.wait();

    let contents = read_recording(&path).expect("read the killed recorder's file");
    println!(
        "killed recorder: {} of {} messages recovered, reading stopped: {:?}",
        contents.raw.len(),
        sent.len(),
        contents.stopped_early
    );
    assert!(!contents.complete, "a killed recorder writes no footer");
    let recovered: std::collections::BTreeSet<u64> = contents
        .raw
        .iter()
        .map(|m| lpnav_proto::envelope::peek(&m.data).expect("recovered bytes are envelopes").1.seq)
        .collect();
    let old_enough: Vec<u64> = sent
        .iter()
        .filter(|(_, _, at)| killed_at.duration_since(*at) > Duration::from_millis(1000))
        .map(|(_, seq, _)| *seq)
        .collect();
    assert!(old_enough.len() > 80, "at least two seconds of messages predate the kill by over 1 s");
    let lost: Vec<u64> = old_enough.iter().copied().filter(|s| !recovered.contains(s)).collect();
    assert!(lost.is_empty(), "messages older than 1 s before the kill are missing: {lost:?}");
    // Recovered messages are a gap-free prefix of what was sent.
    let max = recovered.iter().max().copied().unwrap_or(0);
    assert_eq!(recovered.len() as u64, max + 1);
    let _ = hub.close();
}
