#!/usr/bin/env bash
# The training setup (policies/train): the Python environment, the bindings of the node cores,
# and the training framework (JAX on the CPU, about 600 MB). Not part of the main setup or CI.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup-python.sh
tools/patch-crates.sh
tools/build-bindings.sh
.venv/bin/pip install --quiet --disable-pip-version-check -r policies/train/requirements.txt
echo "training environment ready: .venv/bin/python -m policies.train.locomotion --help"
