//! Real Zenoh sessions on 127.0.0.1 in one test process: each test builds
//! its own two-peer topology on an OS-chosen port (never the hub port).
use lpnav_bus::{free_loopback_endpoint, AliveEvent, Bus, BusConfig, RawPublisher, Subscriber};
use lpnav_proto::envelope::{self, Header, WireMessage};
use lpnav_proto::keys::AliveRole;
use lpnav_proto::messages::{NamedTensor, NavGoal, Telemetry, WeightsUpdate};
use lpnav_proto::F32Array;
use std::time::{Duration, Instant};

/// A listening peer and a peer connected to it, on the same run.
fn pair(run: &str) -> (Bus, Bus) {
    let endpoint = free_loopback_endpoint().expect("free port");
    let a = Bus::open(&BusConfig::loopback(run, &[endpoint.as_str()], &[]).with_sender("peer-a")).expect("open a");
    let b = Bus::open(&BusConfig::loopback(run, &[], &[endpoint.as_str()]).with_sender("peer-b")).expect("open b");
    (a, b)
}

/// Subscriptions propagate asynchronously: publish `probe` on a sibling key
/// until the subscriber (declared on a wildcard covering both) sees it.
fn await_route<M: WireMessage + Clone>(probe_pub: &RawPublisher, probe: &M, sub: &Subscriber<M>) {
    // The probe names the run of its key: a foreign-run envelope is dropped.
    let run = lpnav_bus::run_of_key(probe_pub.key()).unwrap_or("probe");
    let header = Header::new(run, "probe", 0);
    let bytes = envelope::encode(&header, probe).expect("encode probe");
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        probe_pub.send(bytes.clone()).expect("send probe");
        if sub.recv_timeout(Duration::from_millis(50)).expect("recv").is_some() {
            // Drain the probes still in flight.
            std::thread::sleep(Duration::from_millis(100));
            while sub.try_recv().expect("drain").is_some() {}
            return;
        }
    }
    panic!("no route to the subscriber on `{}` within 10 s", sub.key_expr());
}

fn telemetry(step: u64) -> Telemetry {
    Telemetry {
        time_s: step as f64 * 0.02,
        step,
        base_pos: [step as f32 * 0.01, 0.0, 0.78],
        base_quat: [1.0, 0.0, 0.0, 0.0],
        base_lin_vel: [0.5, 0.0, 0.0],
        base_ang_vel: [0.0; 3],
        yaw: 0.0,
        cmd_goal: Default::default(),
        cmd_planner: Default::default(),
        cmd_filtered: Default::default(),
        filter: Default::default(),
        rays: vec![1.0; 192],
        goal_body: [1.0, 0.0],
        goal_world: [1.0, 0.0],
        contact_brush: false,
        hard_collision: false,
        foot_contacts: [true, false],
        backbone_version: 1,
        planner_version: 0,
        loop_compute_us: 900.0,
        loop_period_us: 20000.0,
        mode: "walk".into(),
    }
}

fn big_weights(version: u64, megabytes: usize) -> WeightsUpdate {
    let n = megabytes * (1 << 20) / 4 / 3;
    let tensors = (0..3)
        .map(|t| NamedTensor {
            name: format!("layer{t}.weight"),
            value: F32Array::new(
                vec![n as u32],
                (0..n).map(|i| ((i as u64 * 2654435761 + version * 97 + t) % 10007) as f32 * 1e-3).collect(),
            ),
        })
        .collect();
    WeightsUpdate::new("backbone", version, "layout-test", tensors)
}

