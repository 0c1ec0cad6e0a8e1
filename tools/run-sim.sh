#!/usr/bin/env bash
# The main job: installs what it needs, builds the workspace and launches the graph against the
# MuJoCo sim (launch_configs/sim.yaml, realtime). Ctrl-C stops it. `--learned` runs the learned
# policies trained in the project instead of the model-based backends: the locomotion runner on
# its student (policies/locomotion_student) instead of the trot, the motion tracker on the
# flow-matching student (policies/tracking_student) instead of PD on the reference. Other arguments go to `abot launch` (e.g. --run-dir DIR, --set NODE.PARAM=VALUE).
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
  # Each backend's default policy is the trained student.
  # The bridge ramps the student's targets faster (its torque is in them: policies/locomotion_student).
  learned=(--set perceptive_locomotion.backend=onnx --set motor_bridge.target_rate_factor=1.2
    --set motion_tracker.backend=flow)
fi
exec target/release/abot launch launch_configs/sim.yaml "${learned[@]}" "$@"
