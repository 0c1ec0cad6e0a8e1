#!/usr/bin/env bash
# The main job: installs what it needs, builds the workspace and launches the graph against the
# MuJoCo sim (launch_configs/sim.yaml, realtime). Ctrl-C stops it. Extra arguments go to
# `abot launch` (e.g. --run-dir DIR).
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup-python.sh
tools/patch-crates.sh
cargo build --release --locked
exec target/release/abot launch launch_configs/sim.yaml "$@"
