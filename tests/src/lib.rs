//! Integration tests for lpnav live in `tests/tests/`: each drives real
//! processes, real Zenoh sessions on 127.0.0.1, the real MuJoCo and libtorch.
//! This library holds the small helpers they share.

use std::path::PathBuf;

/// The repository root (where `Cargo.toml` of the workspace lives).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `cargo` as the test harness was started with.
pub fn cargo() -> std::process::Command {
    std::process::Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
}
