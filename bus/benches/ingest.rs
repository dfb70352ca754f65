//! Bus throughput and latency on loopback, printed as a markdown table.
//!
//! `cargo bench -p lpnav-bus --bench ingest` (env `LPNAV_BENCH_QUICK=1` for a
//! short run). Publisher and subscribers are separate Zenoh sessions in one
//! process, connected over TCP on 127.0.0.1.
//!
//! 1. raw Zenoh bytes/s for 1 MiB payloads;
//! 2. the same through the typed envelope with a ~1 MiB TrajectoryChunk,
//!    encode and decode included;
//! 3. weights broadcast latency (header timestamp to decoded at the
//!    subscriber) to 64 subscriber sessions, p50/p99, with a loss count.
//!
//! 1 and 2 run both with shared memory off in every session (TCP only, as
//! between machines) and with lpnav's default same-host shared memory
//! (lpnav_bus::shm); 3 runs with shared memory, and once more TCP only.
use lpnav_bus::{free_loopback_endpoint, Bus, BusConfig};
use lpnav_proto::envelope::now_ns;
use lpnav_proto::messages::{NamedTensor, TrajectoryChunk, WeightsUpdate};
use lpnav_proto::F32Array;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

const MIB: usize = 1 << 20;

fn quick() -> bool {
    std::env::var_os("LPNAV_BENCH_QUICK").is_some()
}

/// Hub listening on a free loopback port; members connect to it only (no
/// gossip, so 64 members do not build a 64x64 mesh).
fn hub_and_members(run: &str, members: usize, transport: Transport) -> (Bus, Vec<Bus>) {
    let endpoint = free_loopback_endpoint().expect("free port");
    let shm = transport == Transport::SharedMemory;
    let no_gossip = |c: BusConfig| {
        c.with_zenoh("scouting/gossip/enabled", false.into()).with_zenoh("transport/shared_memory/enabled", shm.into())
    };
    let hub = Bus::open(&no_gossip(BusConfig::loopback(run, &[endpoint.as_str()], &[]))).expect("open hub");
    let handles: Vec<_> = (0..members)
        .map(|i| {
            let cfg = no_gossip(BusConfig::loopback(run, &[], &[endpoint.as_str()])).with_sender(&format!("m{i}"));
            std::thread::spawn(move || Bus::open(&cfg).expect("open member"))
        })
        .collect();
    let members = handles.into_iter().map(|h| h.join().expect("open thread")).collect();
    (hub, members)
}

/// How same-host sessions move large payloads.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Transport {
    /// Shared memory off in every session: bytes through loopback TCP, as
    /// between machines.
    Network,
    /// lpnav's default: large payloads written once into shared memory
    /// (lpnav_bus::shm), TCP carries descriptors.
    SharedMemory,
}

impl Transport {
    fn label(self) -> &'static str {
        match self {
            Transport::Network => "TCP only",
            Transport::SharedMemory => "shared memory",
        }
    }
}

struct Row {
    what: String,
    value: String,
    note: String,
}

/// One throughput run: bytes and messages moved in `secs`.
#[derive(Clone, Copy)]
struct Throughput {
    bytes: usize,
    messages: usize,
    secs: f64,
}

impl Throughput {
    fn mib_per_s(&self) -> f64 {
        self.bytes as f64 / MIB as f64 / self.secs
    }
    fn per_s(&self) -> f64 {
        self.messages as f64 / self.secs
    }
}

/// The run with the median MiB/s.
fn median(mut runs: Vec<Throughput>) -> Throughput {
    runs.sort_by(|a, b| a.mib_per_s().total_cmp(&b.mib_per_s()));
    runs[runs.len() / 2]
}

fn spread(runs: &[Throughput]) -> String {
    let (lo, hi) = runs.iter().fold((f64::INFINITY, 0f64), |(lo, hi), r| (lo.min(r.mib_per_s()), hi.max(r.mib_per_s())));
    format!("{lo:.0}-{hi:.0}")
}

fn raw_throughput(count: usize, transport: Transport) -> Throughput {
    let (hub, mut members) = hub_and_members("rawbench", 1, transport);
    let receiver = members.pop().expect("member");
    let key = "lpnav/rawbench/traj/bench";
    let sub = receiver.raw_subscriber(key).expect("sub");
    let publisher = hub.raw_publisher(key).expect("pub");
    let payload = vec![0xA5u8; MIB];
    // Route warm-up: send until one arrives, then drain.
    loop {
        publisher.send(vec![0u8; 8]).expect("probe");
        if sub.recv_timeout(Duration::from_millis(50)).expect("recv").is_some() {
            break;
        }
    }
    std::thread::sleep(Duration::from_millis(100));
    while sub.try_recv().expect("drain").is_some() {}

    let start = Instant::now();
    let sender = std::thread::spawn(move || {
        for _ in 0..count {
            // What a typed publisher does with its bytes: into shared memory
            // when the session has it on, straight to Zenoh otherwise.
            publisher.send_large(payload.clone()).expect("send");
        }
        hub
    });
    let mut bytes = 0usize;
    for _ in 0..count {
        let s = sub.recv_timeout(Duration::from_secs(30)).expect("recv").expect("raw message lost");
        bytes += s.payload.len();
    }
    let secs = start.elapsed().as_secs_f64();
    let hub = sender.join().expect("sender");
    let _ = receiver.close();
    let _ = hub.close();
    Throughput { bytes, messages: count, secs }
}

