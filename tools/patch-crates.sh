#!/usr/bin/env bash
# Our fixes to crates we depend on (tools/patches/*.patch, each offered upstream): each crate is
# unpacked from its published archive into .patched/<name>-<version> (ignored by git, and outside
# target/ so that `cargo clean` keeps it), the patch applied, and Cargo.toml's [patch.crates-io]
# builds against it. Idempotent; run before any cargo command of a fresh clone (tools/test.sh,
# tools/run-sim.sh, tools/make-fixtures.sh and docker/Dockerfile do).
set -euo pipefail
cd "$(dirname "$0")/.."

# name version sha256-of-the-published-.crate patches (comma-separated, applied in order)
CRATES=(
  "rustdds 0.15.1 42683a88b9dc025d7d45771b88d20846443b4901ec4b045ca78b8dd316ab616f tools/patches/rustdds-0.15.1-retry-interrupted-poll.patch,tools/patches/rustdds-0.15.1-short-lease.patch,tools/patches/rustdds-0.15.1-late-joiner-history.patch,tools/patches/rustdds-0.15.1-security-one-handle-per-matched-endpoint.patch,tools/patches/rustdds-0.15.1-security-unauthenticated-on-open-topics.patch,tools/patches/rustdds-0.15.1-security-payload-padding.patch,tools/patches/rustdds-0.15.1-security-plugins-lock-wait.patch,tools/patches/rustdds-0.15.1-volatile-joiner-owes-nothing.patch,tools/patches/rustdds-0.15.1-announcement-clock.patch"
  "ros2-client 0.12.1 1fe08f96d441e37bffbfa487f3feebbdc5952ee6db2edc7861592913328f7031 tools/patches/ros2-client-0.12.1-clock-type.patch,tools/patches/ros2-client-0.12.1-validate-use-sim-time.patch,tools/patches/ros2-client-0.12.1-forward-dds-status.patch"
)

for entry in "${CRATES[@]}"; do
  read -r name version sha patch_list <<<"$entry"
  IFS=, read -r -a patches <<<"$patch_list"
  dest=".patched/$name-$version"
  stamp="$dest/.abot-patch-$(cat "${patches[@]}" | sha256sum | cut -c1-16)"
  [[ -f "$stamp" ]] && continue
  cargo_home="${CARGO_HOME:-${HOME:-/nonexistent}/.cargo}"
  archive=$(ls "$cargo_home"/registry/cache/*/"$name-$version.crate" 2>/dev/null | head -1 || true)
  if [[ -z "$archive" ]]; then
    mkdir -p .patched
    archive=".patched/$name-$version.crate"
    curl -sSfL "https://static.crates.io/crates/$name/$name-$version.crate" -o "$archive"
  fi
  echo "$sha  $archive" | sha256sum -c --quiet -
  rm -rf "$dest" && mkdir -p .patched
  tar -xzf "$archive" -C .patched
  for patch in "${patches[@]}"; do
    patch -s -d "$dest" -p1 <"$patch"
    echo "patched $name $version with $patch"
  done
  touch "$stamp"
done
