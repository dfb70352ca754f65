//! Typed and raw publishers and subscribers.
//!
//! Publishers send [`envelope::encode`] bytes with **blocking** congestion
//! control: when a link's queue is full, `send` waits instead of dropping (Zenoh's
//! default, `Drop`, discards fragmented multi-MB messages after 50 ms). Samples
//! are reliable: that is Zenoh's default reliability, and lpnav's links are TCP.
//!
//! Subscribers decode on the receiving thread (`recv*`), not inside Zenoh's
//! callback, so the network thread only queues bytes. A message that fails to
//! decode is skipped, counted per error class ([`decode_error_class`]) and
//! logged once per class with the key and the error; the subscriber keeps
//! delivering the good messages that follow.
//!
//! A typed subscriber also drops, counts and logs once well-formed envelopes
//! whose header names another run than the one their key belongs to
//! (`lpnav/<run>/...`), and counts sequence numbers that go back (a
//! restarted sender) apart from gaps (lost messages); both counts saturate.
//!
//! Backpressure: a subscriber queues at most its capacity (Zenoh's default,
//! 256, or [`Bus::subscribe_bounded`](crate::Bus::subscribe_bounded)), or
//! at most a byte budget of payload
//! ([`Bus::subscribe_bytes_bounded`](crate::Bus::subscribe_bytes_bounded));
//! when it is full, Zenoh's receive thread for that link waits, TCP fills,
//! and the publishers' `send` blocks. Nothing is lost; producers slow to the
//! consumer.
use crate::error::BusError;
use crate::shm::LargeMessagePool;
use lpnav_proto::envelope::{self, now_ns, Envelope, Header, WireMessage};
use lpnav_proto::DecodeError;
use std::collections::{BTreeMap, HashMap};
use std::marker::PhantomData;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use zenoh::bytes::ZBytes;
use zenoh::handlers::FifoChannelHandler;
use zenoh::sample::Sample;
use zenoh::Wait;

/// A short stable name for each decode failure, the unit errors are counted in.
pub fn decode_error_class(error: &DecodeError) -> &'static str {
    match error {
        DecodeError::Truncated { .. } => "truncated",
        DecodeError::Oversized { .. } => "oversized",
        DecodeError::BadMagic { .. } => "bad_magic",
        DecodeError::VersionMismatch { .. } => "version_mismatch",
        DecodeError::UnknownKind(_) => "unknown_kind",
        DecodeError::WrongKind { .. } => "wrong_kind",
        DecodeError::Malformed { .. } => "malformed",
        DecodeError::TrailingBytes { .. } => "trailing_bytes",
        DecodeError::Invalid { .. } => "invalid",
    }
}

/// What a typed subscriber has seen so far.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SubscriberStats {
    /// Messages decoded and delivered.
    pub delivered: u64,
    /// Undecodable messages skipped, per [`decode_error_class`].
    pub decode_errors: BTreeMap<&'static str, u64>,
    /// Sequence numbers skipped by senders (per key and sender id): messages
    /// lost before they reached this subscriber. Saturates: a sender's seq
    /// is whatever its header says, however large.
    pub missing: u64,
    /// Times a stream's sequence number went back or repeated (the sender
    /// restarted, or a peer reuses its id): counted, and the stream starts
    /// over from the new number.
    pub restarts: u64,
    /// Well-formed messages dropped because their header names another run
    /// than the one their key belongs to (`lpnav/<run>/...`): a replay or a
    /// peer of another run publishing into this key space.
    pub foreign_run: u64,
    /// Delivered messages that arrived in a shared-memory buffer (a
    /// same-host publisher, see [`crate::shm`]) rather than as bytes.
    pub shared_memory: u64,
}

impl SubscriberStats {
    pub fn total_decode_errors(&self) -> u64 {
        self.decode_errors.values().sum()
    }
}

/// The run a key belongs to: the segment after `lpnav/`, if it is one.
pub fn run_of_key(key: &str) -> Option<&str> {
    let mut parts = key.split('/');
    (parts.next() == Some(lpnav_proto::keys::ROOT)).then(|| parts.next()).flatten()
}

#[derive(Default)]
struct Tally {
    stats: SubscriberStats,
    /// Last sequence number per (key, sender id).
    last_seq: HashMap<(String, String), u64>,
    /// A foreign-run envelope has been logged (further ones only counted).
    foreign_logged: bool,
}

impl Tally {
    /// Counts a decode failure; true when it is the first of its class (log it).
    fn count_error(&mut self, error: &DecodeError) -> bool {
        let count = self.stats.decode_errors.entry(decode_error_class(error)).or_insert(0);
        *count += 1;
        *count == 1
    }