#[test]
fn typed_round_trip_numbers_each_sender() {
    let (a, b) = pair("rt");
    let sub = a.subscribe::<Telemetry>(&a.keys().telemetry_all()).unwrap();
    let probe = b.raw_publisher(&b.keys().telemetry("probe")).unwrap();
    await_route(&probe, &telemetry(0), &sub);

    let publisher = b.publisher::<Telemetry>(&b.keys().telemetry("env-0")).unwrap();
    for step in 0..50 {
        assert_eq!(publisher.send(&telemetry(step)).unwrap(), step);
    }
    for step in 0..50 {
        let env = sub.recv_timeout(Duration::from_secs(5)).unwrap().expect("message");
        assert_eq!(env.message, telemetry(step));
        assert_eq!(env.header.seq, step);
        assert_eq!(env.header.run_id, "rt");
        assert_eq!(env.header.sender_id, "peer-b");
    }
    let stats = sub.stats();
    assert_eq!(stats.missing, 0);
    assert_eq!(stats.total_decode_errors(), 0);
    assert!(stats.delivered >= 50);

    // A second typed channel in the other direction on the same sessions.
    let goals = b.subscribe::<NavGoal>(&b.keys().goal()).unwrap();
    let goal_pub = a.publisher::<NavGoal>(&a.keys().goal()).unwrap();
    let goal = NavGoal { goal_body: [1.5, -0.5], speed: 0.7, stamp_ns: 42 };
    let deadline = Instant::now() + Duration::from_secs(10);
    let got = loop {
        goal_pub.send(&goal).unwrap();
        if let Some(env) = goals.recv_timeout(Duration::from_millis(50)).unwrap() {
            break env;
        }
        assert!(Instant::now() < deadline, "goal never arrived");
    };
    assert_eq!(got.message, goal);
    a.close().unwrap();
    b.close().unwrap();
}

#[test]
fn six_megabyte_weights_arrive_intact_twenty_times() {
    let (a, b) = pair("big");
    let sub = b.subscribe::<WeightsUpdate>(&b.keys().weights_all()).unwrap();
    let probe = a.raw_publisher(&a.keys().weights("probe")).unwrap();
    await_route(&probe, &big_weights(0, 0), &sub);
    let before = sub.stats();

    let publisher = a.publisher::<WeightsUpdate>(&a.keys().weights("backbone")).unwrap();
    let sender = std::thread::spawn(move || {
        for version in 1..=20 {
            let update = big_weights(version, 6);
            publisher.send(&update).expect("send 6 MB weights");
        }
        a
    });
    for version in 1..=20u64 {
        let env = sub.recv_timeout(Duration::from_secs(30)).unwrap().unwrap_or_else(|| panic!("weights v{version} lost"));
        let w = env.message;
        assert_eq!(w.version, version, "out of order or lost");
        // Decoding already re-verified the checksum; check it independently too.
        assert_eq!(WeightsUpdate::compute_checksum(&w.tensors), w.checksum);
        assert_eq!(w, big_weights(version, 6));
        let bytes: usize = w.tensors.iter().map(|t| t.value.data.len() * 4).sum();
        assert_eq!(bytes, 6 << 20, "tensors hold {bytes} bytes");
    }
    let a = sender.join().expect("sender thread");
    assert_eq!(sub.stats().missing, 0);
    assert_eq!(sub.stats().delivered - before.delivered, 20);
    a.close().unwrap();
    b.close().unwrap();
}

/// Two peers whose sessions have Zenoh shared memory on or off.
fn pair_with_shared_memory(run: &str, on: bool) -> (Bus, Bus) {
    let endpoint = free_loopback_endpoint().expect("free port");
    let cfg = |listen: &[&str], connect: &[&str], sender: &str| {
        BusConfig::loopback(run, listen, connect).with_sender(sender).with_zenoh("transport/shared_memory/enabled", on.into())
    };
    let a = Bus::open(&cfg(&[endpoint.as_str()], &[], "peer-a")).expect("open a");
    let b = Bus::open(&cfg(&[], &[endpoint.as_str()], "peer-b")).expect("open b");
    (a, b)
}

#[test]
fn large_messages_travel_in_shared_memory_on_one_host_and_as_bytes_without_it() {
    for on in [true, false] {
        let (a, b) = pair_with_shared_memory(&format!("shm{}", on as u8), on);
        assert_eq!(a.shared_memory_enabled(), on);
        let sub = b.subscribe::<WeightsUpdate>(&b.keys().weights_all()).unwrap();
        let probe = a.raw_publisher(&a.keys().weights("probe")).unwrap();
        await_route(&probe, &big_weights(0, 0), &sub);
        let publisher = a.publisher::<WeightsUpdate>(&a.keys().weights("backbone")).unwrap();
        for version in 1..=5 {
            publisher.send(&big_weights(version, 2)).unwrap();
            let got = sub.recv_timeout(Duration::from_secs(30)).unwrap().expect("2 MB weights lost");
            assert_eq!(got.message, big_weights(version, 2), "intact either way");
        }
        let stats = sub.stats();
        match (on, a.shared_memory_pool()) {
            (true, Some(true)) => assert_eq!(stats.shared_memory, 5, "every large message mapped, none copied"),
            // A machine without /dev/shm, or whose memory-lock limit is below
            // the pool: the messages still arrived (above), as bytes.
            (true, Some(false)) => {
                eprintln!("no shared-memory pool on this machine: checked the plain-bytes fallback only");
                assert_eq!(stats.shared_memory, 0);
            }
            (true, None) => panic!("a 2 MB message did not create the pool"),
            (false, pool) => {
                assert_eq!(pool, None, "no pool when shared memory is off");
                assert_eq!(stats.shared_memory, 0, "all as bytes");
            }
        }
        a.close().unwrap();
        b.close().unwrap();
    }
}

