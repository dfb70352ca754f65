//! lpnav's Zenoh layer, used by every process (actors, learner, distiller,
//! deploy runtime, telemetry tools).
//!
//! A [`Bus`] is one Zenoh session opened from a [`BusConfig`]. On it:
//!
//! - [`Bus::publisher`] / [`Bus::subscribe`]: typed pub/sub of
//!   [`lpnav_proto`] envelopes, reliable with blocking congestion control,
//!   per-sender sequence numbers, and non-fatal counting of undecodable
//!   input (see [`pubsub`]);
//! - [`Bus::raw_publisher`] / [`Bus::raw_subscriber`]: bytes as they are
//!   (recorder, replay, generic tools);
//! - [`Bus::declare_alive`], [`Bus::watch_alive`], [`Bus::alive_now`]:
//!   liveliness tokens of live actors;
//! - [`Bus::latest_publisher`] / [`Bus::fetch_latest`]: broadcast a value and
//!   serve the newest one to late joiners (current weights);
//! - messages of 256 KiB or more are written once into Zenoh shared memory,
//!   so same-host subscribers map them instead of each receiving a copy
//!   (see [`shm`]).
//!
//! The API is blocking (it uses Zenoh's own runtime, so it works from plain
//! threads such as an actor's simulation loop and from tokio's multi-thread
//! runtime); `*_async` variants exist for the calls that wait on the network.
//! Zenoh refuses tokio's current-thread scheduler, async or not: async
//! callers use `flavor = "multi_thread"` (one worker thread is enough).
//!
//! ```
//! use lpnav_bus::{free_loopback_endpoint, Bus, BusConfig};
//! use lpnav_proto::messages::NavGoal;
//! use std::time::Duration;
//!
//! // Two peers on 127.0.0.1: one listens, the other connects to it.
//! let endpoint = free_loopback_endpoint().unwrap();
//! let robot = Bus::open(&BusConfig::loopback("doc", &[endpoint.as_str()], &[])).unwrap();
//! let operator = Bus::open(&BusConfig::loopback("doc", &[], &[endpoint.as_str()])).unwrap();
//!
//! let goals = robot.subscribe::<NavGoal>(&robot.keys().goal()).unwrap();
//! let publisher = operator.publisher::<NavGoal>(&operator.keys().goal()).unwrap();
//! let goal = NavGoal { goal_body: [2.0, 0.0], speed: 0.8, stamp_ns: 0 };
//! // Subscriptions propagate asynchronously: resend until the first arrives.
//! let received = loop {
//!     publisher.send(&goal).unwrap();
//!     if let Some(env) = goals.recv_timeout(Duration::from_millis(100)).unwrap() {
//!         break env;
//!     }
//! };
//! assert_eq!(received.message, goal);
//! assert_eq!(received.header.run_id, "doc");
//! ```
pub mod cli;
pub mod config;
pub mod error;
pub mod latest;
pub mod liveliness;
pub mod pubsub;
pub mod shm;

pub use config::{free_loopback_endpoint, BusConfig, Mode, LOCAL_HUB_ENDPOINT};
pub use error::BusError;
pub use latest::LatestPublisher;
pub use liveliness::{AliveEvent, AliveToken, AliveWatcher};
pub use pubsub::{decode_error_class, run_of_key, Publisher, RawPublisher, RawSample, RawSubscriber, Subscriber, SubscriberStats};

use lpnav_proto::envelope::{Envelope, WireMessage};
use lpnav_proto::keys::Keys;
use shm::LargeMessagePool;
use std::sync::Arc;
use std::time::Duration;
use zenoh::Wait;

/// Zenoh's `transport/shared_memory/enabled` in `config` (its default,
/// true, when unreadable).
fn shared_memory_enabled(config: &zenoh::Config) -> bool {
    config.get_json("transport/shared_memory/enabled").map(|v| v.trim() != "false").unwrap_or(true)
}

