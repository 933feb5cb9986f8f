#!/usr/bin/env bash
# The main job: the live demo of sphstereo_ros on this machine, no GPU, camera or
# internet needed. Sets up .venv (scripts/bootstrap.sh), then runs sim_node (a
# ray-traced fisheye rig) and disparity_node as two processes over DDS, prints a
# live line per second and a summary, and writes a picture to out/demo/.
#
# Usage: scripts/demo.sh [left_right|top_bottom] [DEMO OPTIONS...]
#   DEMO OPTIONS: --duration S (20), --rate HZ (15), --scene room|outdoor|lowtex,
#                 --backend auto|dis|raft_small, --weights FILE, --params FILE, --out DIR
#   or SPHSTEREO_DEMO_ORIENTATION=top_bottom scripts/demo.sh
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
cd "$root"

bash "$root/scripts/bootstrap.sh"
# shellcheck source=ros_env.sh
source "$root/scripts/ros_env.sh"

orientation="${SPHSTEREO_DEMO_ORIENTATION:-left_right}"
case "${1:-}" in
  left_right|top_bottom) orientation="$1"; shift ;;
esac
# 3 MB fisheye images between processes: the shared-memory profile of config/.
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$root/config/fastdds_large_images.xml}"
export FASTDDS_DEFAULT_PROFILES_FILE="${FASTDDS_DEFAULT_PROFILES_FILE:-$FASTRTPS_DEFAULT_PROFILES_FILE}"
export ROS_LOG_DIR="${ROS_LOG_DIR:-$root/out/demo/ros_log}"

exec "$venv/bin/python" -m sphstereo_ros.ros.demo --orientation "$orientation" "$@"