    /// Counts an envelope of another run; true for the first (log it).
    fn count_foreign_run(&mut self) -> bool {
        self.stats.foreign_run += 1;
        !std::mem::replace(&mut self.foreign_logged, true)
    }

    fn count_delivery(&mut self, key: &str, header: &Header) {
        self.stats.delivered += 1;
        let stream = (key.to_string(), header.sender_id.clone());
        match self.last_seq.insert(stream, header.seq) {
            // `seq > last`, so the difference is at least 1; the sum saturates
            // because a hostile header may jump to u64::MAX and on again.
            Some(last) if header.seq > last => {
                self.stats.missing = self.stats.missing.saturating_add(header.seq - last - 1);
            }
            Some(_) => self.stats.restarts += 1,
            None => {}
        }
    }
}

/// Publishes `M` on one key, numbering the messages 0, 1, 2, ...
pub struct Publisher<M> {
    inner: RawPublisher,
    run_id: String,
    sender_id: String,
    next_seq: AtomicU64,
    _message: PhantomData<fn(&M)>,
}

impl<M: WireMessage> Publisher<M> {
    pub(crate) fn new(inner: RawPublisher, run_id: &str, sender_id: &str) -> Self {
        Self {
            inner,
            run_id: run_id.into(),
            sender_id: sender_id.into(),
            next_seq: AtomicU64::new(0),
            _message: PhantomData,
        }
    }

    pub fn key(&self) -> &str {
        self.inner.key()
    }

    /// The sequence number the next `send` will use.
    pub fn next_seq(&self) -> u64 {
        self.next_seq.load(Ordering::Relaxed)
    }

    /// Encodes `message` behind a fresh header and returns (seq, bytes)
    /// without sending: for callers that keep the bytes (latest-value servers).
    pub fn encode(&self, message: &M) -> Result<(u64, Vec<u8>), BusError> {
        let seq = self.next_seq.fetch_add(1, Ordering::Relaxed);
        let header = Header::new(&self.run_id, &self.sender_id, seq);
        let bytes =
            envelope::encode(&header, message).map_err(|source| BusError::Encode { key: self.key().into(), source })?;
        Ok((seq, bytes))
    }

    /// Sends `message`; blocks while the network is congested. Returns its seq.
    pub fn send(&self, message: &M) -> Result<u64, BusError> {
        let (seq, bytes) = self.encode(message)?;
        self.inner.send_large(bytes)?;
        Ok(seq)
    }

    /// See [`RawPublisher::has_subscribers`].
    pub fn has_subscribers(&self) -> Result<bool, BusError> {
        self.inner.has_subscribers()
    }

    /// See [`RawPublisher::wait_for_subscribers`].
    pub fn wait_for_subscribers(&self, timeout: Duration) -> Result<bool, BusError> {
        self.inner.wait_for_subscribers(timeout)
    }

    pub(crate) fn raw(&self) -> &RawPublisher {
        &self.inner
    }
}

/// Publishes pre-encoded bytes (replay, tools, malformed-input tests).
pub struct RawPublisher {
    publisher: zenoh::pubsub::Publisher<'static>,
    key: String,
    pool: Arc<LargeMessagePool>,
}

impl RawPublisher {
    pub(crate) fn declare(
        session: &zenoh::Session,
        key: &str,
        pool: Arc<LargeMessagePool>,
        congestion: zenoh::qos::CongestionControl,
    ) -> Result<Self, BusError> {
        let publisher = session
            .declare_publisher(key.to_string())
            .congestion_control(congestion)
            .wait()
            .map_err(|e| BusError::Declare { what: "publisher", key: key.into(), reason: e.to_string() })?;
        Ok(Self { publisher, key: key.into(), pool })
    }

    pub fn key(&self) -> &str {
        &self.key
    }

    /// Whether any subscriber matching this key is known to the session now.
    pub fn has_subscribers(&self) -> Result<bool, BusError> {
        self.publisher
            .matching_status()
            .wait()
            .map(|status| status.matching())
            .map_err(|e| BusError::Query { key: self.key.clone(), reason: format!("matching status: {e}") })
    }