/// Slot limit of a [`Bus::subscribe_bytes_bounded`] queue, beside its byte
/// budget (many small messages still need a bound).
pub const BYTE_BOUNDED_MAX_MESSAGES: usize = 4096;

/// One process's Zenoh session plus the ids it stamps into headers.
pub struct Bus {
    session: zenoh::Session,
    config: BusConfig,
    keys: Keys,
    /// Shared by every publisher of the session.
    large_messages: Arc<LargeMessagePool>,
}

/// Zenoh's own log on stderr when `RUST_LOG` asks for it (e.g.
/// `RUST_LOG=zenoh=info` to see sessions open, close and reconnect);
/// nothing otherwise.
pub fn init_zenoh_log_from_env() {
    zenoh::try_init_log_from_env();
}

/// How long [`Bus::close`] waits for Zenoh to close the session.
pub const CLOSE_TIMEOUT: Duration = Duration::from_secs(2);

/// A close that did not finish within [`CLOSE_TIMEOUT`] (`None`) is a
/// warning (the session's peers notice its lease expire); a close that
/// failed is an error. The timeout is ours, typed, on both paths: Zenoh's
/// own (10 s) is longer and says so only in its error text.
fn close_outcome(result: Option<zenoh::Result<()>>) -> Result<(), BusError> {
    match result {
        Some(Ok(())) => Ok(()),
        Some(Err(e)) => Err(BusError::Close { reason: e.to_string() }),
        None => {
            eprintln!(
                "lpnav-bus: closing the Zenoh session took over {} s; leaving it to its peers' lease timeout",
                CLOSE_TIMEOUT.as_secs_f32()
            );
            Ok(())
        }
    }
}

impl Bus {
    /// Opens the session, blocking until Zenoh has started (listeners bound;
    /// connections to peers that are not up yet continue in the background).
    pub fn open(config: &BusConfig) -> Result<Bus, BusError> {
        let zenoh_config = config.to_zenoh()?;
        let shm = shared_memory_enabled(&zenoh_config);
        let session = zenoh::open(zenoh_config)
            .wait()
            .map_err(|e| BusError::Open { config: config.describe(), reason: e.to_string() })?;
        Self::assemble(session, config, shm)
    }

    /// [`Bus::open`] for async code.
    pub async fn open_async(config: &BusConfig) -> Result<Bus, BusError> {
        let zenoh_config = config.to_zenoh()?;
        let shm = shared_memory_enabled(&zenoh_config);
        let session = zenoh::open(zenoh_config)
            .await
            .map_err(|e| BusError::Open { config: config.describe(), reason: e.to_string() })?;
        Self::assemble(session, config, shm)
    }

    fn assemble(session: zenoh::Session, config: &BusConfig, shared_memory: bool) -> Result<Bus, BusError> {
        let keys = Keys::new(&config.run_id)
            .map_err(|e| BusError::InvalidConfig { field: "run_id", reason: e.to_string() })?;
        let large_messages = Arc::new(LargeMessagePool::new(shared_memory));
        Ok(Bus { session, config: config.clone(), keys, large_messages })
    }

    /// Whether large messages this session publishes go through shared
    /// memory (Zenoh's `transport/shared_memory/enabled`, on by default).
    pub fn shared_memory_enabled(&self) -> bool {
        self.large_messages.enabled()
    }

    /// Whether this session's shared-memory pool exists (`Some(true)`),
    /// could not be created (`Some(false)`: no `/dev/shm`, or the memory
    /// lock limit), or has not been needed yet (`None`).
    pub fn shared_memory_pool(&self) -> Option<bool> {
        self.large_messages.ready()
    }

    /// The keys of this bus's run (`lpnav/<run_id>/...`).
    pub fn keys(&self) -> &Keys {
        &self.keys
    }

    pub fn run_id(&self) -> &str {
        &self.config.run_id
    }

