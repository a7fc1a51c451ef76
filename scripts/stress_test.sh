#!/usr/bin/env bash
# Load check: the ROS-marked tests (real DDS, node processes) with N busy processes beside them.
#
# Usage: bash scripts/stress_test.sh [-n BUSY] [-r REPEAT] [PYTEST ARGS...]
#   -n BUSY    busy-loop processes started beside the tests (default 2: both cores of a 2-core
#              machine taken by someone else)
#   -r REPEAT  run the ROS tests this many times in a row; stop at the first failing run
#              (default 1; the acceptance check is -r 5)
# The tests run on the workers scripts/test.sh uses (COMM_PLANNER_TEST_WORKERS, default the number
# of cores, at most 4; 0 for none). Each run uses its own domains: base ROS_DOMAIN_ID (default
# 20) + 5 * WORKERS per run, and worker k of a run takes base + 5k .. base + 5k + 4; DDS stays on
# loopback. Prints one line per run (passed/failed, wall time, load average) and a final tally.
# Exits 0 only when every run passed. Not part of .ci/run (it takes several minutes per run).
set -uo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
busy=2
repeat=1
while getopts "n:r:h" opt; do
  case "$opt" in
    n) busy=$OPTARG ;;
    r) repeat=$OPTARG ;;
    h) sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) exit 2 ;;
  esac
done
shift $((OPTIND - 1))
[[ "$busy" =~ ^[0-9]+$ && "$repeat" =~ ^[1-9][0-9]*$ ]] || {
  echo "stress_test.sh: -n and -r take whole numbers (-r >= 1)" >&2; exit 2; }
py="$here/.venv/bin/python"
[[ -x "$py" ]] || { echo "stress_test.sh: no $py; run bash scripts/setup.sh first" >&2; exit 1; }
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
base=${ROS_DOMAIN_ID:-20}
cores=$(nproc 2> /dev/null || echo 2)
workers=${COMM_PLANNER_TEST_WORKERS:-$((cores < 4 ? cores : 4))}
[[ "$workers" =~ ^[0-9]+$ ]] || {
  echo "stress_test.sh: COMM_PLANNER_TEST_WORKERS=$workers: a whole number, please" >&2; exit 2; }
parallel=()
((workers > 0)) && parallel=(-n "$workers" --dist loadfile)
step=$((5 * (workers > 0 ? workers : 1)))   # domains one run takes (conftest: span 5 a worker)
pids=()
cleanup() { ((${#pids[@]})) && kill "${pids[@]}" 2> /dev/null; wait 2> /dev/null; }
trap cleanup EXIT INT TERM
for ((i = 0; i < busy; i++)); do
  python3 -c 'while True: pass' &
  pids+=($!)
done
echo "== stress: $busy busy process(es), $repeat run(s) of the ros-marked tests," \
     "$workers worker(s)"
cd "$here"
passed=0
for ((run = 1; run <= repeat; run++)); do
  t0=$SECONDS
  log=$(mktemp)
  ROS_DOMAIN_ID=$((base + step * (run - 1))) "$py" -m pytest -m ros -q -p no:cacheprovider \
    "${parallel[@]}" "$@" > "$log" 2>&1
  status=$?
  tail_line=$(tail -n 1 "$log")
  load=$(cut -d' ' -f1-3 /proc/loadavg)
  if ((status == 0)); then
    passed=$((passed + 1))
    echo "run $run/$repeat: PASSED in $((SECONDS - t0)) s (load $load): $tail_line"
  else
    echo "run $run/$repeat: FAILED in $((SECONDS - t0)) s (load $load): $tail_line"
    grep -E '^(FAILED|ERROR)|AssertionError|arrived' "$log" | head -20
    echo "(full log: $log)"
    break
  fi
  rm -f "$log"
done
echo "== stress: $passed of $repeat run(s) passed with $busy busy process(es)"
((passed == repeat))
