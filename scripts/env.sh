# Source me: `source scripts/env.sh` gives a shell where `ros2 run`-style executables, rclpy and
# headless MuJoCo all work (after ./scripts/setup).
# The PyPI Jazzy wheels install an ament index under <venv>/share but set no AMENT_PREFIX_PATH;
# this file sets it, then sources colcon's install/setup.bash.
# Safe under `set -euo pipefail`: colcon's and ROS's setup files read unset variables
# (COLCON_TRACE, AMENT_TRACE_SETUP_FILES...), so the caller's -e/-u/pipefail are switched off
# while they run and restored afterwards.
# ($(set +o) would not do: command substitution drops -e.)
_vwr_opts=""
if [[ $- == *e* ]]; then _vwr_opts+="set -e;"; fi
if [[ $- == *u* ]]; then _vwr_opts+="set -u;"; fi
if [[ -o pipefail ]]; then _vwr_opts+="set -o pipefail;"; fi
set +eu +o pipefail
_vwr_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [[ -f /opt/ros/jazzy/setup.bash ]]; then
  source /opt/ros/jazzy/setup.bash
else
  case ":${AMENT_PREFIX_PATH:-}:" in
    *":$_vwr_root/.venv:"*) ;;
    *) export AMENT_PREFIX_PATH="$_vwr_root/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
  esac
fi
if [[ -x "$_vwr_root/.venv/bin/python" ]]; then
  export VIRTUAL_ENV="$_vwr_root/.venv"
  case ":$PATH:" in *":$VIRTUAL_ENV/bin:"*) ;; *) export PATH="$VIRTUAL_ENV/bin:$PATH" ;; esac
fi
if [[ "${1:-}" != "--no-install" && -f "$_vwr_root/install/setup.bash" ]]; then
  source "$_vwr_root/install/setup.bash"
fi
export MUJOCO_GL="${MUJOCO_GL:-egl}"
# ROS_HOME/logs inside the checkout would be committed by accident; keep the default (~/.ros).
unset _vwr_root
eval "$_vwr_opts"
unset _vwr_opts