    pub fn sender_id(&self) -> &str {
        &self.config.sender_id
    }

    pub fn config(&self) -> &BusConfig {
        &self.config
    }

    /// The underlying Zenoh session, for what this crate does not wrap.
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// Zenoh id of this session (hex), for logs.
    pub fn zenoh_id(&self) -> String {
        self.session.zid().to_string()
    }

    /// A typed publisher on `key`, headers stamped with this bus's run and
    /// sender ids and sequence numbers from 0.
    pub fn publisher<M: WireMessage>(&self, key: &str) -> Result<Publisher<M>, BusError> {
        self.publisher_as(key, &self.config.sender_id)
    }

    /// Like [`Bus::publisher`] with another sender id (one process publishing
    /// several streams, e.g. telemetry of each env).
    pub fn publisher_as<M: WireMessage>(&self, key: &str, sender_id: &str) -> Result<Publisher<M>, BusError> {
        Ok(Publisher::new(self.raw_publisher(key)?, &self.config.run_id, sender_id))
    }

    pub fn raw_publisher(&self, key: &str) -> Result<RawPublisher, BusError> {
        RawPublisher::declare(&self.session, key, Arc::clone(&self.large_messages), zenoh::qos::CongestionControl::Block)
    }

    /// Typed subscription with Zenoh's default queue (256 messages).
    pub fn subscribe<M: WireMessage>(&self, key_expr: &str) -> Result<Subscriber<M>, BusError> {
        Ok(Subscriber::new(RawSubscriber::declare(&self.session, key_expr, None)?))
    }

    /// Typed subscription queueing at most `capacity` messages before the
    /// senders are held back (bounds memory for multi-MB messages).
    pub fn subscribe_bounded<M: WireMessage>(&self, key_expr: &str, capacity: usize) -> Result<Subscriber<M>, BusError> {
        Ok(Subscriber::new(RawSubscriber::declare(&self.session, key_expr, Some(capacity))?))
    }

    /// Typed subscription whose queue holds at most `max_bytes` of
    /// payload before the senders are held back: for streams of multi-MB
    /// messages (trajectory chunks), where a slot count bounds nothing.
    /// Also at most [`BYTE_BOUNDED_MAX_MESSAGES`] messages.
    pub fn subscribe_bytes_bounded<M: WireMessage>(&self, key_expr: &str, max_bytes: usize) -> Result<Subscriber<M>, BusError> {
        Ok(Subscriber::new(RawSubscriber::declare_byte_bounded(
            &self.session,
            key_expr,
            max_bytes,
            BYTE_BOUNDED_MAX_MESSAGES,
        )?))
    }

    pub fn raw_subscriber(&self, key_expr: &str) -> Result<RawSubscriber, BusError> {
        RawSubscriber::declare(&self.session, key_expr, None)
    }

    pub fn raw_subscriber_bounded(&self, key_expr: &str, capacity: usize) -> Result<RawSubscriber, BusError> {
        RawSubscriber::declare(&self.session, key_expr, Some(capacity))
    }

    /// Declares this process's liveliness token as `id` in `role`, on
    /// `keys().alive(role, id, <this session's Zenoh id>)`: each start of a
    /// process holds a token of its own (see [`Keys::alive`]).
    pub fn declare_alive(&self, role: lpnav_proto::keys::AliveRole, id: &str) -> Result<AliveToken, BusError> {
        AliveToken::declare(&self.session, &self.keys().alive(role, id, &self.zenoh_id()))
    }

    /// Watches tokens on `key_expr` (e.g. `keys().alive_all(role)`).
    pub fn watch_alive(&self, key_expr: &str) -> Result<AliveWatcher, BusError> {
        AliveWatcher::declare(&self.session, key_expr)
    }

    /// Keys of the tokens alive now, sorted, waiting at most `timeout`.
    pub fn alive_now(&self, key_expr: &str, timeout: Duration) -> Result<Vec<String>, BusError> {
        liveliness::alive_now(&self.session, key_expr, timeout)
    }

