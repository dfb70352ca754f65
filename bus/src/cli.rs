//! The command-line flags every lpnav process uses to join the bus (the
//! telemetry tools, the deploy runtime, the distiller, the demo collector),
//! defined once so that `--connect`/`--listen`/`--mode` mean the same
//! everywhere.
use crate::{Bus, BusConfig, BusError, Mode};
use std::path::PathBuf;

/// Where to join the bus. Without options: the single-machine default
/// (`configs/zenoh/local.json5`): be the hub on tcp/127.0.0.1:7448 if the
/// port is free, listen on a free loopback port, connect to the hub, so
/// every default lpnav process on the machine meets every other one.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct BusArgs {
    /// Zenoh endpoint to connect to (repeatable), e.g. tcp/ROUTER_HOST:7447.
    /// Replaces the config's list (and, without --listen, this process no
    /// longer competes for the local hub port).
    #[arg(long = "connect", value_name = "ENDPOINT", global = true)]
    pub connect: Vec<String>,
    /// Endpoint to listen on (repeatable). Replaces the config's list; an
    /// endpoint that cannot be bound (e.g. the port is taken) is an error.
    #[arg(long = "listen", value_name = "ENDPOINT", global = true)]
    pub listen: Vec<String>,
    /// Listen on nothing (a pure client of the endpoints given).
    #[arg(long = "no-listen", global = true, conflicts_with = "listen")]
    pub no_listen: bool,
    /// Zenoh mode: peer, client or router.
    #[arg(long, value_name = "MODE", global = true)]
    pub mode: Option<Mode>,
    /// A Zenoh json5 config file (e.g. configs/zenoh/client.json5).
    #[arg(long = "zenoh-config", value_name = "FILE", global = true)]
    pub zenoh_config: Option<PathBuf>,
}

impl BusArgs {
    pub fn to_config(&self, run_id: &str, sender_id: &str) -> BusConfig {
        let mut config = BusConfig::local(run_id).with_sender(sender_id);
        config.config_file.clone_from(&self.zenoh_config);
        config.mode = self.mode;
        if !self.connect.is_empty() {
            config.connect = Some(self.connect.clone());
        }
        if self.no_listen {
            config.listen = Some(Vec::new());
        } else if !self.listen.is_empty() {
            config.listen = Some(self.listen.clone());
        }
        config
    }

    /// Opens the bus, telling the user where it went on stderr. `run_id`
    /// goes into the headers of what this process publishes.
    pub fn open(&self, run_id: &str, sender_id: &str) -> Result<Bus, BusError> {
        let config = self.to_config(run_id, sender_id);
        let bus = Bus::open(&config)?;
        eprintln!("{sender_id}: joined the bus as {} ({})", bus.zenoh_id(), config.describe());
        Ok(bus)
    }
}

