# Sourced by scripts/test.sh and scripts/demo.sh (after scripts/bootstrap.sh):
# the ROS environment of the checkout's virtual environment. Expects $root and $venv.

# ROS 2 tools find packages through the ament index of each prefix listed here;
# the ROS wheels and sphstereo_ros are installed into the venv's prefix.
case ":${AMENT_PREFIX_PATH:-}:" in
  *":$venv:"*) ;;
  *) export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
# A domain of our own (1..100, from the PID) keeps a run apart from other ROS
# users and parallel runs on this machine, and discovery stays on the loopback
# interface. ROS_LOCALHOST_ONLY is not set: it is deprecated in Jazzy and would
# override the discovery range with a warning.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 100 + 1 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# OpenMP threads that spin while waiting steal the few cores from the node's
# callbacks and from each other (RAFT on 2 loaded cores ran up to 50 x slower);
# passive waiting costs nothing measurable when the machine is idle.
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-PASSIVE}"
