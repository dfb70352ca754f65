//! Where a process sits on the bus: Zenoh mode, endpoints, config file, and
//! the run/sender ids stamped into every envelope header.
//!
//! Resolution order when building the Zenoh config: the file named by
//! [`BusConfig::config_file`] (or, without one, the built-in copy of
//! `configs/zenoh/local.json5`), then each field of [`BusConfig`] that is set
//! overrides the file, then [`BusConfig::zenoh_overrides`] last.
//!
//! The built-in default is the single-machine hub topology: every process
//! listens on [`LOCAL_HUB_ENDPOINT`] when it is free (retrying in the
//! background while another process holds it), listens on an OS-chosen
//! loopback port, and connects to the hub; gossip then links every pair.
//! So any set of default processes on one machine finds each other in any
//! start order, with nothing to start first.
use crate::error::BusError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;

/// `configs/zenoh/local.json5`, compiled in so that a binary run from any
/// directory still gets the single-machine default.
pub const LOCAL_CONFIG_JSON5: &str = include_str!("../../configs/zenoh/local.json5");

/// The well-known loopback endpoint of `local.json5`: whichever default
/// process binds it first is the hub, and every default process connects to
/// it.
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
    /// Without `listen`, it also drops the file's hub endpoints (those it
    /// both listens on and connects to) from its listen list: a process
    /// pointed elsewhere does not compete for the local hub port.
    pub connect: Option<Vec<String>>,
    /// Endpoints to listen on (`Some(vec![])` clears the file's list). They
    /// bind when the session opens or the open fails, naming the endpoint.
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
    /// A peer of the single-machine default (`local.json5` as shipped): the
    /// hub if [`LOCAL_HUB_ENDPOINT`] is free, else a member connected to it.
    pub fn local(run_id: &str) -> Self {
        Self { run_id: run_id.into(), ..Self::default() }
    }

    /// The same topology as [`BusConfig::local`] around another hub
    /// endpoint (tests use a free port so they never touch the real hub).
    pub fn local_with_hub(run_id: &str, hub: &str) -> Self {
        let retrying = format!("{hub}#exit_on_failure=false");
        Self::local(run_id)
            .with_zenoh("listen/endpoints", serde_json::json!([retrying, "tcp/127.0.0.1:0"]))
            .with_zenoh("connect/endpoints", serde_json::json!([hub]))
    }

    /// A fixed hub that fails to open if [`LOCAL_HUB_ENDPOINT`] is taken,
    /// and connects to nobody.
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
        // Computed before `set` borrows the config.
        let own_listen: Option<Vec<String>> = match (&self.connect, &self.listen) {
            (Some(_), None) => {
                let hub = endpoint_list(&config, "connect/endpoints");
                Some(
                    endpoint_list(&config, "listen/endpoints")
                        .into_iter()
                        .filter(|l| !hub.iter().any(|h| endpoint_address(h) == endpoint_address(l)))
                        .collect(),
                )
            }
            _ => None,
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
        if let Some(own) = own_listen {
            set("listen/endpoints", own.into())?;
        }
        if let Some(listen) = &self.listen {
            set("listen/endpoints", listen.clone().into())?;
            // A file may let listeners retry in the background (the hub
            // endpoint of local.json5); endpoints asked for by name must bind
            // now, or the open fails with the reason (e.g. the port is taken).
            set("listen/timeout_ms", 0.into())?;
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
            None if self.listen.is_none() && self.connect.is_none() && self.zenoh_overrides.is_empty() => {
                format!("built-in local.json5: hub {LOCAL_HUB_ENDPOINT}, bound when free, always connected to")
            }
            None => "built-in local.json5".into(),
        };
        let mode = self.mode.map(|m| m.as_str()).unwrap_or("mode as configured");
        format!("{mode} ({file}), listen {}, connect {}", list(&self.listen), list(&self.connect))
    }
}

/// The endpoints at `path` of `config` when they are one plain list (a
/// per-mode object is left alone: empty).
fn endpoint_list(config: &zenoh::Config, path: &str) -> Vec<String> {
    config.get_json(path).ok().and_then(|text| serde_json::from_str::<Vec<String>>(&text).ok()).unwrap_or_default()
}

/// `proto/address` of an endpoint, without its `?metadata` and `#config`.
fn endpoint_address(endpoint: &str) -> &str {
    endpoint.split(['?', '#']).next().unwrap_or(endpoint)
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
    fn the_default_competes_for_the_hub_and_connects_to_it() {
        let z = BusConfig::local("t").to_zenoh().unwrap();
        let listen: Vec<String> = serde_json::from_str(&z.get_json("listen/endpoints").unwrap()).unwrap();
        assert_eq!(listen, ["tcp/127.0.0.1:7448#exit_on_failure=false", "tcp/127.0.0.1:0"]);
        let connect: Vec<String> = serde_json::from_str(&z.get_json("connect/endpoints").unwrap()).unwrap();
        assert_eq!(connect, [LOCAL_HUB_ENDPOINT]);
        // Zenoh retries a listener in the background only under a nonzero
        // global listen timeout.
        assert_eq!(listen_timeout_ms(&z), -1);
    }

    /// The global listen timeout for peers (the value Zenoh reads).
    fn listen_timeout_ms(z: &zenoh::Config) -> i64 {
        let v: serde_json::Value = serde_json::from_str(&z.get_json("listen/timeout_ms").unwrap()).unwrap();
        v.get("peer").unwrap_or(&v).as_i64().unwrap()
    }

    #[test]
    fn explicit_endpoints_leave_the_hub_alone() {
        // Pointed elsewhere: the hub endpoint leaves the listen list.
        let z = BusConfig::local("t").with_connect(["tcp/127.0.0.1:9"]).to_zenoh().unwrap();
        assert_eq!(z.get_json("listen/endpoints").unwrap(), r#"["tcp/127.0.0.1:0"]"#);
        // Asked to listen: bind now or fail.
        let z = BusConfig::local("t").with_listen(["tcp/127.0.0.1:7448"]).to_zenoh().unwrap();
        assert_eq!(listen_timeout_ms(&z), 0);
        assert_eq!(z.get_json("connect/endpoints").unwrap(), format!(r#"["{LOCAL_HUB_ENDPOINT}"]"#));
        // Another hub port, same topology.
        let z = BusConfig::local_with_hub("t", "tcp/127.0.0.1:9").to_zenoh().unwrap();
        assert_eq!(z.get_json("listen/endpoints").unwrap(), r#"["tcp/127.0.0.1:9#exit_on_failure=false","tcp/127.0.0.1:0"]"#);
        assert_eq!(z.get_json("connect/endpoints").unwrap(), r#"["tcp/127.0.0.1:9"]"#);
        assert_eq!(listen_timeout_ms(&z), -1);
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
