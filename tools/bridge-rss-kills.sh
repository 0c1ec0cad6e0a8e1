#!/usr/bin/env bash
# The motor bridge's resident memory across restarts of another node: launches the lockstep walk
# graph (launch_configs/sim_walk.yaml, loopback only), kills the locomotion runner (SIGKILL) KILLS
# times, WAIT_S seconds apart (the launcher restarts it), and prints the bridge's VmRSS after each.
# malloc's environment (MALLOC_ARENA_MAX, MALLOC_MMAP_THRESHOLD_, ...) reaches the nodes.
#   tools/bridge-rss-kills.sh [KILLS=16] [WAIT_S=4]      (needs target/release built)
set -euo pipefail
cd "$(dirname "$0")/.."
kills=${1:-16}
wait_s=${2:-4}
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-77}
target/release/abot launch launch_configs/sim_walk.yaml >/dev/null 2>&1 &
launcher=$!
trap 'kill -INT $launcher 2>/dev/null; wait $launcher 2>/dev/null || true' EXIT
sleep 12
node_pid() { pgrep -P "$launcher" -f "$1 --params" | head -1; }
rss() { awk '/VmRSS/{print $2}' "/proc/$(node_pid motor_bridge)/status"; }
echo "start: bridge RSS $(rss) kB"
for i in $(seq 1 "$kills"); do
  # The restarted runner may not be up yet on a busy machine: wait for it.
  for _ in $(seq 20); do runner=$(node_pid perceptive_locomotion) && [ -n "$runner" ] && break; sleep 0.5; done
  kill -9 "$runner"
  sleep "$wait_s"
  echo "after kill $i: bridge RSS $(rss) kB"
done
