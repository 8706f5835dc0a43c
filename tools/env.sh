# Source this file to get the bowsim environment in a shell:
#   . tools/env.sh
# It activates .venv, points the ament index at it (the venv has no local_setup.*), and overlays
# the colcon workspace with local_setup.bash (setup.bash would drop the venv from AMENT_PREFIX_PATH).
_bowsim_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# shellcheck disable=SC1091
. "$_bowsim_root/.venv/bin/activate"
export AMENT_PREFIX_PATH=$VIRTUAL_ENV
# shellcheck disable=SC1091
. "$_bowsim_root/ros_ws/install/local_setup.bash"
unset _bowsim_root
