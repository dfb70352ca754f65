//! The single-machine default topology (`configs/zenoh/local.json5`) with
//! real sessions, on a free port instead of the real hub port 7448 so these
//! tests never meet other lpnav processes: every process competes for the
//! hub port and connects to it, so any start order works and a survivor takes
//! over when the hub exits.
use lpnav_bus::{free_loopback_endpoint, Bus, BusConfig, BusError};
use lpnav_proto::messages::NavGoal;
use std::time::Duration;

fn default_peer(hub: &str, name: &str) -> Bus {
    Bus::open(&BusConfig::local_with_hub("hub", hub).with_sender(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// `from` reaches `to` on `to`'s goal key (keys are per run: both use "hub").
fn reaches(from: &Bus, to: &Bus, stamp_ns: u64) {
    let sub = to.subscribe::<NavGoal>(&to.keys().goal()).unwrap();
    let publisher = from.publisher::<NavGoal>(&from.keys().goal()).unwrap();
    assert!(
        publisher.wait_for_subscribers(Duration::from_secs(20)).unwrap(),
        "{} never saw the subscriber of {}",
        from.sender_id(),
        to.sender_id()
    );
    let goal = NavGoal { goal_body: [1.0, 0.5], speed: 0.8, stamp_ns };
    // A matched publisher may still race the route: resend until it lands.
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let got = loop {
        publisher.send(&goal).unwrap();
        if let Some(env) = sub.recv_timeout(Duration::from_millis(200)).unwrap() {
            break env;
        }
        assert!(std::time::Instant::now() < deadline, "{} -> {}: nothing arrived", from.sender_id(), to.sender_id());
    };
    assert_eq!(got.message.stamp_ns, stamp_ns);
    assert_eq!(got.header.sender_id, from.sender_id());
}

#[test]
fn default_peers_find_each_other_in_any_order_and_survive_the_hub() {
    let hub = free_loopback_endpoint().unwrap();
    // The first one binds the hub port; the others connect to it, and gossip
    // links the two members directly.
    let first = default_peer(&hub, "first");
    let second = default_peer(&hub, "second");
    let third = default_peer(&hub, "third");
    reaches(&second, &third, 1);
    reaches(&third, &first, 2);
    // The hub leaves: the members keep their direct link, one of them takes
    // the port over, and a newcomer reaches both through it.
    first.close().unwrap();
    reaches(&third, &second, 3);
    let late = default_peer(&hub, "late");
    reaches(&late, &second, 4);
    reaches(&third, &late, 5);
    // Zenoh's close can time out while a link towards the departed hub is
    // still retrying; everything this test asserts has been checked.
    for bus in [second, third, late] {
        let _ = bus.close();
    }
}

#[test]
fn members_started_before_any_hub_meet_when_it_comes() {
    // Nobody listens on the hub port until the first default peer binds it;
    // a peer pointed at it on purpose (`--connect`) waits in the background.
    let hub = free_loopback_endpoint().unwrap();
    let early = Bus::open(&BusConfig::local("hub").with_connect([hub.as_str()]).with_sender("early")).unwrap();
    std::thread::sleep(Duration::from_millis(600));
    let peer = default_peer(&hub, "peer");
    reaches(&early, &peer, 6);
    early.close().unwrap();
    peer.close().unwrap();
}

#[test]
fn an_explicit_listen_on_a_taken_port_fails_naming_it() {
    let hub = free_loopback_endpoint().unwrap();
    let holder = default_peer(&hub, "holder");
    // Give the background listener time to bind the port.
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let addr = hub.trim_start_matches("tcp/");
    while std::net::TcpListener::bind(addr).is_ok() {
        assert!(std::time::Instant::now() < deadline, "the first default peer never bound the hub port");
        std::thread::sleep(Duration::from_millis(50));
    }
    match Bus::open(&BusConfig::loopback("hub", &[hub.as_str()], &[])) {
        Err(e @ BusError::Open { .. }) => {
            let text = e.to_string();
            assert!(text.contains(addr), "the error names the endpoint: {text}");
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("a second listener on {hub} opened"),
    }
    holder.close().unwrap();
}
