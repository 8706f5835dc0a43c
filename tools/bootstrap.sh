#!/usr/bin/env bash
# Set up what `make demo` and `make test` need, one step at a time:
#   tools/bootstrap.sh deps    - .venv (Python 3.12 or 3.11, see find_python) with the pinned wheels,
#                                bowsim_core installed editable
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

# The Python of the venv: BOWSIM_PYTHON when set, else the newest of python3.12 / python3.11 found
# on PATH or among pyenv's versions (`tools/bootstrap.sh python [X.Y ...]` prints it). The ROS 2
# Jazzy wheels on PyPI exist for cp312 (Jazzy's own platform, Ubuntu 24.04) and cp311 only.
find_python() {
  local v c versions=("$@")
  if [ -n "${BOWSIM_PYTHON:-}" ]; then
    echo "$BOWSIM_PYTHON"
    return
  fi
  [ ${#versions[@]} -gt 0 ] || versions=(3.12 3.11)
  for v in "${versions[@]}"; do
    for c in "python$v" "$(pyenv root 2>/dev/null)"/versions/"$v".*/bin/"python$v"; do
      if "$c" -c 'import sys' >/dev/null 2>&1; then  # a pyenv shim of an inactive version fails
        echo "$c"
        return
      fi
    done
  done
}

step_deps() {
  local py ver
  if [ -x "$VENV/bin/python" ] && [ -z "${BOWSIM_PYTHON:-}" ]; then
    py=$VENV/bin/python  # an existing venv keeps its Python
  else
    py=$(find_python)
  fi
  [ -n "$py" ] || fail "python" "install Python 3.12 or 3.11 with venv and headers (Ubuntu 24.04: apt-get install python3.12-venv python3.12-dev), or set BOWSIM_PYTHON=/path/to/python"
  ver=$("$py" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null) \
    || fail "python" "BOWSIM_PYTHON=$py does not run"
  case "$ver" in
    3.11|3.12) ;;
    *) fail "python" "$py is Python $ver; the ROS 2 Jazzy wheels are built for Python 3.12 and 3.11 only. Set BOWSIM_PYTHON=/path/to/python3.12 (or 3.11)" ;;
  esac
  if [ -x "$VENV/bin/python" ] && ! "$VENV/bin/python" -c "import sys; assert '%d.%d' % sys.version_info[:2] == '$ver'" 2>/dev/null; then
    fail "venv" "$VENV was made with another Python than $py (Python $ver); remove it (rm -rf .venv ros_ws/build ros_ws/install) or unset BOWSIM_PYTHON"
  fi
  echo "bowsim setup: Python $ver ($py)"
  if [ ! -x "$VENV/bin/python" ]; then
    echo "bowsim setup: creating $VENV"
    "$py" -m venv "$VENV" || fail "venv" "install the venv module (Debian/Ubuntu: apt-get install python$ver-venv), then rm -rf .venv and retry"
  fi
  echo "bowsim setup: installing pinned dependencies (requirements.txt + constraints.txt)"
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check -r requirements.txt -c constraints.txt \
    || fail "pip install" "check that PyPI is reachable (pip config list); a partial venv can be removed with rm -rf .venv"
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check --no-deps -e . \
    || fail "pip install -e ." "pyproject.toml must be valid; see the pip output above"
  # what the project dropped but an older venv still holds: numba loads every installed numba
  # extension in every process (rocket-fft imported scipy.fft there, issue 17)
  "$VENV/bin/python" -m pip uninstall -q -y --disable-pip-version-check rocket-fft >/dev/null 2>&1 || true
  fix_wheel_cmake
  # Rerun analytics off for every project command (ros-integration.md section 3.8).
  "$VENV/bin/rerun" analytics disable >/dev/null 2>&1 || true
}

# manylinux quirk: the ROS wheels' CMake export files name the include directories of the build
# machine (/opt/python/cp3XX-cp3XX/...). Point them at this venv's Python and numpy headers.
# Only files inside .venv are rewritten.
fix_wheel_cmake() {
  local pyinc npinc tag ver files
  pyinc=$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
  npinc=$("$VENV/bin/python" -c 'import numpy; print(numpy.get_include())')
  ver=$("$VENV/bin/python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')
  tag=cp${ver/./}-cp${ver/./}
  [ -f "$pyinc/Python.h" ] || fail "python headers" "Python.h not found in $pyinc; install the Python $ver development headers (Debian/Ubuntu: apt-get install python$ver-dev)"
  files=$(grep -rl "/opt/python/$tag" "$VENV/share" --include='*.cmake' 2>/dev/null || true)
  [ -z "$files" ] && return 0
  echo "bowsim setup: pointing the wheels' CMake include paths at $pyinc"
  # shellcheck disable=SC2086
  sed -i "s#/opt/python/$tag/include/python$ver#$pyinc#g; s#/opt/python/$tag/lib/python$ver/site-packages/numpy/_core/include#$npinc#g" $files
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
  python) shift; find_python "$@" ;;
  build) step_build ;;
  *) echo "usage: tools/bootstrap.sh deps|build|python [X.Y ...]" >&2; exit 2 ;;
esac