#[test]
fn malformed_messages_are_counted_and_skipped() {
    let (a, b) = pair("bad");
    let key = a.keys().goal();
    let sub = b.subscribe::<NavGoal>(&key).unwrap();
    let raw = a.raw_publisher(&key).unwrap();
    let goal = |i: u64| NavGoal { goal_body: [i as f32, 0.0], speed: 1.0, stamp_ns: i };
    await_route(&raw, &goal(0), &sub);
    let before = sub.stats();

    let good = |i: u64| envelope::encode(&Header::new("bad", "raw", i), &goal(i)).unwrap();
    let mut wrong_version = good(0);
    wrong_version[4] = 0xEE;
    // A whole, valid Telemetry: the wrong kind for a goal key.
    let wrong_kind = envelope::encode(&Header::new("bad", "raw", 0), &telemetry(0)).unwrap();
    let mut truncated = good(0);
    truncated.truncate(truncated.len() - 3);

    raw.send(good(1)).unwrap();
    raw.send(b"garbage, not an lpnav envelope".to_vec()).unwrap();
    raw.send(wrong_version).unwrap();
    raw.send(good(2)).unwrap();
    raw.send(b"garbage again".to_vec()).unwrap();
    raw.send(wrong_kind).unwrap();
    raw.send(truncated).unwrap();
    raw.send(good(3)).unwrap();

    for i in 1..=3 {
        let env = sub.recv_timeout(Duration::from_secs(5)).unwrap().expect("good message after bad ones");
        assert_eq!(env.message, goal(i));
    }
    let stats = sub.stats();
    assert_eq!(stats.decode_errors.get("bad_magic"), Some(&2));
    assert_eq!(stats.decode_errors.get("version_mismatch"), Some(&1));
    assert_eq!(stats.decode_errors.get("wrong_kind"), Some(&1));
    assert_eq!(stats.decode_errors.get("truncated"), Some(&1));
    assert_eq!(stats.delivered - before.delivered, 3);
    a.close().unwrap();
    b.close().unwrap();
}

#[test]
fn liveliness_sees_join_and_leave_on_session_close() {
    let (a, b) = pair("live");
    let watcher = a.watch_alive(&a.keys().alive_all(AliveRole::PpoActor)).unwrap();
    let token = b.declare_alive(AliveRole::PpoActor, "actor-1").unwrap();
    let actor_1 = format!("lpnav/live/alive/ppo-actor/actor-1/{}", b.zenoh_id());
    assert_eq!(token.key(), actor_1);
    let joined = watcher.recv_timeout(Duration::from_secs(10)).unwrap().expect("join event");
    assert_eq!(joined, AliveEvent::Joined(actor_1.clone()));
    assert_eq!(a.alive_now(&a.keys().alive_all(AliveRole::PpoActor), Duration::from_secs(2)).unwrap(), vec![actor_1.clone()]);

    // A second token withdrawn explicitly, then the session closing.
    let other = b.declare_alive(AliveRole::PpoActor, "actor-2").unwrap();
    let actor_2 = other.key().to_string();
    assert_eq!(watcher.recv_timeout(Duration::from_secs(10)).unwrap(), Some(AliveEvent::Joined(actor_2.clone())));
    other.withdraw().unwrap();
    assert_eq!(watcher.recv_timeout(Duration::from_secs(10)).unwrap(), Some(AliveEvent::Left(actor_2)));

    // A demo collector's token names its role: not one of the PPO actors.
    let collector = b.declare_alive(AliveRole::DemoCollector, "collector-0").unwrap();
    assert_eq!(collector.key(), format!("lpnav/live/alive/demo-collector/collector-0/{}", b.zenoh_id()));
    let collectors = a.keys().alive_all(AliveRole::DemoCollector);
    let deadline = Instant::now() + Duration::from_secs(10);
    while a.alive_now(&collectors, Duration::from_millis(500)).unwrap().is_empty() {
        assert!(Instant::now() < deadline, "the collector's token never appeared");
    }
    assert_eq!(a.alive_now(&a.keys().alive_all(AliveRole::PpoActor), Duration::from_secs(2)).unwrap(), vec![actor_1.clone()]);
    assert_eq!(watcher.try_recv().unwrap(), None, "the PPO-actor watcher saw no collector");
    drop(collector);

    b.close().unwrap();
    let left = watcher.recv_timeout(Duration::from_secs(15)).unwrap().expect("leave event");
    assert_eq!(left, AliveEvent::Left(actor_1));
    assert!(a.alive_now(&a.keys().alive_all(AliveRole::PpoActor), Duration::from_secs(1)).unwrap().is_empty());
    drop(token);
    a.close().unwrap();
}

