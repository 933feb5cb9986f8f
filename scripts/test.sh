#!/usr/bin/env bash
# Run the whole test suite (test/) with the project's virtual environment.
# Usage: scripts/test.sh [PYTEST_ARGS...]
# Creates or refreshes .venv through scripts/bootstrap.sh first. Exits 0 only
# when tests were collected and none failed.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
cd "$root"

bash "$root/scripts/bootstrap.sh"

# ROS 2 tools find packages through the ament index of each prefix listed here;
# the ROS wheels and sphstereo_ros are installed into the venv's prefix.
case ":${AMENT_PREFIX_PATH:-}:" in
  *":$venv:"*) ;;
  *) export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
# Node tests talk over real DDS: a domain of our own (1..100, from the PID)
# keeps them apart from other ROS users and parallel runs on this machine, and
# discovery stays on the loopback interface. ROS_LOCALHOST_ONLY is not set: it
# is deprecated in Jazzy and would override the discovery range with a warning.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 100 + 1 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# Node logs of a test run are of no use afterwards; keep them out of ~/.ros.
log_dir="$(mktemp -d)"
trap 'rm -rf "$log_dir"' EXIT
export ROS_LOG_DIR="${ROS_LOG_DIR:-$log_dir}"

echo "[test] ROS_DOMAIN_ID=$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE"
rc=0
"$venv/bin/python" -m pytest "$@" || rc=$?
if [ "$rc" -eq 5 ]; then
  echo "[test] FAILED: pytest collected no tests (exit 5); a suite that runs nothing is an error" >&2
fi
exit "$rc"
