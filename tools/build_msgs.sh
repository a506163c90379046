#!/usr/bin/env bash
# Build msg_defs/vabh_msgs with colcon and install it into the venv prefix (the
# same build a ROS user's `colcon build` runs; then no environment is needed).
# The ros-jazzy wheels' exported cmake files name the wheel builder's Python and
# numpy include dirs; they are rewritten to this venv's own first.
set -euo pipefail
VENV=$(cd "${1:-.venv}" && pwd)
PY="$VENV/bin/python"
SRC=$(cd "$(dirname "$0")/../msg_defs" && pwd)
BUILD="$VENV/.build"
PY_INC=$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
NP_INC=$("$PY" -c 'import numpy; print(numpy.get_include())')
{ grep -rl "/opt/python/cp311-cp311" "$VENV/share" --include='*.cmake' 2>/dev/null || true; } |
while read -r f; do
  sed -i -e "s#/opt/python/cp311-cp311/include/python3.11#$PY_INC#g" \
         -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/[a-z_/]*include#$NP_INC#g" "$f"
done
rm -rf "$BUILD" && mkdir -p "$BUILD"
export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
"$VENV/bin/colcon" --log-base "$BUILD/log" build --base-paths "$SRC" --build-base "$BUILD" \
  --install-base "$VENV" --merge-install --packages-select vabh_msgs \
  --cmake-args -DPython3_EXECUTABLE="$PY" -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release \
  > "$BUILD/colcon.log" 2>&1 || { tail -50 "$BUILD/colcon.log"; exit 1; }
"$PY" -c 'from vabh_msgs.msg import SignalBlock, ControllerState, FrequencyResponse, Attenuation' \
  || { echo "vabh_msgs built but does not import"; exit 1; }
echo "vabh_msgs installed into $VENV (colcon)"