fn trajectory_chunk(seq: u64) -> TrajectoryChunk {
    // The backbone's real widths: obs 289, critic 371 of which the first
    // 289 repeat the obs and are not sent, 29 actions; 24 steps x 26 envs
    // make ~1.1 MiB, beside the raw row's 1 MiB.
    let (t, n, o, c, a) = (24u32, CHUNK_ENVS, 289u32, 371u32, 29u32);
    let prefix = o;
    let fill = |shape: &[u32]| {
        let len: usize = shape.iter().map(|&d| d as usize).product();
        F32Array::new(shape.to_vec(), (0..len).map(|i| ((i as u64 + seq) % 1000) as f32 * 1e-3).collect())
    };
    TrajectoryChunk {
        actor_id: "bench".into(),
        policy_version: seq,
        learner_epoch: 1,
        num_envs: n,
        num_steps: t,
        critic_shared_prefix: prefix,
        obs: fill(&[t, n, o]),
        critic_obs: fill(&[t, n, c - prefix]),
        actions: fill(&[t, n, a]),
        log_probs: fill(&[t, n]),
        action_mean: fill(&[t, n, a]),
        action_std: fill(&[a]),
        values: fill(&[t, n]),
        rewards: fill(&[t, n]),
        dones: F32Array::zeros(&[t, n]),
        timeouts: F32Array::zeros(&[t, n]),
        timeout_critic_obs: F32Array::zeros(&[0, c]),
        last_critic_obs: fill(&[n, c]),
    }
}

const CHUNK_ENVS: u32 = 26;
/// Env steps in one [`trajectory_chunk`].
const CHUNK_ENV_STEPS: usize = 24 * CHUNK_ENVS as usize;

fn typed_throughput(count: usize, transport: Transport) -> Throughput {
    let (hub, mut members) = hub_and_members("typedbench", 1, transport);
    let receiver = members.pop().expect("member");
    let sub = receiver.subscribe::<TrajectoryChunk>(&receiver.keys().traj_all()).expect("sub");
    let publisher = hub.publisher::<TrajectoryChunk>(&hub.keys().traj("bench")).expect("pub");
    let chunk = trajectory_chunk(0);
    let encoded_len = lpnav_proto::envelope::encode(&lpnav_proto::Header::new("x", "y", 0), &chunk).expect("encode").len();
    loop {
        publisher.send(&chunk).expect("probe");
        if sub.recv_timeout(Duration::from_millis(200)).expect("recv").is_some() {
            break;
        }
    }
    std::thread::sleep(Duration::from_millis(200));
    while sub.try_recv().expect("drain").is_some() {}

    let start = Instant::now();
    let sender = std::thread::spawn(move || {
        for _ in 0..count {
            publisher.send(&chunk).expect("send");
        }
        hub
    });
    for _ in 0..count {
        let env = sub.recv_timeout(Duration::from_secs(30)).expect("recv").expect("chunk lost");
        assert_eq!(env.message.num_envs, CHUNK_ENVS);
    }
    let secs = start.elapsed().as_secs_f64();
    let hub = sender.join().expect("sender");
    let stats = sub.stats();
    assert_eq!(stats.missing, 0, "typed chunks went missing");
    let _ = receiver.close();
    let _ = hub.close();
    Throughput { bytes: count * encoded_len, messages: count, secs }
}

