//! Shared set-up: a publishing peer on a free loopback port and demo streams.
#![allow(dead_code)]
use lpnav_bus::{free_loopback_endpoint, Bus, BusConfig, Publisher};
use lpnav_proto::envelope::Envelope;
use lpnav_proto::keys::Keys;
use lpnav_proto::messages::Telemetry;
use lpnav_telemetry::demo::demo_telemetry;
use lpnav_telemetry::RayTable;
use std::time::{Duration, Instant};

/// A peer listening on a fresh loopback endpoint (returned too).
pub fn hub(sender: &str) -> (Bus, String) {
    let endpoint = free_loopback_endpoint().expect("free port");
    let bus =
        Bus::open(&BusConfig::loopback("test", &[endpoint.as_str()], &[]).with_sender(sender))
            .expect("open hub");
    (bus, endpoint)
}

/// A peer connected to `endpoint`, listening on a free loopback port so that
/// gossip can connect the members to each other (peers do not forward for
/// other peers: without their own listener, two members could not talk).
pub fn member(endpoint: &str, sender: &str) -> Bus {
    let config = BusConfig::loopback("test", &["tcp/127.0.0.1:0"], &[endpoint]);
    Bus::open(&config.with_sender(sender)).expect("open member")
}

/// Asserts two decoded streams are equal, reporting the first difference
/// briefly (a full Telemetry dump is thousands of lines).
pub fn assert_same_stream(
    got: &[(String, Envelope<Telemetry>)],
    want: &[(String, Envelope<Telemetry>)],
    what: &str,
) {
    assert_eq!(
        got.len(),
        want.len(),
        "{what}: {} messages, expected {}",
        got.len(),
        want.len()
    );
    if let Some(i) = got.iter().zip(want).position(|(g, w)| g != w) {
        panic!(
            "{what}: message {i} differs: got {} seq {}, expected {} seq {}",
            got[i].0, got[i].1.header.seq, want[i].0, want[i].1.header.seq
        );
    }
}

/// Demo publishers for `streams` streams of source `source`.
pub fn demo_publishers(
    bus: &Bus,
    source: &str,
    streams: usize,
) -> Vec<(String, Publisher<Telemetry>)> {
    let keys = Keys::new(source).expect("source");
    (0..streams)
        .map(|i| {
            let key = keys.telemetry(&format!("s{i}"));
            let p = bus
                .publisher_as::<Telemetry>(&key, &format!("s{i}"))
                .expect("publisher");
            (key, p)
        })
        .collect()
}

/// Publishes one message per stream per tick at `rate_hz` for `duration`;
/// returns what was sent (key, seq, send instant) in order.
pub fn publish_for(
    publishers: &[(String, Publisher<Telemetry>)],
    rate_hz: f64,
    duration: Duration,
) -> Vec<(String, u64, Instant)> {
    publish_from(publishers, 0, rate_hz, duration)
}

/// [`publish_for`] whose demo step counter starts at `first_step`, so a caller
/// publishing in chunks keeps one step sequence (step == seq per stream).
pub fn publish_from(
    publishers: &[(String, Publisher<Telemetry>)],
    first_step: u64,
    rate_hz: f64,
    duration: Duration,
) -> Vec<(String, u64, Instant)> {
    let rays = RayTable::builtin();
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let start = Instant::now();
    let mut sent = Vec::new();
    let mut tick = 0u64;
    while start.elapsed() < duration {
        let step = first_step + tick;
        for (i, (key, p)) in publishers.iter().enumerate() {
            let seq = p.send(&demo_telemetry(i, step, &rays)).expect("send");
            sent.push((key.clone(), seq, Instant::now()));
        }
        tick += 1;
        if let Some(wait) =
            (start + period.mul_f64(tick as f64)).checked_duration_since(Instant::now())
        {
            std::thread::sleep(wait);
        }
    }
    sent
}

/// Waits until every publisher has a matching subscriber.
pub fn await_subscribers(publishers: &[(String, Publisher<Telemetry>)]) {
    for (key, p) in publishers {
        assert!(
            p.wait_for_subscribers(Duration::from_secs(15))
                .expect("matching"),
            "no subscriber on {key} within 15 s"
        );
    }
}

pub fn decode_all(messages: &[(String, Vec<u8>)]) -> Vec<(String, Envelope<Telemetry>)> {
    messages
        .iter()
        .map(|(k, b)| {
            (
                k.clone(),
                lpnav_proto::envelope::decode::<Telemetry>(b).expect("decodes"),
            )
        })
        .collect()
}

/// The Python interpreter of the project venv (`LPNAV_PYTHON=1
/// scripts/setup.sh`, which `scripts/test.sh` runs). A missing venv fails
/// the test that needs it, naming what to run: it never passes silently.
pub fn python() -> std::path::PathBuf {
    let path = std::env::var_os("LPNAV_PYTHON_VENV")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../.deps/pyvenv/bin/python")
        });
    assert!(
        path.exists(),
        "the project venv's python is missing at {}: run `LPNAV_PYTHON=1 scripts/setup.sh` (or set LPNAV_PYTHON_VENV)",
        path.display()
    );
    path
}

/// Publishes demo telemetry at `rate_hz` on one step counter until `stop`
/// is set (the demo step then equals the envelope seq however slowly a
/// client starts); the thread returns how many steps it sent.
pub fn publish_until(
    publishers: Vec<(String, Publisher<Telemetry>)>,
    rate_hz: f64,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let mut sent = 0u64;
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            sent += publish_from(&publishers, sent, rate_hz, Duration::from_millis(200)).len() as u64;
        }
        sent
    })
}
