# Source this file (`source env.sh`) to use the workspace: the venv, the colcon
# overlay, and loopback-only DDS discovery by default. `make setup` must have run once.
_softarm_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" && pwd)"
if [ ! -x "$_softarm_root/.venv/bin/python" ] || [ ! -f "$_softarm_root/install/local_setup.bash" ]; then
  echo "env.sh: run 'make setup' in $_softarm_root first" >&2
  return 1 2>/dev/null || exit 1
fi
# shellcheck disable=SC1091
source "$_softarm_root/.venv/bin/activate"
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
# colcon's local_setup reads unset variables; relax nounset around it.
_softarm_nounset=0; case $- in *u*) _softarm_nounset=1; set +u;; esac
# shellcheck disable=SC1091
source "$_softarm_root/install/local_setup.bash"
[ "$_softarm_nounset" = 1 ] && set -u
# Every package's executables (what `ros2 run` finds) as plain commands, too.
for _softarm_bin in "$_softarm_root"/install/*/lib/softarm_*; do
  case ":$PATH:" in *":$_softarm_bin:"*) ;; *) PATH="$_softarm_bin:$PATH";; esac
done
export PATH
unset _softarm_bin
# DDS discovery stays on this machine unless you chose otherwise before sourcing this
# (SUBNET, or LOCALHOST with ROS_STATIC_PEERS, to run across machines: see
# docs/multi-machine.md). Tests, the demo, benchmarks and CI always use LOCALHOST.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-0}"
export SOFTARM_ROOT="$_softarm_root"
unset _softarm_root _softarm_nounset