    /// Waits until a subscriber matches (its declaration has reached this
    /// session, so what is sent next is routed to it); false on timeout.
    pub fn wait_for_subscribers(&self, timeout: Duration) -> Result<bool, BusError> {
        let deadline = Instant::now() + timeout;
        loop {
            if self.has_subscribers()? {
                return Ok(true);
            }
            if Instant::now() >= deadline {
                return Ok(false);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Sends `bytes` as they are; blocks while the network is congested.
    pub fn send(&self, bytes: impl Into<ZBytes>) -> Result<(), BusError> {
        self.publisher.put(bytes).wait().map_err(|e| BusError::Put { key: self.key.clone(), reason: e.to_string() })
    }

    /// [`send`](Self::send), with a large message written once into shared
    /// memory so same-host subscribers map it instead of receiving a copy
    /// each (see [`crate::shm`]). What every typed publisher uses.
    pub fn send_large(&self, bytes: Vec<u8>) -> Result<(), BusError> {
        self.send(self.pool.payload(bytes))
    }

    /// `bytes` as the payload [`send_large`](Self::send_large) would send,
    /// for callers that keep it (latest-value servers).
    pub(crate) fn payload(&self, bytes: Vec<u8>) -> ZBytes {
        self.pool.payload(bytes)
    }
}

/// One received sample, undecoded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawSample {
    /// The concrete key it was published on.
    pub key: String,
    pub payload: Vec<u8>,
    /// Local wall clock at reception, ns since the Unix epoch.
    pub received_ns: u64,
}

impl RawSample {
    fn from_sample(sample: &Sample) -> Self {
        Self {
            key: sample.key_expr().as_str().to_string(),
            payload: sample.payload().to_bytes().into_owned(),
            received_ns: now_ns(),
        }
    }
}

/// Holds Zenoh's receive thread back while a subscription's queued
/// payloads exceed a byte budget: the slot-counted FIFO alone bounds
/// messages, not memory, and one slot may hold a 6 MB trajectory chunk.
/// The wait is the same backpressure a full FIFO gives (TCP fills, senders
/// block); one message larger than the budget is still let through when
/// nothing else is queued, so it cannot wedge the link.
#[derive(Debug)]
struct ByteGate {
    limit: usize,
    state: Mutex<GateState>,
    freed: Condvar,
}

#[derive(Debug, Default)]
struct GateState {
    queued: usize,
    /// The receiving side is gone: admit everything (it is dropped anyway).
    closed: bool,
}

impl ByteGate {
    fn new(limit: usize) -> Self {
        Self { limit: limit.max(1), state: Mutex::default(), freed: Condvar::new() }
    }

    fn admit(&self, len: usize) {
        let mut state = self.state.lock().unwrap_or_else(|p| p.into_inner());
        while !state.closed && state.queued > 0 && state.queued.saturating_add(len) > self.limit {
            state = self.freed.wait(state).unwrap_or_else(|p| p.into_inner());
        }
        state.queued = state.queued.saturating_add(len);
    }

    fn release(&self, len: usize) {
        let mut state = self.state.lock().unwrap_or_else(|p| p.into_inner());
        state.queued = state.queued.saturating_sub(len);
        self.freed.notify_all();
    }

    fn close(&self) {
        self.state.lock().unwrap_or_else(|p| p.into_inner()).closed = true;
        self.freed.notify_all();
    }

    fn queued(&self) -> usize {
        self.state.lock().unwrap_or_else(|p| p.into_inner()).queued
    }
}

/// Receives every sample on a key expression as bytes.
pub struct RawSubscriber {
    inner: zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>,
    key_expr: String,
    gate: Option<Arc<ByteGate>>,
}

impl Drop for RawSubscriber {
    fn drop(&mut self) {
        // A receive thread waiting for room must not wait for a reader
        // that will never come.
        if let Some(gate) = &self.gate {
            gate.close();
        }
    }
}

impl RawSubscriber {
    pub(crate) fn declare(session: &zenoh::Session, key_expr: &str, capacity: Option<usize>) -> Result<Self, BusError> {
        let builder = session.declare_subscriber(key_expr.to_string());
        let declared = match capacity {
            Some(n) => builder.with(zenoh::handlers::FifoChannel::new(n.max(1))).wait(),
            None => builder.wait(),
        };
        let inner = declared
            .map_err(|e| BusError::Declare { what: "subscriber", key: key_expr.into(), reason: e.to_string() })?;
        Ok(Self { inner, key_expr: key_expr.into(), gate: None })
    }

    /// A subscriber whose queue holds at most `max_bytes` of payload (and
    /// at most `max_messages` messages) before Zenoh's receive thread waits.
    pub(crate) fn declare_byte_bounded(
        session: &zenoh::Session,
        key_expr: &str,
        max_bytes: usize,
        max_messages: usize,
    ) -> Result<Self, BusError> {
        use zenoh::handlers::IntoHandler;
        let gate = Arc::new(ByteGate::new(max_bytes));
        let (fifo, handler): (zenoh::handlers::Callback<Sample>, FifoChannelHandler<Sample>) =
            IntoHandler::<Sample>::into_handler(zenoh::handlers::FifoChannel::new(max_messages.max(1)));
        let admitting = Arc::clone(&gate);
        let callback = zenoh::handlers::Callback::from(move |sample: Sample| {
            admitting.admit(sample.payload().len());
            fifo.call(sample);
        });
        let inner = session
            .declare_subscriber(key_expr.to_string())
            .with((callback, handler))
            .wait()
            .map_err(|e| BusError::Declare { what: "subscriber", key: key_expr.into(), reason: e.to_string() })?;
        Ok(Self { inner, key_expr: key_expr.into(), gate: Some(gate) })
    }

    pub fn key_expr(&self) -> &str {
        &self.key_expr
    }

    /// Payload bytes received but not yet taken, for a byte-bounded
    /// subscription (`None` for a slot-counted one).
    pub fn queued_bytes(&self) -> Option<usize> {
        self.gate.as_ref().map(|g| g.queued())
    }

    fn closed(&self) -> BusError {
        BusError::Closed { key: self.key_expr.clone() }
    }

    /// Gives a taken sample's bytes back to the budget.
    fn taken(&self, sample: Sample) -> Sample {
        if let Some(gate) = &self.gate {
            gate.release(sample.payload().len());
        }
        sample
    }

    // Sample-level receive, shared by the raw (copying) and typed
    // (decode-in-place) paths.
    fn sample(&self) -> Result<Sample, BusError> {
        self.inner.handler().recv().map(|s| self.taken(s)).map_err(|_| self.closed())
    }

    fn sample_deadline(&self, deadline: Instant) -> Result<Option<Sample>, BusError> {
        self.inner.handler().recv_deadline(deadline).map(|s| s.map(|s| self.taken(s))).map_err(|_| self.closed())
    }

    fn try_sample(&self) -> Result<Option<Sample>, BusError> {
        self.inner.handler().try_recv().map(|s| s.map(|s| self.taken(s))).map_err(|_| self.closed())
    }

    async fn sample_async(&self) -> Result<Sample, BusError> {
        self.inner.handler().recv_async().await.map(|s| self.taken(s)).map_err(|_| self.closed())
    }

    /// Waits for the next sample.
    pub fn recv(&self) -> Result<RawSample, BusError> {
        Ok(RawSample::from_sample(&self.sample()?))
    }

    /// Waits at most `timeout`; `Ok(None)` when nothing arrived.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<Option<RawSample>, BusError> {
        self.recv_deadline(Instant::now() + timeout)
    }

    pub fn recv_deadline(&self, deadline: Instant) -> Result<Option<RawSample>, BusError> {
        Ok(self.sample_deadline(deadline)?.as_ref().map(RawSample::from_sample))
    }

    /// The next queued sample, without waiting.
    pub fn try_recv(&self) -> Result<Option<RawSample>, BusError> {
        Ok(self.try_sample()?.as_ref().map(RawSample::from_sample))
    }

    pub async fn recv_async(&self) -> Result<RawSample, BusError> {
        Ok(RawSample::from_sample(&self.sample_async().await?))
    }
}

/// Receives `M` messages on a key expression, decoded, skipping bad ones.
pub struct Subscriber<M> {
    raw: RawSubscriber,
    tally: Arc<Mutex<Tally>>,
    _message: PhantomData<fn() -> M>,
}

impl<M: WireMessage> Subscriber<M> {
    pub(crate) fn new(raw: RawSubscriber) -> Self {
        Self { raw, tally: Arc::default(), _message: PhantomData }
    }

