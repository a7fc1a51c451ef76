#!/usr/bin/env bash
# Build comm_planner_msgs (msg_defs/) with cmake against the ROS 2 Jazzy wheels in the venv and
# install it into the venv, so that rclpy finds the generated typesupport without sourcing.
# Usage: scripts/build_msgs.sh [VENV]   (default: .venv). Skips the build when nothing changed.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
venv=$(cd "${1:-$here/.venv}" && pwd)
build="$here/build/msgs"
stamp="$venv/.comm_planner_msgs.stamp"
digest=$(cat "$here"/msg_defs/msg/*.msg "$here"/msg_defs/CMakeLists.txt "$here"/msg_defs/package.xml \
  "$here"/msg_defs/cmake/pip_only_fix.cmake | sha256sum | cut -d' ' -f1)
if [[ -f "$stamp" && "$(cat "$stamp")" == "$digest" ]] && \
   "$venv/bin/python" -c 'import comm_planner_msgs.msg' 2>/dev/null; then
  echo "comm_planner_msgs: up to date"
  exit 0
fi
echo "comm_planner_msgs: building (cmake)"
rm -rf "$build"
mkdir -p "$build"
export AMENT_PREFIX_PATH="$venv"
export PATH="$venv/bin:$PATH"
cmake -S "$here/msg_defs" -B "$build" -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_PREFIX_PATH="$venv" -DCMAKE_INSTALL_PREFIX="$venv" \
  -DPython3_EXECUTABLE="$venv/bin/python" -DBUILD_TESTING=OFF \
  -DCMAKE_PROJECT_INCLUDE="$here/msg_defs/cmake/pip_only_fix.cmake" > "$build/configure.log" 2>&1 \
  || { tail -n 40 "$build/configure.log"; echo "comm_planner_msgs: cmake configure failed (log: $build/configure.log)" >&2; exit 1; }
cmake --build "$build" -j "$(nproc)" > "$build/build.log" 2>&1 \
  || { tail -n 40 "$build/build.log"; echo "comm_planner_msgs: build failed (log: $build/build.log)" >&2; exit 1; }
cmake --install "$build" > "$build/install.log" 2>&1
"$venv/bin/python" -c 'import comm_planner_msgs.msg' \
  || { echo "comm_planner_msgs: installed but not importable" >&2; exit 1; }
echo "$digest" > "$stamp"
echo "comm_planner_msgs: installed into $venv"
