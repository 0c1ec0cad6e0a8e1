#!/usr/bin/env bash
# The main job: installs what it needs, builds the workspace and launches the graph against the
# MuJoCo sim (launch_configs/sim.yaml, realtime). Ctrl-C stops it. Extra arguments go to
# `abot launch` (e.g. --run-dir DIR).
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup-python.sh
# DDS Security (RustDDS's `security` feature, `abot keystore`) links the system's OpenSSL.
if ! pkg-config --exists openssl 2>/dev/null; then
  apt-get update -qq && apt-get install -y -qq pkg-config libssl-dev >/dev/null
fi
tools/patch-crates.sh
cargo build --release --locked
exec target/release/abot launch launch_configs/sim.yaml "$@"