    pub fn key_expr(&self) -> &str {
        self.raw.key_expr()
    }

    /// See [`RawSubscriber::queued_bytes`].
    pub fn queued_bytes(&self) -> Option<usize> {
        self.raw.queued_bytes()
    }

    /// Counters so far (delivered, decode errors per class, missing seqs).
    pub fn stats(&self) -> SubscriberStats {
        self.tally.lock().map(|t| t.stats.clone()).unwrap_or_default()
    }

    /// Decodes one sample; `None` (after counting and maybe logging) if bad.
    /// Decodes straight from Zenoh's buffer when it is contiguous (a
    /// reassembled multi-MB message usually is): no copy of the payload.
    fn accept(&self, sample: &Sample) -> Option<Envelope<M>> {
        let payload = sample.payload().to_bytes();
        let decoded = envelope::decode::<M>(&payload);
        let key = sample.key_expr().as_str();
        // A poisoned lock only means another thread panicked mid-count;
        // the counters are still usable.
        let mut tally = self.tally.lock().unwrap_or_else(|p| p.into_inner());
        match decoded {
            Ok(envelope) if run_of_key(key).is_some_and(|run| run != envelope.header.run_id) => {
                if tally.count_foreign_run() {
                    eprintln!(
                        "lpnav-bus: dropping a {} message on `{key}` from sender `{}` of run `{}`: the key belongs to \
                         run `{}` (further foreign-run messages on this subscription are only counted)",
                        M::KIND.name(),
                        envelope.header.sender_id,
                        envelope.header.run_id,
                        run_of_key(key).unwrap_or_default(),
                    );
                }
                None
            }
            Ok(envelope) => {
                tally.count_delivery(key, &envelope.header);
                if sample.payload().as_shm().is_some() {
                    tally.stats.shared_memory += 1;
                }
                Some(envelope)
            }
            Err(error) => {
                if tally.count_error(&error) {
                    eprintln!(
                        "lpnav-bus: skipping an undecodable {} message ({} bytes) on `{key}` [{}]: {error} \
                         (further `{}` errors on this subscription are only counted)",
                        M::KIND.name(),
                        payload.len(),
                        decode_error_class(&error),
                        decode_error_class(&error),
                    );
                }
                None
            }
        }
    }

