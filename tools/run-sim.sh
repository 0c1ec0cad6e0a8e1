#!/usr/bin/env bash
# The main job: installs what it needs, builds the workspace and launches the graph against the
# MuJoCo sim (launch_configs/sim.yaml, realtime). Ctrl-C stops it. `--learned` first runs the
# locomotion runner on the shipped learned student (policies/locomotion_student) instead of the
# trot. Other arguments go to `abot launch` (e.g. --run-dir DIR, --set NODE.PARAM=VALUE).
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup-python.sh
# DDS Security (RustDDS's `security` feature, `abot keystore`) links the system's OpenSSL.
if ! pkg-config --exists openssl 2>/dev/null; then
  apt-get update -qq && apt-get install -y -qq pkg-config libssl-dev >/dev/null
fi
tools/patch-crates.sh
cargo build --release --locked
learned=()
if [ "${1:-}" = "--learned" ]; then
  shift
  learned=(--set perceptive_locomotion.backend=onnx) # its default policy: the student
fi
exec target/release/abot launch launch_configs/sim.yaml "${learned[@]}" "$@"