#[test]
fn a_restarted_process_is_seen_even_when_it_joins_before_its_predecessor_leaves() {
    // An actor restarted under the same id can declare its token before the
    // dead one's is withdrawn. Zenoh merges tokens of one key, so with the
    // id alone the watcher would see nothing at all; with the session in
    // the key it sees the new join, then the old leave.
    let endpoint = free_loopback_endpoint().unwrap();
    let a = Bus::open(&BusConfig::loopback("twin", &[endpoint.as_str()], &[])).unwrap();
    let first = Bus::open(&BusConfig::loopback("twin", &[], &[endpoint.as_str()])).unwrap();
    let watcher = a.watch_alive(&a.keys().alive_all(AliveRole::PpoActor)).unwrap();
    let old = first.declare_alive(AliveRole::PpoActor, "actor-0").unwrap();
    let old_key = old.key().to_string();
    assert_eq!(watcher.recv_timeout(Duration::from_secs(10)).unwrap(), Some(AliveEvent::Joined(old_key.clone())));
    let second = Bus::open(&BusConfig::loopback("twin", &[], &[endpoint.as_str()])).unwrap();
    let new = second.declare_alive(AliveRole::PpoActor, "actor-0").unwrap();
    assert_ne!(new.key(), old_key, "each session holds its own token");
    assert_eq!(watcher.recv_timeout(Duration::from_secs(10)).unwrap(), Some(AliveEvent::Joined(new.key().to_string())));
    first.close().unwrap();
    assert_eq!(watcher.recv_timeout(Duration::from_secs(15)).unwrap(), Some(AliveEvent::Left(old_key)));
    let holders: Vec<_> = a
        .alive_now(&a.keys().alive_all(AliveRole::PpoActor), Duration::from_secs(2))
        .unwrap()
        .iter()
        .filter_map(|k| lpnav_proto::keys::AliveHolder::from_key(k))
        .collect();
    assert_eq!(holders.len(), 1);
    assert_eq!((holders[0].id.as_str(), holders[0].session.as_str()), ("actor-0", second.zenoh_id().as_str()));
    drop(old);
    drop(new);
    second.close().unwrap();
    a.close().unwrap();
}

#[test]
fn late_joiner_fetches_the_latest_weights() {
    let endpoint = free_loopback_endpoint().unwrap();
    let learner = Bus::open(&BusConfig::loopback("late", &[endpoint.as_str()], &[]).with_sender("learner")).unwrap();
    let weights = learner.latest_publisher::<WeightsUpdate>(&learner.keys().weights("backbone")).unwrap();
    for version in 1..=3 {
        weights.send(&big_weights(version, 1)).unwrap();
    }
    // The actor starts after the last broadcast.
    let actor = Bus::open(&BusConfig::loopback("late", &[], &[endpoint.as_str()]).with_sender("actor-0")).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    let got = loop {
        if let Some(env) = actor.fetch_latest::<WeightsUpdate>(&actor.keys().weights("backbone"), Duration::from_secs(2)).unwrap() {
            break env;
        }
        assert!(Instant::now() < deadline, "no latest value served within 10 s");
    };
    assert_eq!(got.message.version, 3);
    assert_eq!(got.message, big_weights(3, 1));
    assert_eq!(got.header.sender_id, "learner");
    assert_eq!(got.header.seq, 2);
    // A key nobody serves: no value, no error.
    assert!(actor.fetch_latest::<WeightsUpdate>(&actor.keys().weights("nobody"), Duration::from_millis(300)).unwrap().is_none());
    actor.close().unwrap();
    learner.close().unwrap();
}

