//! Errors of the telemetry tools: each names the file, key or stage.
use lpnav_bus::BusError;
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum TelemetryError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("ray table: {reason}")]
    RayTable { reason: String },
    #[error("{action} {path}: {source}")]
    Io { action: &'static str, path: PathBuf, source: std::io::Error },
    #[error("MCAP {action} ({path}): {source}")]
    Mcap { action: &'static str, path: PathBuf, source: mcap::McapError },
    #[error("{path} holds no lpnav raw channel (schema `lpnav.*`, encoding `{encoding}`): nothing to replay")]
    NothingToReplay { path: PathBuf, encoding: &'static str },
    #[error("writing to the terminal: {0}")]
    Output(std::io::Error),
    #[error("layout {path}: {reason}")]
    Layout { path: PathBuf, reason: String },
    #[error("Foxglove WebSocket server on {address}: {reason}")]
    Foxglove { address: String, reason: String },
    #[error("invalid option {option}: {reason}")]
    InvalidOption { option: &'static str, reason: String },
}
