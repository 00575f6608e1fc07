#!/usr/bin/env bash
# `make demo`: plan the robust (1, 1) gait, serve it, walk it on a speed profile in simulation, log and plot.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
# The demo runs its own planner: a domain of its own (unless the caller chose one), so that it never
# answers, or is answered by, a planner_node left running in the workspace's domain.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( 60 + $$ % 40 ))}"
# shellcheck disable=SC1091
source ros2_ws/env.sh
echo "== demo: ROS_DOMAIN_ID=$ROS_DOMAIN_ID, discovery $ROS_AUTOMATIC_DISCOVERY_RANGE"
python -m hzd_bringup.demo --out out/demo "$@"
