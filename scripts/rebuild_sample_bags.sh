#!/usr/bin/env bash
# Rebuild the shipped sample bags (bags/) from the real US-101 pair extract in ../shared/ngsim.
# Only shared/ngsim rows are shipped (the CommonRoad-derived rows stay out: licence unconfirmed).
# Usage: scripts/rebuild_sample_bags.sh [NGSIM_EXTRACT_DIR]
#   (default: $COMM_PLANNER_SHARED/ngsim, else ../shared/ngsim beside the repository)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
shared="${COMM_PLANNER_SHARED:-$here/../shared}"
src="${1:-$shared/ngsim}"
py="${PYTHON:-$here/.venv/bin/python}"
cd "$here"
"$py" -m comm_planner.cli convert-ngsim "$src" --out bags --seed 0 --force \
    --pairs S001,S002,S008,S019,S022,S023
"$py" -m comm_planner.cli bag-info bags