    pub async fn alive_now_async(&self, key_expr: &str, timeout: Duration) -> Result<Vec<String>, BusError> {
        liveliness::alive_now_async(&self.session, key_expr, timeout).await
    }

    /// A publisher on `key` that also serves its newest message to queries.
    ///
    /// Its puts are droppable (`CongestionControl::Drop`) where every other
    /// publisher blocks: a newer value supersedes an older one, and a reader
    /// that missed one fetches the newest with [`Bus::fetch_latest`]. A
    /// blocking put towards a host whose link is dead held a router's
    /// forwarding of everything else for `wait_before_close` (60 s): the
    /// learner's weights to a dead actor stalled the live ones (issue 16).
    pub fn latest_publisher<M: WireMessage>(&self, key: &str) -> Result<LatestPublisher<M>, BusError> {
        let raw = RawPublisher::declare(&self.session, key, Arc::clone(&self.large_messages), zenoh::qos::CongestionControl::Drop)?;
        LatestPublisher::declare(&self.session, Publisher::new(raw, &self.config.run_id, &self.config.sender_id))
    }

    /// Asks the latest-value servers on `key_expr` for their value; the newest
    /// decodable answer, or `None` if nobody answered within `timeout`.
    pub fn fetch_latest<M: WireMessage>(&self, key_expr: &str, timeout: Duration) -> Result<Option<Envelope<M>>, BusError> {
        latest::fetch_latest(&self.session, key_expr, timeout)
    }

    pub async fn fetch_latest_async<M: WireMessage>(
        &self,
        key_expr: &str,
        timeout: Duration,
    ) -> Result<Option<Envelope<M>>, BusError> {
        latest::fetch_latest_async(&self.session, key_expr, timeout).await
    }

    /// Closes the session: tokens are withdrawn, subscriptions end.
    ///
    /// Zenoh's own close can wait out its whole timeout (10 s) on a session
    /// that is connected to a busy hub peer, and then fails: a Ctrl-C on
    /// `lpnav telemetry` took 12 s and exited with an error (issue 15). The
    /// close is bounded by [`CLOSE_TIMEOUT`]; past it, the session is given
    /// up with a warning rather than an error, since the process is ending
    /// and its peers drop it when its lease expires.
    pub fn close(self) -> Result<(), BusError> {
        // Zenoh's own close timeout is not public API: close on a thread and
        // stop waiting for it after CLOSE_TIMEOUT.
        // On a timeout the thread is left to finish: Zenoh ends the close
        // within its own 10 s, so it outlives this call by at most that.
        let (done, outcome) = std::sync::mpsc::channel();
        let session = self.session.clone();
        std::thread::spawn(move || {
            let _ = done.send(session.close().wait());
        });
        close_outcome(outcome.recv_timeout(CLOSE_TIMEOUT).ok())
    }

    /// [`close`](Self::close) for async code (in a Tokio runtime), bounded
    /// by the same [`CLOSE_TIMEOUT`]; a timeout is a warning here too.
    pub async fn close_async(self) -> Result<(), BusError> {
        close_outcome(tokio::time::timeout(CLOSE_TIMEOUT, self.session.close()).await.ok())
    }
}

#[cfg(test)]
mod tests {
    use super::{close_outcome, BusError};

    #[test]
    fn only_our_own_close_timeout_is_a_warning() {
        assert!(close_outcome(Some(Ok(()))).is_ok());
        assert!(close_outcome(None).is_ok(), "past CLOSE_TIMEOUT: a warning");
        // Any failure Zenoh reports, whatever its text, is an error.
        let failed = close_outcome(Some(Err("close operation timed out!".into())));
        assert!(matches!(failed, Err(BusError::Close { ref reason }) if reason.contains("timed out")), "{failed:?}");
    }
}
