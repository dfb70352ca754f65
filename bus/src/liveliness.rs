//! Liveliness: a process holds a token on `lpnav/<run>/alive/<role>/<id>/<session>` while
//! it lives; others watch joins and leaves or ask who is alive now. Zenoh
//! withdraws the token when the session closes or its peer link is lost (the
//! lease, 10 s by default, bounds how long a crashed process looks alive).
use crate::error::BusError;
use std::time::{Duration, Instant};
use zenoh::handlers::FifoChannelHandler;
use zenoh::sample::{Sample, SampleKind};
use zenoh::Wait;

/// A declared liveliness token; dropping it (or closing the bus) withdraws it.
pub struct AliveToken {
    token: zenoh::liveliness::LivelinessToken,
    key: String,
}

impl AliveToken {
    pub(crate) fn declare(session: &zenoh::Session, key: &str) -> Result<Self, BusError> {
        let token = session
            .liveliness()
            .declare_token(key.to_string())
            .wait()
            .map_err(|e| BusError::Declare { what: "liveliness token", key: key.into(), reason: e.to_string() })?;
        Ok(Self { token, key: key.into() })
    }

    pub fn key(&self) -> &str {
        &self.key
    }

    /// Withdraws the token now (dropping does the same, silently).
    pub fn withdraw(self) -> Result<(), BusError> {
        let key = self.key;
        self.token.undeclare().wait().map_err(|e| BusError::Declare {
            what: "liveliness token withdrawal",
            key,
            reason: e.to_string(),
        })
    }
}

/// A token appearing or disappearing; the string is the token's key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AliveEvent {
    Joined(String),
    Left(String),
}

impl AliveEvent {
    pub fn key(&self) -> &str {
        match self {
            AliveEvent::Joined(k) | AliveEvent::Left(k) => k,
        }
    }

    fn from_sample(sample: &Sample) -> Self {
        let key = sample.key_expr().as_str().to_string();
        match sample.kind() {
            SampleKind::Put => AliveEvent::Joined(key),
            SampleKind::Delete => AliveEvent::Left(key),
        }
    }
}

/// Join/leave events of the tokens matching a key expression. Tokens alive
/// when the watcher is declared arrive first, as joins.
pub struct AliveWatcher {
    inner: zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>,
    key_expr: String,
}

impl AliveWatcher {
    pub(crate) fn declare(session: &zenoh::Session, key_expr: &str) -> Result<Self, BusError> {
        let inner = session
            .liveliness()
            .declare_subscriber(key_expr.to_string())
            .history(true)
            .wait()
            .map_err(|e| BusError::Declare {
                what: "liveliness subscriber",
                key: key_expr.into(),
                reason: e.to_string(),
            })?;
        Ok(Self { inner, key_expr: key_expr.into() })
    }

    fn closed(&self) -> BusError {
        BusError::Closed { key: self.key_expr.clone() }
    }

    pub fn recv(&self) -> Result<AliveEvent, BusError> {
        let sample = self.inner.handler().recv().map_err(|_| self.closed())?;
        Ok(AliveEvent::from_sample(&sample))
    }

    pub fn recv_timeout(&self, timeout: Duration) -> Result<Option<AliveEvent>, BusError> {
        match self.inner.handler().recv_deadline(Instant::now() + timeout) {
            Ok(sample) => Ok(sample.as_ref().map(AliveEvent::from_sample)),
            Err(_) => Err(self.closed()),
        }
    }

    pub fn try_recv(&self) -> Result<Option<AliveEvent>, BusError> {
        match self.inner.handler().try_recv() {
            Ok(sample) => Ok(sample.as_ref().map(AliveEvent::from_sample)),
            Err(_) => Err(self.closed()),
        }
    }

    pub async fn recv_async(&self) -> Result<AliveEvent, BusError> {
        let sample = self.inner.handler().recv_async().await.map_err(|_| self.closed())?;
        Ok(AliveEvent::from_sample(&sample))
    }
}

/// Adds one liveliness reply to `keys`. A query that runs past its timeout
/// ends with Zenoh's "Timeout" error reply: the tokens answered so far are
/// the snapshot (a busy peer's late answer is not an error of the
/// network). Any other error reply is one.
fn take_reply(reply: zenoh::query::Reply, key_expr: &str, keys: &mut Vec<String>) -> Result<(), BusError> {
    match reply.result() {
        Ok(sample) => keys.push(sample.key_expr().as_str().to_string()),
        Err(err) => {
            let reason = err.payload().try_to_string().map(|s| s.into_owned()).unwrap_or_default();
            if !ends_the_snapshot(&reason) {
                return Err(BusError::Query { key: key_expr.into(), reason: format!("liveliness reply error: {reason}") });
            }
        }
    }
    Ok(())
}

/// Zenoh's reply when a query's timeout passes before every route answered.
fn ends_the_snapshot(error_reply: &str) -> bool {
    error_reply == "Timeout"
}

fn sorted(mut keys: Vec<String>) -> Vec<String> {
    keys.sort();
    keys.dedup();
    keys
}

fn collect_alive(
    replies: FifoChannelHandler<zenoh::query::Reply>,
    key_expr: &str,
) -> Result<Vec<String>, BusError> {
    let mut keys = Vec::new();
    while let Ok(reply) = replies.recv() {
        take_reply(reply, key_expr, &mut keys)?;
    }
    Ok(sorted(keys))
}

pub(crate) fn alive_now(session: &zenoh::Session, key_expr: &str, timeout: Duration) -> Result<Vec<String>, BusError> {
    let replies = session
        .liveliness()
        .get(key_expr.to_string())
        .timeout(timeout)
        .wait()
        .map_err(|e| BusError::Query { key: key_expr.into(), reason: e.to_string() })?;
    collect_alive(replies, key_expr)
}

pub(crate) async fn alive_now_async(
    session: &zenoh::Session,
    key_expr: &str,
    timeout: Duration,
) -> Result<Vec<String>, BusError> {
    let replies = session
        .liveliness()
        .get(key_expr.to_string())
        .timeout(timeout)
        .await
        .map_err(|e| BusError::Query { key: key_expr.into(), reason: e.to_string() })?;
    let mut keys = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        take_reply(reply, key_expr, &mut keys)?;
    }
    Ok(sorted(keys))
}

#[cfg(test)]
mod tests {
    use super::ends_the_snapshot;

    /// The learner's per-iteration liveliness query exited on Zenoh's
    /// "Timeout" reply under load (CI, beside a training run); only that
    /// reply ends a snapshot, any other is still an error.
    #[test]
    fn only_the_timeout_reply_ends_a_snapshot() {
        assert!(ends_the_snapshot("Timeout"));
        assert!(!ends_the_snapshot("access denied"));
        assert!(!ends_the_snapshot(""));
    }
}
