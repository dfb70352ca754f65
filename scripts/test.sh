#!/usr/bin/env bash
# Runs every test of the workspace, installing what is missing first.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
# LPNAV_PYTHON=1: the suite also runs the Python telemetry client.
LPNAV_PYTHON=1 scripts/setup.sh
cargo test --workspace --locked