/// Raw and typed runs interleaved (`rounds` each, both transports), so
/// machine noise (the raw row alone varied 0.8-2.0 GiB/s between runs here)
/// hits all alike; each ratio is of the medians of one transport.
fn ingest_rows(count: usize, rounds: usize) -> Vec<Row> {
    let transports = [Transport::Network, Transport::SharedMemory];
    let (mut raw, mut typed) = ([vec![], vec![]], [vec![], vec![]]);
    for _ in 0..rounds {
        for (i, &transport) in transports.iter().enumerate() {
            raw[i].push(raw_throughput(count, transport));
            typed[i].push(typed_throughput(count, transport));
        }
    }
    let encoded_len = typed[0][0].bytes / typed[0][0].messages;
    let mut rows = Vec::new();
    for (i, transport) in transports.into_iter().enumerate() {
        let (spread_raw, spread_typed) = (spread(&raw[i]), spread(&typed[i]));
        let (r, t) = (median(std::mem::take(&mut raw[i])), median(std::mem::take(&mut typed[i])));
        rows.push(Row {
            what: format!("raw Zenoh, 1 MiB payloads, {}", transport.label()),
            value: format!("{:.0} MiB/s ({:.0} msg/s)", r.mib_per_s(), r.per_s()),
            note: format!("median of {rounds} interleaved runs ({spread_raw} MiB/s) x {count} messages, none lost"),
        });
        rows.push(Row {
            what: format!(
                "typed envelope, TrajectoryChunk {:.2} MiB (encode+decode+validate), {}",
                encoded_len as f64 / MIB as f64,
                transport.label()
            ),
            value: format!(
                "{:.0} MiB/s ({:.0} chunks/s = {:.0}k env-steps/s)",
                t.mib_per_s(),
                t.per_s(),
                t.per_s() * CHUNK_ENV_STEPS as f64 / 1e3
            ),
            note: format!("median of {rounds} ({spread_typed} MiB/s) x {count} chunks, no missing seq"),
        });
        rows.push(Row {
            what: format!("typed / raw, {}", transport.label()),
            value: format!("{:.2}", t.mib_per_s() / r.mib_per_s()),
            note: "goal >= 0.8 of raw and >= 410k env-steps/s".into(),
        });
    }
    rows
}

/// The envelope codec alone (no network), for the typed row's overhead.
fn codec_only(count: usize) -> Row {
    let chunk = trajectory_chunk(0);
    let header = lpnav_proto::Header::new("bench", "bench", 0);
    let start = Instant::now();
    let mut bytes = Vec::new();
    for _ in 0..count {
        bytes = lpnav_proto::envelope::encode(&header, &chunk).expect("encode");
    }
    let encode_s = start.elapsed().as_secs_f64();
    let start = Instant::now();
    for _ in 0..count {
        let env = lpnav_proto::envelope::decode::<TrajectoryChunk>(&bytes).expect("decode");
        assert_eq!(env.message.num_steps, 24);
    }
    let decode_s = start.elapsed().as_secs_f64();
    let mib = (count * bytes.len()) as f64 / MIB as f64;
    Row {
        what: "envelope codec only (same chunk, one thread, no network)".into(),
        value: format!("encode {:.0} MiB/s, decode+validate {:.0} MiB/s", mib / encode_s, mib / decode_s),
        note: format!("{count} chunks each way"),
    }
}

fn weights(bytes: usize, version: u64) -> WeightsUpdate {
    let n = (bytes / 4).max(1);
    let data = (0..n).map(|i| ((i as u64 + version) % 977) as f32 * 1e-3).collect();
    WeightsUpdate::new("backbone", version, "bench", vec![NamedTensor { name: "w".into(), value: F32Array::new(vec![n as u32], data) }])
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[rank.min(sorted.len() - 1)]
}

