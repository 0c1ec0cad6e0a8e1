#!/usr/bin/env bash
# Builds `abot_py` (nodes/py: the node cores as a Python module, for training and its parity test)
# and installs it into .venv. Run after tools/setup-python.sh and tools/patch-crates.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
# The whole workspace, as tools/test.sh builds it: `-p abot-py` alone resolves its dependencies'
# features apart and rebuilt tract and ros2-client in CI (about 10 minutes).
PYO3_PYTHON="$PWD/.venv/bin/python" cargo build --release --locked --workspace
site=$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["platlib"])')
install -m 0644 target/release/libabot_py.so "$site/abot_py.abi3.so"
echo "abot_py installed in $site"
