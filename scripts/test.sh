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

# shellcheck source=ros_env.sh
source "$root/scripts/ros_env.sh"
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
