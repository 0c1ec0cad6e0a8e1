#!/usr/bin/env bash
# The project's test command (README, .ci/run): installs what it needs, checks formatting and lints,
# then runs every Rust and Python test. All DDS traffic stays on loopback; each test claims its own
# ROS_DOMAIN_ID.
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n==> %s\n' "$*"; }

step "System libraries and Python environment (.venv)"
# MuJoCo renders snapshots headless through EGL (mesa); install it where the image lacks it.
if ! ldconfig -p | grep -q 'libEGL.so.1'; then
  apt-get update -qq && apt-get install -y -qq libegl1 libgl1-mesa-dri libgles2 >/dev/null
fi
tools/setup-python.sh
# pyo3 (nodes/py) builds against the venv's interpreter in every cargo step below, so no step
# rebuilds it for another.
export PYO3_PYTHON="$PWD/.venv/bin/python"
# DDS Security (RustDDS's `security` feature, `abot keystore`) links the system's OpenSSL.
if ! pkg-config --exists openssl 2>/dev/null; then
  apt-get update -qq && apt-get install -y -qq pkg-config libssl-dev >/dev/null
fi
tools/patch-crates.sh

step "Formatting and lints"
cargo fmt --all --check
.venv/bin/ruff check msgs/python tests/python nodes policies tools
.venv/bin/ruff format --check msgs/python tests/python nodes policies tools
cargo clippy --release --workspace --all-targets --locked -- -D warnings

step "The node cores build without the DDS stack (cargo tree of each core, no default features)"
for core in abot-msgs abot-robot abot-metrics abot-estimator abot-gait abot-policy motor-bridge behavior-arbiter \
  perceptive-locomotion motion-tracker ik-reference hand-fusion abot-motions lidar-memory; do
  tree=$(cargo tree --locked -p "$core" --no-default-features -e normal --prefix none)
  if grep -E '^(rustdds|ros2-client) ' <<<"$tree"; then
    echo "$core depends on the DDS stack without its feature \`node\`" >&2
    exit 1
  fi
done
echo "no rustdds or ros2-client in the dependency tree of any core"
# And the cores without ONNX compile so (the ones with it share tract, whose second feature set would
# cost minutes to build); checked, not built: code generation of a feature set no one runs would
# cost two minutes of CI.
cargo check --release --locked --lib --no-default-features -p motor-bridge -p behavior-arbiter -p abot-metrics -p ik-reference -p hand-fusion -p abot-motions -p lidar-memory -p abot-gait

step "Build (the graph tests launch target/release/{abot,motor_bridge,behavior_arbiter})"
cargo build --release --workspace --locked

step "Python bindings of the node cores (abot_py, for training and its parity test)"
tools/build-bindings.sh

step "Rust tests"
cargo test --release --workspace --locked

step "Python tests"
.venv/bin/python -m pytest -q tests/python