#[test]
fn async_api_round_trip() {
    // Zenoh refuses tokio's current-thread scheduler; one worker is enough.
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
    rt.block_on(async {
        let endpoint = free_loopback_endpoint().unwrap();
        let a = Bus::open_async(&BusConfig::loopback("as", &[endpoint.as_str()], &[])).await.unwrap();
        let b = Bus::open_async(&BusConfig::loopback("as", &[], &[endpoint.as_str()])).await.unwrap();
        let sub = a.subscribe::<NavGoal>(&a.keys().goal()).unwrap();
        let publisher = b.publisher::<NavGoal>(&b.keys().goal()).unwrap();
        let goal = NavGoal { goal_body: [0.5, 0.5], speed: 0.3, stamp_ns: 1 };
        let got = loop {
            publisher.send(&goal).unwrap();
            if let Ok(env) = tokio::time::timeout(Duration::from_millis(50), sub.recv_async()).await {
                break env.unwrap();
            }
        };
        assert_eq!(got.message, goal);
        let token = b.declare_alive(AliveRole::PpoActor, "x").unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            let live = a.alive_now_async(&a.keys().alive_all(AliveRole::PpoActor), Duration::from_millis(500)).await.unwrap();
            if live == vec![format!("lpnav/as/alive/ppo-actor/x/{}", b.zenoh_id())] {
                break;
            }
            assert!(Instant::now() < deadline, "token not seen");
        }
        drop(token);
        b.close_async().await.unwrap();
        a.close_async().await.unwrap();
    });
}

/// The single-machine topology of `configs/zenoh/local.json5`, on a free
/// port instead of the hub port: members listen on an OS-chosen loopback port
/// and connect only to the hub; gossip must connect them to each other
/// (peers do not forward between other peers).
#[test]
fn members_of_a_hub_reach_each_other_through_gossip() {
    let hub_endpoint = free_loopback_endpoint().unwrap();
    let hub = Bus::open(&BusConfig::local("mesh").with_listen([hub_endpoint.as_str()]).with_connect(Vec::<String>::new()))
        .unwrap();
    // As shipped (listen tcp/127.0.0.1:0, gossip on), pointed at this hub.
    let member = |name: &str| Bus::open(&BusConfig::local("mesh").with_connect([hub_endpoint.as_str()]).with_sender(name)).unwrap();
    let actor = member("actor-0");
    let distiller = member("distiller");
    let demos = distiller.subscribe::<NavGoal>(&distiller.keys().goal()).unwrap();
    let publisher = actor.publisher::<NavGoal>(&actor.keys().goal()).unwrap();
    assert!(publisher.wait_for_subscribers(Duration::from_secs(15)).unwrap(), "gossip never linked the two members");
    let goal = NavGoal { goal_body: [1.0, 1.0], speed: 0.5, stamp_ns: 9 };
    publisher.send(&goal).unwrap();
    let got = demos.recv_timeout(Duration::from_secs(5)).unwrap().expect("member-to-member message");
    assert_eq!(got.message, goal);
    assert_eq!(got.header.sender_id, "actor-0");
    for bus in [actor, distiller, hub] {
        bus.close().unwrap();
    }
}

/// Actors may start before the learner: the connection is retried in the
/// background, and traffic flows once the hub is up.
#[test]
fn a_member_started_before_its_hub_connects_later() {
    let hub_endpoint = free_loopback_endpoint().unwrap();
    let actor = Bus::open(&BusConfig::local("early").with_connect([hub_endpoint.as_str()]).with_sender("actor-0")).unwrap();
    let publisher = actor.publisher::<NavGoal>(&actor.keys().goal()).unwrap();
    std::thread::sleep(Duration::from_millis(700));
    let hub = Bus::open(&BusConfig::local("early").with_listen([hub_endpoint.as_str()]).with_connect(Vec::<String>::new()))
        .unwrap();
    let goals = hub.subscribe::<NavGoal>(&hub.keys().goal()).unwrap();
    assert!(publisher.wait_for_subscribers(Duration::from_secs(15)).unwrap(), "the actor never reached the late hub");
    let goal = NavGoal { goal_body: [0.0, 2.0], speed: 1.0, stamp_ns: 3 };
    publisher.send(&goal).unwrap();
    assert_eq!(goals.recv_timeout(Duration::from_secs(5)).unwrap().expect("message").message, goal);
    actor.close().unwrap();
    hub.close().unwrap();
}