fn broadcast_latency(subscribers: usize, bytes: usize, rounds: usize, transport: Transport) -> Vec<Row> {
    let (hub, members) = hub_and_members("wbench", subscribers, transport);
    let key = hub.keys().weights("backbone");
    let publisher = hub.publisher::<WeightsUpdate>(&key).expect("pub");
    let subs: Vec<_> = members.iter().map(|m| m.subscribe::<WeightsUpdate>(&key).expect("sub")).collect();
    // Warm-up until every subscriber has a route (version 0 is the probe).
    let probe = weights(64, 0);
    let mut ready = vec![false; subscribers];
    let deadline = Instant::now() + Duration::from_secs(30);
    while ready.iter().any(|r| !r) {
        assert!(Instant::now() < deadline, "subscribers not routed within 30 s");
        publisher.send(&probe).expect("probe");
        std::thread::sleep(Duration::from_millis(20));
        for (r, s) in ready.iter_mut().zip(&subs) {
            while s.try_recv().expect("recv").is_some() {
                *r = true;
            }
        }
    }
    // Then one full-size message to everyone, untimed: the publisher creates
    // its shared-memory pool on its first large message and each subscriber
    // maps the segment on its first reception (once per process in
    // training; the first broadcast's cost is reported separately).
    let first_started = Instant::now();
    publisher.send(&weights(bytes, 0)).expect("first full-size message");
    for s in &subs {
        s.recv_timeout(Duration::from_secs(10)).expect("recv").expect("first full-size message lost");
    }
    let first_ms = first_started.elapsed().as_secs_f64() * 1e3;
    std::thread::sleep(Duration::from_millis(200));
    for s in &subs {
        while s.try_recv().expect("drain").is_some() {}
    }

    // One thread per subscriber, as each would be its own actor process.
    let barrier = Arc::new(Barrier::new(subscribers + 1));
    let delivered = Arc::new(AtomicUsize::new(0));
    let threads: Vec<_> = subs
        .into_iter()
        .map(|sub| {
            let barrier = Arc::clone(&barrier);
            let delivered = Arc::clone(&delivered);
            std::thread::spawn(move || {
                barrier.wait();
                let mut latencies_ms = Vec::with_capacity(rounds);
                let mut got = 0usize;
                while got < rounds {
                    match sub.recv_timeout(Duration::from_secs(10)).expect("recv") {
                        Some(env) if env.message.version == 0 => continue,
                        Some(env) => {
                            latencies_ms.push(now_ns().saturating_sub(env.header.timestamp_ns) as f64 / 1e6);
                            got += 1;
                            delivered.fetch_add(1, Ordering::Relaxed);
                        }
                        None => break, // lost: counted below
                    }
                }
                latencies_ms
            })
        })
        .collect();
    barrier.wait();
    let updates: Vec<_> = (1..=rounds as u64).map(|v| weights(bytes, v)).collect();
    let mut round_ms = Vec::with_capacity(rounds);
    for (round, update) in updates.iter().enumerate() {
        let sent_at = Instant::now();
        publisher.send(update).expect("send");
        // Broadcasts are periodic in training (one per PPO iteration, seconds
        // apart): wait for the round to land everywhere before the next, so
        // each is measured on its own rather than queued behind the last.
        let target = (round + 1) * subscribers;
        let deadline = Instant::now() + Duration::from_secs(10);
        while delivered.load(Ordering::Relaxed) < target && Instant::now() < deadline {
            std::thread::sleep(Duration::from_micros(200));
        }
        round_ms.push(sent_at.elapsed().as_secs_f64() * 1e3);
        std::thread::sleep(Duration::from_millis(20));
    }
    round_ms.sort_by(|a, b| a.total_cmp(b));
    let mut all = Vec::new();
    for t in threads {
        all.extend(t.join().expect("subscriber thread"));
    }
    let expected = subscribers * rounds;
    let lost = expected - all.len();
    all.sort_by(|a, b| a.total_cmp(b));
    drop(members);
    let _ = hub.close();
    vec![Row {
        what: format!("weights broadcast {} to {subscribers} subscribers, {}", human(bytes), transport.label()),
        value: format!(
            "p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            percentile(&all, 50.0),
            percentile(&all, 99.0),
            all.last().copied().unwrap_or(f64::NAN)
        ),
        note: format!(
            "{rounds} rounds, {} deliveries, {lost} lost; all {subscribers} done in p50 {:.1} ms; \
             first full-size message (pool set-up, untimed above) {first_ms:.0} ms",
            all.len(),
            percentile(&round_ms, 50.0)
        ),
    }]
}

fn human(bytes: usize) -> String {
    if bytes >= MIB {
        format!("{:.2} MiB", bytes as f64 / MIB as f64)
    } else {
        format!("{} KiB", bytes / 1024)
    }
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` passes nothing
    // else we need: run a minimal pass then so the target stays cheap in CI.
    let smoke = std::env::args().all(|a| a != "--bench");
    let (messages, rounds) = if smoke {
        (5, 3)
    } else if quick() {
        (50, 10)
    } else {
        (300, 40)
    };
    // Raw loopback TCP alone swings 0.8-1.7 GiB/s between runs here: many
    // short interleaved rounds give the medians (and so the ratio) more to
    // stand on than a few long ones.
    let (ingest_messages, ingest_rounds) = if smoke { (messages, 1) } else if quick() { (messages, 5) } else { (100, 15) };
    let mut rows = ingest_rows(ingest_messages, ingest_rounds);
    rows.push(codec_only(messages));
    // The backbone's real weights, measured from a checkpoint: the policy
    // part the learner broadcasts (actor + its normaliser, 1.06 MiB) and
    // everything (plus the critic, 2.26 MiB; `broadcast_critic = true`).
    let (policy_weights, all_weights) = (1_110_000, 2_370_000);
    rows.extend(broadcast_latency(64, 64 * 1024, rounds, Transport::SharedMemory));
    rows.extend(broadcast_latency(64, policy_weights, rounds, Transport::SharedMemory));
    rows.extend(broadcast_latency(8, all_weights, rounds, Transport::SharedMemory));
    rows.extend(broadcast_latency(64, all_weights, rounds, Transport::SharedMemory));
    rows.extend(broadcast_latency(64, policy_weights, rounds, Transport::Network));
    println!("\n| bus benchmark (loopback, {} cores) | result | notes |", std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0));
    println!("|---|---|---|");
    for r in rows {
        println!("| {} | {} | {} |", r.what, r.value, r.note);
    }
}
