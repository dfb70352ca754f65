//! The Zenoh key space. Every key lpnav publishes or subscribes to is built
//! here; nobody formats keys by hand.
//!
//! | key | what |
//! |---|---|
//! | `lpnav/<run>/traj/<actor>` | [`TrajectoryChunk`](crate::messages::TrajectoryChunk) |
//! | `lpnav/<run>/demo/<actor>` | [`DemoChunk`](crate::messages::DemoChunk) |
//! | `lpnav/<run>/weights/<policy>` | [`WeightsUpdate`](crate::messages::WeightsUpdate) (also a queryable for late joiners) |
//! | `lpnav/<run>/curriculum/<policy>` | [`CurriculumUpdate`](crate::messages::CurriculumUpdate) (also a queryable for late joiners) |
//! | `lpnav/<run>/stats/<actor>` | [`EpisodeStats`](crate::messages::EpisodeStats) |
//! | `lpnav/<run>/hello/<actor>` | [`ActorHello`](crate::messages::ActorHello) |
//! | `lpnav/<run>/alive/<role>/<id>/<session>` | liveliness token of a live actor ([`AliveRole`]: PPO actor or demo collector; `<session>`: its Zenoh session id, one per process start) |
//! | `lpnav/<source>/telemetry/<stream>` | [`Telemetry`](crate::messages::Telemetry) |
//! | `lpnav/<source>/goal` | [`NavGoal`](crate::messages::NavGoal) |
//!
//! A training run's actors publish telemetry with `<source>` = the run id and
//! `<stream>` = the actor (and env) id, so `lpnav/*/telemetry/**` sees robots
//! and training alike.
use crate::error::KeyError;

pub const ROOT: &str = "lpnav";

/// Checks one key segment: non-empty, and none of Zenoh's special characters.
pub fn segment<'a>(what: &'static str, value: &'a str) -> Result<&'a str, KeyError> {
    if value.is_empty() {
        return Err(KeyError::Empty { what });
    }
    if let Some(ch) = value.chars().find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))) {
        return Err(KeyError::BadChar { what, value: value.into(), ch });
    }
    Ok(value)
}

/// What a liveliness token's holder is. The PPO learner waits for a chunk
/// from every live PPO actor; a demo collector on the same run publishes no
/// chunks, so it must not be waited for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AliveRole {
    /// An actor publishing trajectory chunks for the PPO learner.
    PpoActor,
    /// A collector publishing demo chunks for a distiller.
    DemoCollector,
}

impl AliveRole {
    /// The key segment naming the role.
    pub fn segment(self) -> &'static str {
        match self {
            AliveRole::PpoActor => "ppo-actor",
            AliveRole::DemoCollector => "demo-collector",
        }
    }
}

/// Keys of one run (or one telemetry source: same top-level segment).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    run: String,
}

impl Keys {
    pub fn new(run: &str) -> Result<Self, KeyError> {
        Ok(Self { run: segment("run id", run)?.to_string() })
    }
    pub fn run(&self) -> &str {
        &self.run
    }
    fn key(&self, kind: &str, leaf: &str) -> String {
        format!("{ROOT}/{}/{kind}/{leaf}", self.run)
    }
    /// Keys take ids validated at construction of the actor/policy id, so
    /// these are infallible; ids are checked with [`segment`].
    pub fn traj(&self, actor: &str) -> String {
        self.key("traj", actor)
    }
    pub fn traj_all(&self) -> String {
        self.key("traj", "*")
    }
    /// `lpnav/<run>/demo/<policy>/<actor>`: demo chunks for one planner
    /// variant (`planner-dr`, `planner-odom`), so each distiller receives
    /// only the observation layout it trains on.
    pub fn demo(&self, policy: &str, actor: &str) -> String {
        self.key("demo", &format!("{policy}/{actor}"))
    }
    /// Every actor's demo chunks for `policy`.
    pub fn demo_all(&self, policy: &str) -> String {
        self.key("demo", &format!("{policy}/*"))
    }
    pub fn weights(&self, policy: &str) -> String {
        self.key("weights", policy)
    }
    /// The learner's velocity-curriculum state for `policy`.
    pub fn curriculum(&self, policy: &str) -> String {
        self.key("curriculum", policy)
    }
    pub fn weights_all(&self) -> String {
        self.key("weights", "*")
    }
    pub fn stats(&self, actor: &str) -> String {
        self.key("stats", actor)
    }
    pub fn stats_all(&self) -> String {
        self.key("stats", "*")
    }
    pub fn hello(&self, actor: &str) -> String {
        self.key("hello", actor)
    }
    pub fn hello_all(&self) -> String {
        self.key("hello", "*")
    }
    /// `lpnav/<run>/alive/<role>/<id>/<session>`: the token a live process
    /// holds. The session segment makes each start of a process its own
    /// token: Zenoh merges tokens of one key, so a restarted actor whose
    /// token appeared before its dead predecessor's was withdrawn would
    /// otherwise show neither a leave nor a join.
    pub fn alive(&self, role: AliveRole, id: &str, session: &str) -> String {
        self.key("alive", &format!("{}/{id}/{session}", role.segment()))
    }
    /// Every live process of one role.
    pub fn alive_all(&self, role: AliveRole) -> String {
        self.key("alive", &format!("{}/*/*", role.segment()))
    }
    /// `lpnav/<source>/telemetry/<stream>`
    pub fn telemetry(&self, stream: &str) -> String {
        self.key("telemetry", stream)
    }
    /// Every telemetry stream of this source.
    pub fn telemetry_all(&self) -> String {
        self.key("telemetry", "**")
    }
    /// `lpnav/<source>/goal`: where a deployed robot takes its goals.
    pub fn goal(&self) -> String {
        format!("{ROOT}/{}/goal", self.run)
    }
}

/// Every telemetry stream of every source.
pub fn telemetry_everywhere() -> String {
    format!("{ROOT}/*/telemetry/**")
}

/// Who holds a liveliness token: the process id and the session (one per
/// start of that process), read from `lpnav/<run>/alive/<role>/<id>/<session>`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct AliveHolder {
    pub id: String,
    pub session: String,
}

impl AliveHolder {
    /// `None` for a key that is not a liveliness token's.
    pub fn from_key(key: &str) -> Option<Self> {
        let mut rest = key.rsplit('/');
        let (session, id, _role, alive) = (rest.next()?, rest.next()?, rest.next()?, rest.next()?);
        (alive == "alive" && !id.is_empty() && !session.is_empty())
            .then(|| Self { id: id.to_string(), session: session.to_string() })
    }
}

/// The last segment of a key (the actor id of `lpnav/<run>/traj/<actor>`).
pub fn leaf(key: &str) -> &str {
    key.rsplit('/').next().unwrap_or(key)
}
