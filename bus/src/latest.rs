//! Latest-value broadcast: a publisher that also answers queries on its key
//! with the last message it sent, so a process that joins late (an actor
//! started after the learner's last weights broadcast) fetches the current
//! value with one `get` instead of waiting for the next broadcast.
use crate::error::BusError;
use crate::pubsub::Publisher;
use lpnav_proto::envelope::{self, Envelope, WireMessage};
use lpnav_proto::DecodeError;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::bytes::ZBytes;
use zenoh::handlers::FifoChannelHandler;
use zenoh::query::Reply;
use zenoh::Wait;

/// Publishes `M` on a key and serves the newest one to queries on that key.
pub struct LatestPublisher<M> {
    publisher: Publisher<M>,
    latest: Arc<Mutex<Option<ZBytes>>>,
    _queryable: zenoh::query::Queryable<()>,
}

impl<M: WireMessage> LatestPublisher<M> {
    pub(crate) fn declare(session: &zenoh::Session, publisher: Publisher<M>) -> Result<Self, BusError> {
        let latest: Arc<Mutex<Option<ZBytes>>> = Arc::default();
        let served = Arc::clone(&latest);
        let key = publisher.key().to_string();
        let reply_key = key.clone();
        let queryable = session
            .declare_queryable(key.clone())
            .callback(move |query| {
                let value = served.lock().unwrap_or_else(|p| p.into_inner()).clone();
                // Nothing sent yet: no reply, so the asker sees "no value".
                if let Some(bytes) = value {
                    if let Err(e) = query.reply(reply_key.clone(), bytes).wait() {
                        eprintln!("lpnav-bus: answering a query for the latest value of `{reply_key}`: {e}");
                    }
                }
            })
            .wait()
            .map_err(|e| BusError::Declare { what: "queryable", key, reason: e.to_string() })?;
        Ok(Self { publisher, latest, _queryable: queryable })
    }

    pub fn key(&self) -> &str {
        self.publisher.key()
    }

    /// Broadcasts `message` and keeps it as the value served to late joiners.
    pub fn send(&self, message: &M) -> Result<u64, BusError> {
        let (seq, bytes) = self.publisher.encode(message)?;
        let bytes = self.publisher.raw().payload(bytes);
        // Store first: a joiner that queries right after receiving nothing
        // must still find this value.
        *self.latest.lock().unwrap_or_else(|p| p.into_inner()) = Some(bytes.clone());
        self.publisher.raw().send(bytes)?;
        Ok(seq)
    }
}

/// Whether `a` is newer than `b`: by (learner epoch, version) for kinds
/// that carry them, so an old learner still answering (or one whose clock
/// runs ahead) never outranks the current one; by sender clock otherwise.
fn newer<M: WireMessage>(a: &Envelope<M>, b: &Envelope<M>) -> bool {
    match (a.message.freshness(), b.message.freshness()) {
        (Some(x), Some(y)) if x != y => x > y,
        _ => a.header.timestamp_ns > b.header.timestamp_ns,
    }
}

/// Picks the newest decodable reply (several servers may answer).
fn pick_newest<M: WireMessage>(
    key_expr: &str,
    payloads: impl Iterator<Item = Vec<u8>>,
) -> Result<Option<Envelope<M>>, BusError> {
    let mut best: Option<Envelope<M>> = None;
    let mut first_error: Option<DecodeError> = None;
    for bytes in payloads {
        match envelope::decode::<M>(&bytes) {
            Ok(env) if crate::pubsub::run_of_key(key_expr).is_some_and(|run| run != env.header.run_id) => {
                eprintln!(
                    "lpnav-bus: ignoring a reply on `{key_expr}` from sender `{}` of run `{}`",
                    env.header.sender_id, env.header.run_id
                );
            }
            Ok(env) => {
                if best.as_ref().is_none_or(|b| newer(&env, b)) {
                    best = Some(env);
                }
            }
            Err(e) => {
                eprintln!("lpnav-bus: skipping an undecodable reply on `{key_expr}`: {e}");
                first_error.get_or_insert(e);
            }
        }
    }
    match (best, first_error) {
        (None, Some(source)) => Err(BusError::Decode { key: key_expr.into(), source }),
        (best, _) => Ok(best),
    }
}

