#!/usr/bin/env bash
# Runs every test of the workspace, installing what is missing first.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
scripts/setup.sh
cargo test --workspace --locked
