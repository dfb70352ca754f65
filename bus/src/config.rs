//! Where a process sits on the bus: Zenoh mode, endpoints, config file, and
//! the run/sender ids stamped into every envelope header.
//!
//! Resolution order when building the Zenoh config: the file named by
//! [`BusConfig::config_file`] (or, without one, the built-in copy of
//! `configs/zenoh/local.json5`), then each field of [`BusConfig`] that is set
//! overrides the file, then [`BusConfig::zenoh_overrides`] last.
use crate::error::BusError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;

/// `configs/zenoh/local.json5`, compiled in so that a binary run from any
/// directory still gets the single-machine default.
pub const LOCAL_CONFIG_JSON5: &str = include_str!("../../configs/zenoh/local.json5");

/// The loopback endpoint the hub process (the learner) listens on in a
/// single-machine run; every other peer of `local.json5` connects to it.
pub const LOCAL_HUB_ENDPOINT: &str = "tcp/127.0.0.1:7448";

/// Zenoh's three roles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    Peer,
    Client,
    Router,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Mode {
    type Err = BusError;
    fn from_str(s: &str) -> Result<Self, BusError> {
        match s {
            "peer" => Ok(Mode::Peer),
            "client" => Ok(Mode::Client),
            "router" => Ok(Mode::Router),
            other => Err(BusError::InvalidConfig {
                field: "mode",
                reason: format!("`{other}` is not one of peer, client, router"),
            }),
        }
    }
}

/// How one process joins the bus. `None` fields keep whatever the config
/// file (or the built-in `local.json5`) says.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BusConfig {
    /// Run id: the first segment of the run's keys and `Header::run_id`.
    pub run_id: String,
    /// Sender id stamped into every header this process publishes; together
    /// with the key it names one sequence-numbered stream.
    pub sender_id: String,
    /// A Zenoh json5/yaml config file; `None` uses the built-in `local.json5`.
    pub config_file: Option<PathBuf>,
    pub mode: Option<Mode>,
    /// Endpoints to connect to (`Some(vec![])` clears the file's list).
    pub connect: Option<Vec<String>>,
    /// Endpoints to listen on (`Some(vec![])` clears the file's list).
    pub listen: Option<Vec<String>>,
    /// Multicast scouting. `None`: off unless a `config_file` turns it on
    /// (Zenoh's own default is on, which lpnav never wants implicitly).
    pub multicast_scouting: Option<bool>,
    /// Raw Zenoh settings applied last: config path (`a/b/c`) to a json value,
    /// e.g. `"scouting/gossip/enabled": false`.
    pub zenoh_overrides: BTreeMap<String, serde_json::Value>,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            run_id: "default".into(),
            sender_id: default_sender_id(),
            config_file: None,
            mode: None,
            connect: None,
            listen: None,
            multicast_scouting: None,
            zenoh_overrides: BTreeMap::new(),
        }
    }
}

/// `<host>-<pid>`: unique per process on a cluster, readable in telemetry.
pub fn default_sender_id() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_default();
    let host: String = host.trim().chars().filter(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')).collect();
    let host = if host.is_empty() { "host".to_string() } else { host };
    format!("{host}-{}", std::process::id())
}

impl BusConfig {
    /// A peer of the single-machine default (`local.json5` as shipped):
    /// listens on an OS-chosen loopback port, connects to the hub.
    pub fn local(run_id: &str) -> Self {
        Self { run_id: run_id.into(), ..Self::default() }
    }

    /// The hub of a single-machine run (the learner): listens on
    /// [`LOCAL_HUB_ENDPOINT`] and connects to nobody.
    pub fn local_hub(run_id: &str) -> Self {
        Self::local(run_id).with_listen([LOCAL_HUB_ENDPOINT]).with_connect(Vec::<String>::new())
    }

    /// A peer on its own: listens on `listen` (use `tcp/127.0.0.1:0` or a
    /// port from [`free_loopback_endpoint`]) and connects to `connect`.
    /// Tests build their topology from this so they never touch the hub port.
    pub fn loopback(run_id: &str, listen: &[&str], connect: &[&str]) -> Self {
        Self::local(run_id).with_listen(listen.iter().copied()).with_connect(connect.iter().copied())
    }

    /// A client of the router at `router` (multi-machine runs).
    pub fn client_of(run_id: &str, router: &str) -> Self {
        Self { mode: Some(Mode::Client), ..Self::local(run_id) }
            .with_connect([router])
            .with_listen(Vec::<String>::new())
    }

    pub fn with_sender(mut self, sender_id: &str) -> Self {
        self.sender_id = sender_id.into();
        self
    }
    pub fn with_mode(mut self, mode: Mode) -> Self {
        self.mode = Some(mode);
        self
    }
    pub fn with_connect<S: Into<String>>(mut self, endpoints: impl IntoIterator<Item = S>) -> Self {
        self.connect = Some(endpoints.into_iter().map(Into::into).collect());
        self
    }
    pub fn with_listen<S: Into<String>>(mut self, endpoints: impl IntoIterator<Item = S>) -> Self {
        self.listen = Some(endpoints.into_iter().map(Into::into).collect());
        self
    }
    pub fn with_config_file(mut self, path: impl Into<PathBuf>) -> Self {
        self.config_file = Some(path.into());
        self
    }
    /// Sets one raw Zenoh config value (applied after everything else).
    pub fn with_zenoh(mut self, path: &str, value: serde_json::Value) -> Self {
        self.zenoh_overrides.insert(path.into(), value);
        self
    }

