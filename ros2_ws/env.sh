# Source this file to use the workspace: `source ros2_ws/env.sh` (bash).
# It activates .venv, points the ament index at the venv's ROS packages, sources the colcon
# install space, and keeps all DDS traffic on this machine.
_hzd_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export VIRTUAL_ENV="$_hzd_root/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
# CMake and ament_index find the wheels' packages through the venv prefix.
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
if [ -f "$_hzd_root/ros2_ws/install/setup.bash" ]; then
  # colcon's setup.bash is not `set -u` safe
  case $- in *u*) _hzd_had_u=1; set +u;; *) _hzd_had_u=0;; esac
  # shellcheck disable=SC1091
  source "$_hzd_root/ros2_ws/install/setup.bash"
  [ "$_hzd_had_u" = 1 ] && set -u
  export AMENT_PREFIX_PATH="$VIRTUAL_ENV:$AMENT_PREFIX_PATH"
  # No `ros2 run` on PyPI: put every package's executables (install/<pkg>/lib/<pkg>) on PATH instead,
  # so hzd-plan, request_gait, recorder, hzd-analyze, hzd-evaluate, ... run by name.
  for _hzd_bin in "$_hzd_root"/ros2_ws/install/*/lib/*/; do
    case ":$PATH:" in *":${_hzd_bin%/}:"*) ;; *) PATH="${_hzd_bin%/}:$PATH";; esac
  done
  export PATH
fi
# numpy's OpenBLAS picks its kernels by CPU at run time, and the Atalante NLP's saltation Hessian runs
# through numpy inside every IPOPT iteration: one kernel family (every AVX2 x86 CPU has Haswell's) gives
# every such machine the same iterations, in tests and in the planner alike (measured: no slower).
# CasADi's own OpenBLAS (MUMPS's) is built for one CPU type only. The caller's choice wins.
if [ -z "${OPENBLAS_CORETYPE:-}" ] && grep -qw avx2 /proc/cpuinfo 2>/dev/null; then
  export OPENBLAS_CORETYPE=Haswell
fi
# Never let discovery leave this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# One domain for every shell of this workspace, so that planner_node in one terminal and request_gait
# in another meet: the caller's ROS_DOMAIN_ID wins; else the workspace's own, chosen once in 60-99 (away
# from the default 0 of other ROS users of this machine) and kept in ros2_ws/domain_id.
if [ -z "${ROS_DOMAIN_ID:-}" ]; then
  _hzd_domain_file="$_hzd_root/ros2_ws/domain_id"
  _hzd_domain="$(cat "$_hzd_domain_file" 2>/dev/null || true)"
  case "$_hzd_domain" in
    ''|*[!0-9]*) _hzd_domain=$(( 60 + RANDOM % 40 )); echo "$_hzd_domain" > "$_hzd_domain_file" 2>/dev/null || true;;
  esac
  export ROS_DOMAIN_ID="$_hzd_domain"
  echo "ROS_DOMAIN_ID=$ROS_DOMAIN_ID (this workspace's, kept in ros2_ws/domain_id; export ROS_DOMAIN_ID to choose)" >&2
fi
unset _hzd_root _hzd_had_u _hzd_bin _hzd_domain _hzd_domain_file
