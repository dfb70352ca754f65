//! The envelope every lpnav message travels in.
//!
//! Layout: an 8-byte fixed prefix, then two bincode (2.0.1, standard config)
//! sections:
//!
//! | bytes | field |
//! |---|---|
//! | 0..4 | magic `b"LPNV"` |
//! | 4..6 | schema version, u16 little-endian ([`SCHEMA_VERSION`]) |
//! | 6 | message kind tag ([`MessageKind`]) |
//! | 7 | reserved, 0 |
//! | 8.. | bincode [`Header`] (run id, sender id, sequence, timestamp) |
//! | .. | bincode body of the kind named in byte 6 |
//!
//! The prefix is checked before any bincode runs, so a foreign or
//! wrong-version peer gets a precise error, and the kind tag lets generic
//! tools (recorder, `lpnav telemetry`) route a message without decoding it.
use crate::error::{DecodeError, EncodeError, ValidationError};
use serde::{de::DeserializeOwned, Deserialize, Serialize};

pub const MAGIC: [u8; 4] = *b"LPNV";
/// Bumped whenever any message's encoding changes.
/// 2: episode tracking score, curriculum updates.
/// 3: learner epoch on weights, trajectory chunks and curriculum updates.
/// 4: chunk receipts on weights.
/// 5: the layout family of each finished episode.
pub const SCHEMA_VERSION: u16 = 5;
/// Largest message accepted (weights of the backbone are ~2 MB; a 24-step
/// chunk of 256 envs is ~10 MB): generous, but bounded against garbage.
pub const MAX_MESSAGE_BYTES: usize = 256 << 20;
const PREFIX_LEN: usize = 8;

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_MESSAGE_BYTES>()
}

/// Which message a payload holds. The tag values are part of the wire format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum MessageKind {
    Trajectory = 1,
    Demo = 2,
    Weights = 3,
    EpisodeStats = 4,
    Telemetry = 5,
    ActorHello = 6,
    NavGoal = 7,
    Curriculum = 8,
}

impl MessageKind {
    pub const ALL: [MessageKind; 8] = [
        MessageKind::Trajectory,
        MessageKind::Demo,
        MessageKind::Weights,
        MessageKind::EpisodeStats,
        MessageKind::Telemetry,
        MessageKind::ActorHello,
        MessageKind::NavGoal,
        MessageKind::Curriculum,
    ];
    pub fn from_tag(tag: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u8 == tag)
    }
    /// Stable lower-case name (used for MCAP channel and schema names).
    pub fn name(self) -> &'static str {
        match self {
            MessageKind::Trajectory => "trajectory",
            MessageKind::Demo => "demo",
            MessageKind::Weights => "weights",
            MessageKind::EpisodeStats => "episode_stats",
            MessageKind::Telemetry => "telemetry",
            MessageKind::ActorHello => "actor_hello",
            MessageKind::NavGoal => "nav_goal",
            MessageKind::Curriculum => "curriculum",
        }
    }
}

/// Who sent a message, when, and its place in the sender's stream.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header {
    pub run_id: String,
    pub sender_id: String,
    /// Per-sender sequence number; a gap means lost messages.
    pub seq: u64,
    /// Sender wall clock, nanoseconds since the Unix epoch.
    pub timestamp_ns: u64,
}

impl Header {
    /// A header stamped with the current wall-clock time.
    pub fn new(run_id: &str, sender_id: &str, seq: u64) -> Self {
        Self { run_id: run_id.into(), sender_id: sender_id.into(), seq, timestamp_ns: now_ns() }
    }
}

/// Nanoseconds since the Unix epoch (0 if the clock is before it).
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// A message type that can travel in an envelope.
pub trait WireMessage: Serialize + DeserializeOwned {
    const KIND: MessageKind;
    /// Consistency checks run on both encode and decode.
    fn validate(&self) -> Result<(), ValidationError> {
        Ok(())
    }
    /// (learner epoch, version) for kinds that carry one: what a
    /// latest-value query ranks replies by. `None`: ranked by sender clock.
    fn freshness(&self) -> Option<(u64, u64)> {
        None
    }
}

/// A decoded message with its header.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope<M> {
    pub header: Header,
    pub message: M,
}

/// Encodes `message` behind `header`. Refuses invalid messages (NaN, bad
/// shapes) so that they never reach a peer.
pub fn encode<M: WireMessage>(header: &Header, message: &M) -> Result<Vec<u8>, EncodeError> {
    message.validate().map_err(|source| EncodeError::Invalid { kind: M::KIND, source })?;
    let mut out = Vec::with_capacity(256);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&SCHEMA_VERSION.to_le_bytes());
    out.push(M::KIND as u8);
    out.push(0);
    let enc = |e: bincode::error::EncodeError| EncodeError::Encode { kind: M::KIND, reason: e.to_string() };
    // Straight into the output buffer: no intermediate vector per section.
    bincode::serde::encode_into_std_write(header, &mut out, config()).map_err(enc)?;
    bincode::serde::encode_into_std_write(message, &mut out, config()).map_err(enc)?;
    if out.len() > MAX_MESSAGE_BYTES {
        return Err(EncodeError::Oversized { kind: M::KIND, len: out.len(), limit: MAX_MESSAGE_BYTES });
    }
    Ok(out)
}