    /// The Zenoh config this `BusConfig` resolves to.
    pub fn to_zenoh(&self) -> Result<zenoh::Config, BusError> {
        lpnav_proto::keys::segment("run id", &self.run_id)
            .map_err(|e| BusError::InvalidConfig { field: "run_id", reason: e.to_string() })?;
        if self.sender_id.is_empty() {
            return Err(BusError::InvalidConfig { field: "sender_id", reason: "is empty".into() });
        }
        let mut config = match &self.config_file {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| BusError::ConfigFile { path: path.clone(), reason: e.to_string() })?,
            None => zenoh::Config::from_json5(LOCAL_CONFIG_JSON5).map_err(|e| BusError::ConfigFile {
                path: PathBuf::from("<built-in configs/zenoh/local.json5>"),
                reason: e.to_string(),
            })?,
        };
        let mut set = |path: &str, value: serde_json::Value| -> Result<(), BusError> {
            let text = value.to_string();
            config
                .insert_json5(path, &text)
                .map_err(|e| BusError::ConfigValue { path: path.into(), value: text, reason: e.to_string() })
        };
        if let Some(mode) = self.mode {
            set("mode", mode.as_str().into())?;
        }
        if let Some(connect) = &self.connect {
            set("connect/endpoints", connect.clone().into())?;
        }
        if let Some(listen) = &self.listen {
            set("listen/endpoints", listen.clone().into())?;
        }
        // Only an explicit file may turn multicast on implicitly.
        match (self.multicast_scouting, &self.config_file) {
            (Some(on), _) => set("scouting/multicast/enabled", on.into())?,
            (None, None) => set("scouting/multicast/enabled", false.into())?,
            (None, Some(_)) => {}
        }
        for (path, value) in &self.zenoh_overrides {
            set(path, value.clone())?;
        }
        Ok(config)
    }

    /// One line for logs: `peer (built-in local.json5), listen [...], connect [...]`.
    pub fn describe(&self) -> String {
        let list = |v: &Option<Vec<String>>| match v {
            Some(v) => format!("{v:?}"),
            None => "as configured".into(),
        };
        let file = match &self.config_file {
            Some(p) => p.display().to_string(),
            None => "built-in local.json5".into(),
        };
        let mode = self.mode.map(|m| m.as_str()).unwrap_or("mode as configured");
        format!("{mode} ({file}), listen {}, connect {}", list(&self.listen), list(&self.connect))
    }
}

/// `tcp/127.0.0.1:<port>` with a port that was free a moment ago: binds an
/// OS-chosen port and releases it. Lets a test know its listener's address
/// in advance (Zenoh's locator query is an unstable API).
pub fn free_loopback_endpoint() -> Result<String, BusError> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0")
        .map_err(|e| BusError::InvalidConfig { field: "listen", reason: format!("finding a free loopback port: {e}") })?;
    let port = listener
        .local_addr()
        .map_err(|e| BusError::InvalidConfig { field: "listen", reason: format!("reading the bound port: {e}") })?
        .port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_configs_parse() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/zenoh");
        for name in ["local.json5", "router.json5", "client.json5"] {
            let path = root.join(name);
            let cfg = BusConfig::local("t").with_config_file(&path);
            let z = cfg.to_zenoh().unwrap_or_else(|e| panic!("{name}: {e}"));
            let multicast = z.get_json("scouting/multicast/enabled").unwrap();
            assert_eq!(multicast, "false", "{name} must ship with multicast scouting off");
        }
    }

    #[test]
    fn overrides_apply() {
        let cfg = BusConfig::loopback("t", &["tcp/127.0.0.1:0"], &[]).with_mode(Mode::Client);
        let z = cfg.to_zenoh().unwrap();
        assert_eq!(z.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(z.get_json("connect/endpoints").unwrap(), "[]");
        assert_eq!(z.get_json("scouting/multicast/enabled").unwrap(), "false");
        let hub = BusConfig::local_hub("t").to_zenoh().unwrap();
        assert!(hub.get_json("listen/endpoints").unwrap().contains("127.0.0.1:7448"));
    }

    #[test]
    fn bad_run_id_is_refused() {
        assert!(matches!(BusConfig::local("a/b").to_zenoh(), Err(BusError::InvalidConfig { field: "run_id", .. })));
    }

    #[test]
    fn bus_config_round_trips_serde() {
        let cfg = BusConfig::local_hub("r1").with_zenoh("scouting/gossip/enabled", false.into());
        let text = serde_json::to_string(&cfg).unwrap();
        let back: BusConfig = serde_json::from_str(&text).unwrap();
        assert_eq!(back, cfg);
    }
}