/// An envelope whose header names another run than its key's (a replay of
/// an old recording, or a peer of another run that reused the key space) is
/// dropped, counted and named; the session's own messages keep flowing.
#[test]
fn envelopes_of_another_run_are_counted_and_dropped() {
    let (a, b) = pair("mine");
    let key = a.keys().goal();
    let sub = b.subscribe::<NavGoal>(&key).unwrap();
    let raw = a.raw_publisher(&key).unwrap();
    let goal = |i: u64| NavGoal { goal_body: [i as f32, 0.0], speed: 1.0, stamp_ns: i };
    await_route(&raw, &goal(0), &sub);
    let before = sub.stats();
    let as_run = |run: &str, i: u64| envelope::encode(&Header::new(run, "raw", i), &goal(i)).unwrap();
    raw.send(as_run("theirs", 1)).unwrap();
    raw.send(as_run("mine", 2)).unwrap();
    raw.send(as_run("smoke", 3)).unwrap();
    raw.send(as_run("mine", 4)).unwrap();
    for i in [2, 4] {
        let env = sub.recv_timeout(Duration::from_secs(5)).unwrap().expect("own-run message");
        assert_eq!(env.message, goal(i));
        assert_eq!(env.header.run_id, "mine");
    }
    let stats = sub.stats();
    assert_eq!(stats.foreign_run - before.foreign_run, 2);
    assert_eq!(stats.delivered - before.delivered, 2);
    assert_eq!(stats.total_decode_errors(), before.total_decode_errors(), "well-formed, so not a decode error");
    a.close().unwrap();
    b.close().unwrap();
}

/// A hostile sender's sequence numbers (a jump to u64::MAX, then another
/// gap, then back to 0) are counted, never overflow the subscriber.
#[test]
fn hostile_sequence_numbers_are_counted_not_fatal() {
    let (a, b) = pair("seq");
    let key = a.keys().goal();
    let sub = b.subscribe::<NavGoal>(&key).unwrap();
    let raw = a.raw_publisher(&key).unwrap();
    let goal = NavGoal { goal_body: [1.0, 0.0], speed: 1.0, stamp_ns: 0 };
    await_route(&raw, &goal, &sub);
    // The probes repeat seq 0: restarts of their own stream.
    let before = sub.stats();
    for seq in [0, u64::MAX - 1, 5, u64::MAX, 0] {
        raw.send(envelope::encode(&Header::new("seq", "evil", seq), &goal).unwrap()).unwrap();
    }
    for _ in 0..5 {
        sub.recv_timeout(Duration::from_secs(5)).unwrap().expect("every message delivered");
    }
    let stats = sub.stats();
    assert_eq!(stats.missing, u64::MAX, "saturated");
    assert_eq!(stats.restarts - before.restarts, 2, "back to 5, back to 0");
    a.close().unwrap();
    b.close().unwrap();
}

/// A byte-bounded subscription holds Zenoh's receive thread (and so the
/// sender) back once its queued payload reaches the budget: the queue never
/// holds more, and nothing is lost.
#[test]
fn a_byte_bounded_subscription_bounds_queued_bytes() {
    // As bytes: through shared memory the TCP link would carry descriptors only.
    let (a, b) = pair_with_shared_memory("bytes", false);
    let key = a.keys().weights("backbone");
    let budget = 3 << 20;
    let sub = b.subscribe_bytes_bounded::<WeightsUpdate>(&key, budget).unwrap();
    let publisher = a.publisher::<WeightsUpdate>(&key).unwrap();
    assert!(publisher.wait_for_subscribers(Duration::from_secs(10)).unwrap());
    let sent = 16u64;
    let sender = std::thread::spawn(move || {
        for v in 0..sent {
            publisher.send(&big_weights(v, 1)).unwrap();
        }
        publisher
    });
    // Give the sender every chance to overrun the budget before reading.
    std::thread::sleep(Duration::from_secs(2));
    let queued = sub.queued_bytes().expect("byte-bounded");
    assert!(queued > 0, "something arrived");
    assert!(queued <= budget, "{queued} bytes queued, budget {budget}");
    for v in 0..sent {
        let env = sub.recv_timeout(Duration::from_secs(20)).unwrap().expect("every message arrives");
        assert_eq!(env.message.version, v);
    }
    let _publisher = sender.join().unwrap();
    assert_eq!(sub.queued_bytes(), Some(0));
    a.close().unwrap();
    b.close().unwrap();
}

