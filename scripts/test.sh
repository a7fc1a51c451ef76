#!/usr/bin/env bash
# THE test command of comm_planner (README "Test"; .ci/run calls it). Self-sufficient: it first
# runs scripts/setup.sh --no-main-job (seconds when already set up, a full set-up on a clean
# clone), then the whole pytest suite from the repository root.
#
# Usage: bash scripts/test.sh [PYTEST ARGS...]   e.g. bash scripts/test.sh test/test_cli.py -x
# DDS stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST). ROS_DOMAIN_ID (default 80) is
# the base of the domains the tests use: test/conftest.py hands each test one of
# ROS_DOMAIN_ID .. ROS_DOMAIN_ID + COMM_PLANNER_DOMAIN_SPAN - 1 (span default 5), so runs with
# different bases do not collide.
# Fails when a test fails, and when no test ran (pytest exit status 5).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
bash "$here/scripts/setup.sh" --no-main-job
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-80}
export PATH="$here/.venv/bin:$PATH"
cd "$here"
echo "== test: pytest (ROS_DOMAIN_ID base $ROS_DOMAIN_ID, $ROS_AUTOMATIC_DISCOVERY_RANGE)"
status=0
"$here/.venv/bin/python" -m pytest "$@" || status=$?
if ((status == 5)); then
  echo "test.sh: FAILED: pytest collected no tests" >&2
  exit 1
fi
exit "$status"
