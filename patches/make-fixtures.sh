#!/usr/bin/env bash
# Regenerates the recorded fixtures under tests/fixtures/ from the lockstep sim. Needed when a
# core's behaviour changes on purpose, a message layout changes, or the sim or the stand graph
# does; tests/replay_cores.rs then checks the cores against the new recording.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup-python.sh
tools/patch-crates.sh
cargo build --release --workspace --locked
cargo test --release -p abot-integration --test replay_cores -- --ignored regenerate_stand_fixture --nocapture
du -sh tests/fixtures/stand_lockstep