    /// Waits for the next good message.
    pub fn recv(&self) -> Result<Envelope<M>, BusError> {
        loop {
            if let Some(envelope) = self.accept(&self.raw.sample()?) {
                return Ok(envelope);
            }
        }
    }

    /// Waits at most `timeout` for the next good message.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<Option<Envelope<M>>, BusError> {
        let deadline = Instant::now() + timeout;
        while let Some(sample) = self.raw.sample_deadline(deadline)? {
            if let Some(envelope) = self.accept(&sample) {
                return Ok(Some(envelope));
            }
        }
        Ok(None)
    }

    /// The next queued good message, without waiting.
    pub fn try_recv(&self) -> Result<Option<Envelope<M>>, BusError> {
        while let Some(sample) = self.raw.try_sample()? {
            if let Some(envelope) = self.accept(&sample) {
                return Ok(Some(envelope));
            }
        }
        Ok(None)
    }

    pub async fn recv_async(&self) -> Result<Envelope<M>, BusError> {
        loop {
            if let Some(envelope) = self.accept(&self.raw.sample_async().await?) {
                return Ok(envelope);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tally_counts_gaps_per_stream_and_restarts() {
        let mut t = Tally::default();
        let h = |s: &str, seq| Header { run_id: "r".into(), sender_id: s.into(), seq, timestamp_ns: 0 };
        for seq in [0, 1, 4, 5] {
            t.count_delivery("k", &h("a", seq));
        }
        t.count_delivery("k", &h("b", 0));
        t.count_delivery("k2", &h("a", 0));
        t.count_delivery("k", &h("a", 0)); // restart of a: not a gap
        t.count_delivery("k", &h("a", 1));
        assert_eq!(t.stats.missing, 2);
        assert_eq!(t.stats.restarts, 1);
        assert_eq!(t.stats.delivered, 8);
    }

    /// A header's seq is the sender's word: one near u64::MAX and a later
    /// gap used to overflow the missing count and panic the subscriber.
    #[test]
    fn hostile_sequence_numbers_saturate_and_count() {
        let mut t = Tally::default();
        let h = |seq| Header { run_id: "r".into(), sender_id: "evil".into(), seq, timestamp_ns: 0 };
        for seq in [0, u64::MAX - 1, 3, u64::MAX, u64::MAX, 0] {
            t.count_delivery("k", &h(seq));
        }
        assert_eq!(t.stats.missing, u64::MAX, "the first jump alone is u64::MAX - 2, the second saturates");
        assert_eq!(t.stats.restarts, 3, "back to 3, the repeated u64::MAX, back to 0");
        assert_eq!(t.stats.delivered, 6);
    }

    #[test]
    fn the_run_of_a_key_is_its_second_segment() {
        assert_eq!(run_of_key("lpnav/smoke/traj/actor-0"), Some("smoke"));
        assert_eq!(run_of_key("lpnav/g1/goal"), Some("g1"));
        assert_eq!(run_of_key("other/smoke/traj"), None);
        assert_eq!(run_of_key("lpnav"), None);
    }
}