fn reply_payloads(replies: &FifoChannelHandler<Reply>) -> Vec<Vec<u8>> {
    // The channel ends when the query completes (all answered or timed out).
    replies.iter().filter_map(|r| r.result().ok().map(|s| s.payload().to_bytes().into_owned())).collect()
}

/// Queries for the latest value, and so their replies (Zenoh gives a reply
/// its query's congestion control), are droppable: a query from a host whose
/// link is dead blocked the asking thread, and a multi-MB reply towards it
/// would hold a router's forwarding, for `wait_before_close` (60 s). A lost
/// answer is asked again.
const QUERY_CONGESTION: zenoh::qos::CongestionControl = zenoh::qos::CongestionControl::Drop;

pub(crate) fn fetch_latest<M: WireMessage>(
    session: &zenoh::Session,
    key_expr: &str,
    timeout: Duration,
) -> Result<Option<Envelope<M>>, BusError> {
    let replies = session
        .get(key_expr.to_string())
        .congestion_control(QUERY_CONGESTION)
        .timeout(timeout)
        .wait()
        .map_err(|e| BusError::Query { key: key_expr.into(), reason: e.to_string() })?;
    pick_newest(key_expr, reply_payloads(&replies).into_iter())
}

pub(crate) async fn fetch_latest_async<M: WireMessage>(
    session: &zenoh::Session,
    key_expr: &str,
    timeout: Duration,
) -> Result<Option<Envelope<M>>, BusError> {
    let replies = session
        .get(key_expr.to_string())
        .congestion_control(QUERY_CONGESTION)
        .timeout(timeout)
        .await
        .map_err(|e| BusError::Query { key: key_expr.into(), reason: e.to_string() })?;
    let mut payloads = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            payloads.push(sample.payload().to_bytes().into_owned());
        }
    }
    pick_newest(key_expr, payloads.into_iter())
}

#[cfg(test)]
mod tests {
    use super::*;
    use lpnav_proto::messages::{NavGoal, WeightsUpdate};
    use lpnav_proto::Header;

    fn weights(run: &str, epoch: u64, version: u64, stamp_ns: u64) -> Vec<u8> {
        let header = Header { run_id: run.into(), sender_id: "learner".into(), seq: version, timestamp_ns: stamp_ns };
        envelope::encode(&header, &WeightsUpdate::new("backbone", version, "l", vec![]).with_epoch(epoch)).unwrap()
    }

    fn pick(replies: Vec<Vec<u8>>) -> Option<(u64, u64)> {
        pick_newest::<WeightsUpdate>("lpnav/r/weights/backbone", replies.into_iter())
            .unwrap()
            .map(|e| (e.message.learner_epoch, e.message.version))
    }

    /// Two servers answer: the one with the higher version wins although
    /// its clock is behind; a newer learner epoch beats any version; a
    /// reply of another run is never picked.
    #[test]
    fn replies_rank_by_epoch_and_version_not_by_sender_clock() {
        assert_eq!(pick(vec![weights("r", 1, 5, 100), weights("r", 1, 3, 900)]), Some((1, 5)));
        assert_eq!(pick(vec![weights("r", 1, 40, 900), weights("r", 2, 2, 100)]), Some((2, 2)));
        assert_eq!(pick(vec![weights("other", 9, 99, 999), weights("r", 1, 1, 1)]), Some((1, 1)));
        assert_eq!(pick(vec![weights("other", 9, 99, 999)]), None);
        // Kinds without a version still rank by sender clock.
        let goal = |stamp_ns| {
            let header = Header { run_id: "r".into(), sender_id: "cli".into(), seq: 0, timestamp_ns: stamp_ns };
            envelope::encode(&header, &NavGoal { goal_body: [stamp_ns as f32, 0.0], speed: 1.0, stamp_ns }).unwrap()
        };
        let best = pick_newest::<NavGoal>("lpnav/r/goal", vec![goal(5), goal(7), goal(6)].into_iter()).unwrap();
        assert_eq!(best.map(|e| e.header.timestamp_ns), Some(7));
    }
}
