#!/usr/bin/env bash
# The main job on the embedded default: everything on this machine, a local
# Zenoh peer on 127.0.0.1, no router to start. Extra arguments go to lpnav.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
scripts/setup.sh
if [ $# -eq 0 ]; then
  set -- train --config configs/train/smoke.toml
fi
exec cargo run --locked -q -p lpnav -- "$@"
