#!/usr/bin/env bash
# Set up what `make demo` and `make test` need, one step at a time:
#   tools/bootstrap.sh deps    - .venv (Python 3.11) with the pinned wheels, bowsim_core installed editable
#   tools/bootstrap.sh build   - colcon build of ros_ws (bowsim_msgs, bowsim_nodes) against the venv
# The Makefile calls each step only when its inputs changed (stamps), so a second run is a no-op.
# Everything is kept inside this checkout (.venv, ros_ws/build|install|log): a system ROS 2 install
# is neither read nor modified.
set -eo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
VENV=$ROOT/.venv

fail() {
  echo "bowsim setup: step '$1' failed." >&2
  echo "  what to do: $2" >&2
  exit 1
}

step_deps() {
  local py=${PYTHON:-python3.11}
  command -v "$py" >/dev/null || fail "python" "install Python 3.11 (Debian: apt-get install python3.11 python3.11-venv) or set PYTHON=/path/to/python3.11"
  "$py" -c 'import sys; assert sys.version_info[:2] == (3, 11)' 2>/dev/null \
    || fail "python" "$py is not Python 3.11; the ROS 2 Jazzy wheels are built for cp311. Set PYTHON=/path/to/python3.11"
  if [ ! -x "$VENV/bin/python" ]; then
    echo "bowsim setup: creating $VENV"
    "$py" -m venv "$VENV" || fail "venv" "install the venv module (Debian: apt-get install python3.11-venv), then rm -rf .venv and retry"
  fi
  echo "bowsim setup: installing pinned dependencies (requirements.txt + constraints.txt)"
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check -r requirements.txt -c constraints.txt \
    || fail "pip install" "check that PyPI is reachable (pip config list); a partial venv can be removed with rm -rf .venv"
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check --no-deps -e . \
    || fail "pip install -e ." "pyproject.toml must be valid; see the pip output above"
  fix_wheel_cmake
  # Rerun analytics off for every project command (ros-integration.md section 3.8).
  "$VENV/bin/rerun" analytics disable >/dev/null 2>&1 || true
}

# manylinux quirk: the ROS wheels' CMake export files name the include directories of the build
# machine (/opt/python/cp311-cp311/...). Point them at this venv's Python and numpy headers.
# Only files inside .venv are rewritten.
fix_wheel_cmake() {
  local pyinc npinc files
  pyinc=$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
  npinc=$("$VENV/bin/python" -c 'import numpy; print(numpy.get_include())')
  [ -f "$pyinc/Python.h" ] || fail "python headers" "Python.h not found in $pyinc; install the Python 3.11 development headers (Debian: apt-get install python3.11-dev)"
  files=$(grep -rl "/opt/python/cp311-cp311" "$VENV/share" --include='*.cmake' 2>/dev/null || true)
  [ -z "$files" ] && return 0
  echo "bowsim setup: pointing the wheels' CMake include paths at $pyinc"
  # shellcheck disable=SC2086
  sed -i "s#/opt/python/cp311-cp311/include/python3.11#$pyinc#g; s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$npinc#g" $files
}

step_build() {
  command -v cmake >/dev/null || fail "colcon build" "cmake is missing (Debian: apt-get install cmake g++ make)"
  # shellcheck disable=SC1091
  . "$VENV/bin/activate"
  export AMENT_PREFIX_PATH=$VIRTUAL_ENV CMAKE_PREFIX_PATH=$VIRTUAL_ENV
  echo "bowsim setup: colcon build of ros_ws (log: ros_ws/log/latest_build)"
  # PYTHONDONTWRITEBYTECODE would make setuptools warn on stderr for bowsim_nodes; byte-compile.
  (cd ros_ws && env -u PYTHONDONTWRITEBYTECODE colcon build --event-handlers console_direct- \
      --cmake-args -DPython3_EXECUTABLE="$VIRTUAL_ENV/bin/python" -DBUILD_TESTING=OFF) \
    || fail "colcon build" "read ros_ws/log/latest_build/*/stderr.log; after a dependency change, rm -rf ros_ws/build ros_ws/install and retry"
}

case "${1:-}" in
  deps) step_deps ;;
  build) step_build ;;
  *) echo "usage: tools/bootstrap.sh deps|build" >&2; exit 2 ;;
esac
