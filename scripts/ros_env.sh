# Sourced by scripts/test.sh and scripts/demo.sh (after scripts/bootstrap.sh):
# the ROS environment of the checkout's virtual environment. Expects $root and $venv.

# ROS 2 tools find packages through the ament index of each prefix listed here;
# the ROS wheels and sphstereo_ros are installed into the venv's prefix.
case ":${AMENT_PREFIX_PATH:-}:" in
  *":$venv:"*) ;;
  *) export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
# A domain of our own keeps a run apart from other ROS users and from parallel runs
# on this machine, and discovery stays on the loopback interface. Unless
# ROS_DOMAIN_ID is set, the first of the domains 1..100 (starting from one derived
# from the PID) whose lock file this shell can hold is taken; the lock lasts as long
# as the shell and its children, so two runs of these scripts never share a domain.
# Without flock, the PID alone picks it. ROS_LOCALHOST_ONLY is not set: it is
# deprecated in Jazzy and would override the discovery range with a warning.
if [ -z "${ROS_DOMAIN_ID:-}" ] && command -v flock >/dev/null 2>&1; then
  for sphstereo_i in $(seq 0 99); do
    sphstereo_id=$(( ($$ + sphstereo_i) % 100 + 1 ))
    exec {sphstereo_domain_fd}>"${TMPDIR:-/tmp}/sphstereo_ros.domain.$sphstereo_id.lock" \
      2>/dev/null || continue
    if flock -n "$sphstereo_domain_fd"; then
      ROS_DOMAIN_ID=$sphstereo_id
      break
    fi
    exec {sphstereo_domain_fd}>&-
  done
  unset sphstereo_i sphstereo_id
fi
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 100 + 1 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# OpenMP threads that spin while waiting steal the few cores from the node's
# callbacks and from each other (RAFT on 2 loaded cores ran up to 50 x slower);
# passive waiting costs nothing measurable when the machine is idle.
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-PASSIVE}"