/// Checks the prefix and decodes the header, without touching the body.
/// Returns the kind, the header and the offset where the body starts.
pub fn peek(bytes: &[u8]) -> Result<(MessageKind, Header, usize), DecodeError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(DecodeError::Oversized { len: bytes.len(), limit: MAX_MESSAGE_BYTES });
    }
    if bytes.len() < 4 {
        return Err(DecodeError::Truncated { what: "magic", needed: 4, got: bytes.len() });
    }
    let magic = [bytes[0], bytes[1], bytes[2], bytes[3]];
    if magic != MAGIC {
        return Err(DecodeError::BadMagic { found: magic });
    }
    if bytes.len() < PREFIX_LEN {
        return Err(DecodeError::Truncated { what: "envelope prefix", needed: PREFIX_LEN, got: bytes.len() });
    }
    let version = u16::from_le_bytes([bytes[4], bytes[5]]);
    if version != SCHEMA_VERSION {
        return Err(DecodeError::VersionMismatch { peer: version, ours: SCHEMA_VERSION });
    }
    let kind = MessageKind::from_tag(bytes[6]).ok_or(DecodeError::UnknownKind(bytes[6]))?;
    let (header, used): (Header, usize) = bincode::serde::decode_from_slice(&bytes[PREFIX_LEN..], config())
        .map_err(|e| body_error(kind, "header", e, bytes.len()))?;
    Ok((kind, header, PREFIX_LEN + used))
}

fn body_error(kind: MessageKind, part: &'static str, e: bincode::error::DecodeError, len: usize) -> DecodeError {
    match e {
        bincode::error::DecodeError::UnexpectedEnd { additional } => {
            DecodeError::Truncated { what: part, needed: len + additional, got: len }
        }
        other => DecodeError::Malformed { kind, part, reason: other.to_string() },
    }
}

/// Decodes a message of type `M`; any other kind is a [`DecodeError::WrongKind`].
pub fn decode<M: WireMessage>(bytes: &[u8]) -> Result<Envelope<M>, DecodeError> {
    let (kind, header, start) = peek(bytes)?;
    if kind != M::KIND {
        return Err(DecodeError::WrongKind { expected: M::KIND, found: kind });
    }
    let message = decode_body::<M>(kind, &bytes[start..], bytes.len())?;
    Ok(Envelope { header, message })
}

fn decode_body<M: WireMessage>(kind: MessageKind, body: &[u8], total: usize) -> Result<M, DecodeError> {
    // The borrowing decoder lets f32 arrays decode straight from `body`.
    let (message, used): (M, usize) =
        bincode::serde::borrow_decode_from_slice(body, config()).map_err(|e| body_error(kind, "body", e, total))?;
    if used != body.len() {
        return Err(DecodeError::TrailingBytes { kind, extra: body.len() - used });
    }
    message.validate().map_err(|source| DecodeError::Invalid { kind, source })?;
    Ok(message)
}

/// Any message, for tools that handle every kind (recorder, replay, CLI).
#[derive(Debug, Clone, PartialEq)]
pub enum AnyMessage {
    Trajectory(crate::messages::TrajectoryChunk),
    Demo(crate::messages::DemoChunk),
    Weights(crate::messages::WeightsUpdate),
    EpisodeStats(crate::messages::EpisodeStats),
    Telemetry(Box<crate::messages::Telemetry>),
    ActorHello(crate::messages::ActorHello),
    NavGoal(crate::messages::NavGoal),
    Curriculum(crate::messages::CurriculumUpdate),
}

/// Encodes a message of any kind under `header`: the inverse of
/// [`decode_any`] (for tools that re-publish what they decoded).
pub fn encode_any(header: &Header, message: &AnyMessage) -> Result<Vec<u8>, EncodeError> {
    match message {
        AnyMessage::Trajectory(m) => encode(header, m),
        AnyMessage::Demo(m) => encode(header, m),
        AnyMessage::Weights(m) => encode(header, m),
        AnyMessage::EpisodeStats(m) => encode(header, m),
        AnyMessage::Telemetry(m) => encode(header, m.as_ref()),
        AnyMessage::ActorHello(m) => encode(header, m),
        AnyMessage::NavGoal(m) => encode(header, m),
        AnyMessage::Curriculum(m) => encode(header, m),
    }
}

/// Decodes whatever kind the prefix names.
pub fn decode_any(bytes: &[u8]) -> Result<Envelope<AnyMessage>, DecodeError> {
    use crate::messages::*;
    let (kind, header, start) = peek(bytes)?;
    let body = &bytes[start..];
    let n = bytes.len();
    let message = match kind {
        MessageKind::Trajectory => AnyMessage::Trajectory(decode_body::<TrajectoryChunk>(kind, body, n)?),
        MessageKind::Demo => AnyMessage::Demo(decode_body::<DemoChunk>(kind, body, n)?),
        MessageKind::Weights => AnyMessage::Weights(decode_body::<WeightsUpdate>(kind, body, n)?),
        MessageKind::EpisodeStats => AnyMessage::EpisodeStats(decode_body::<EpisodeStats>(kind, body, n)?),
        MessageKind::Telemetry => AnyMessage::Telemetry(Box::new(decode_body::<Telemetry>(kind, body, n)?)),
        MessageKind::ActorHello => AnyMessage::ActorHello(decode_body::<ActorHello>(kind, body, n)?),
        MessageKind::NavGoal => AnyMessage::NavGoal(decode_body::<NavGoal>(kind, body, n)?),
        MessageKind::Curriculum => AnyMessage::Curriculum(decode_body::<CurriculumUpdate>(kind, body, n)?),
    };
    Ok(Envelope { header, message })
}
