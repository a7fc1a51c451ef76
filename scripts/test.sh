#!/usr/bin/env bash
# THE test command of comm_planner (README "Test"; .ci/run calls it). Self-sufficient: it first
# runs scripts/setup.sh --no-main-job (seconds when already set up, a full set-up on a clean
# clone), then the whole pytest suite from the repository root, on parallel workers.
#
# Usage: bash scripts/test.sh [PYTEST ARGS...]   e.g. bash scripts/test.sh test/test_cli.py -x
#        bash scripts/test.sh -m "not slow"      the fast tier for development
# Workers: COMM_PLANNER_TEST_WORKERS (default: the number of cores, at most 4; 0 runs the tests
# in this one process). Whole test files go to one worker each (--dist loadfile), so a module's
# fixtures are built once per run.
# DDS stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST). ROS_DOMAIN_ID (default 80) is
# the base of the domains the tests use: test/conftest.py hands each test of worker k one of
# BASE + k * SPAN .. BASE + (k + 1) * SPAN - 1 (SPAN = COMM_PLANNER_DOMAIN_SPAN, default 5), so
# a run takes BASE .. BASE + WORKERS * SPAN - 1 and runs with ranges that do not overlap do not
# collide.
# Fails when a test fails, and when no test ran (pytest exit status 5).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
bash "$here/scripts/setup.sh" --no-main-job
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-80}
export PATH="$here/.venv/bin:$PATH"
cd "$here"
# the ROS tests wait on node processes as much as they compute, so one worker per core keeps
# both busy; more than 4 would take domains past the 101 that conftest allows from base 80
cores=$(nproc 2> /dev/null || echo 2)
workers=${COMM_PLANNER_TEST_WORKERS:-$((cores < 4 ? cores : 4))}
[[ "$workers" =~ ^[0-9]+$ ]] || {
  echo "test.sh: COMM_PLANNER_TEST_WORKERS=$workers: a whole number, please (0: no workers)" >&2
  exit 2; }
parallel=()
((workers > 0)) && parallel=(-n "$workers" --dist loadfile)
echo "== test: pytest, $workers worker(s) (ROS_DOMAIN_ID base $ROS_DOMAIN_ID," \
     "$ROS_AUTOMATIC_DISCOVERY_RANGE)"
status=0
"$here/.venv/bin/python" -m pytest "${parallel[@]}" "$@" || status=$?
if ((status == 5)); then
  echo "test.sh: FAILED: pytest collected no tests" >&2
  exit 1
fi
exit "$status"
