#!/usr/bin/env bash
# Run the graph tests N times (default 20) beside one busy loop per core, and count the failures.
# A check for a developer before trusting a graph test, not a CI step (it takes 20 x the
# tests' time and loads the whole machine):
#   tools/stress_graph_tests.sh [N] [pytest args...]   (default: the graph and executable tests)
# Logs of failed rounds are kept in $TMPDIR/bowsim-stress.*; exit status 1 if any round failed.
cd "$(dirname "${BASH_SOURCE[0]}")/.." || exit 1
# shellcheck disable=SC1091
. tools/env.sh  # before set -u: colcon's local_setup.bash reads unset variables
set -uo pipefail
rounds=${1:-20}
shift $(($# > 0 ? 1 : 0))
tests=("$@")
[ ${#tests[@]} -gt 0 ] || tests=(tests/test_nodes_graph.py tests/test_executables.py
                                  tests/test_graph_handshake.py)
logs=$(mktemp -d "${TMPDIR:-/tmp}/bowsim-stress.XXXXXX")
loaders=()
stop_load() { for pid in "${loaders[@]}"; do kill "$pid" 2>/dev/null; done; }
trap stop_load EXIT
for _ in $(seq "$(nproc)"); do (while :; do :; done) & loaders+=($!); done
failed=0
for i in $(seq "$rounds"); do
  t0=$SECONDS
  if python -m pytest -q -p no:cacheprovider "${tests[@]}" > "$logs/round$i.log" 2>&1; then
    echo "round $i/$rounds: passed ($((SECONDS - t0)) s)"
    rm "$logs/round$i.log"
  else
    failed=$((failed + 1))
    echo "round $i/$rounds: FAILED ($((SECONDS - t0)) s): $(grep -E '^(FAILED|ERROR)' \
      "$logs/round$i.log" | tr '\n' ' ')"
  fi
done
echo "stress: $((rounds - failed)) of $rounds rounds passed beside $(nproc) busy loops" \
     "(load average $(cut -d' ' -f1-3 /proc/loadavg)); failed logs in $logs"
[ "$failed" -eq 0 ]
