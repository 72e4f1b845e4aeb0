#!/usr/bin/env bash
# Sets up everything a command of this project needs, and is fast when nothing
# is missing. Source it (". scripts/setup_env.sh") or call it; it:
#   1. creates .venv (Python 3.11) if there is none,
#   2. installs requirements.txt when it changed (stamp in .venv),
#   3. rewrites the ROS wheels' build-machine CMake paths,
#   4. colcon-builds src/ when a package manifest, interface or setup file changed,
#   5. exports the environment (venv + install/setup.sh, localhost discovery).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
log() { printf '[setup_env] %s\n' "$*" >&2; }

if [ ! -x "$VENV/bin/python" ]; then
  PY="${PYTHON:-}"
  if [ -z "$PY" ]; then
    for cand in python3.11 python3; do
      if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
        PY="$cand"; break
      fi
    done
  fi
  [ -n "$PY" ] || { log "ERROR: Python 3.11 is needed (the ROS 2 Jazzy wheels are cp311); set PYTHON=/path/to/python3.11"; exit 1; }
  log "creating $VENV with $PY"
  "$PY" -m venv "$VENV"
fi

req_hash="$(sha256sum "$ROOT/requirements.txt" | cut -d' ' -f1)"
if [ "$(cat "$VENV/.requirements.sha256" 2>/dev/null || true)" != "$req_hash" ]; then
  log "installing requirements.txt into $VENV"
  exec 8>"$VENV/.install.lock"; flock 8
  "$VENV/bin/python" -m pip install --quiet --upgrade pip wheel >&2
  "$VENV/bin/python" -m pip install --quiet -r "$ROOT/requirements.txt" >&2
  "$VENV/bin/python" "$ROOT/scripts/fix_wheel_cmake_paths.py" >&2
  echo "$req_hash" > "$VENV/.requirements.sha256"
  flock -u 8
fi

# shellcheck disable=SC1091
set +u; . "$VENV/bin/activate"; set -u
export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"

# One build at a time: several shells (or test runs) may call this at once.
exec 9>"$ROOT/.venv/.build.lock"
flock 9
src_hash="$(cd "$ROOT" && find src -type f \( -name package.xml -o -name setup.py -o -name setup.cfg \
  -o -name CMakeLists.txt -o -name '*.msg' -o -name '*.srv' -o -name '*.action' -o -path '*/resource/*' \) \
  -print0 | sort -z | xargs -0 sha256sum | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$ROOT/install/.src.sha256" 2>/dev/null || true)" != "$src_hash" ]; then
  log "colcon build (interfaces or package manifests changed)"
  (cd "$ROOT" && colcon --log-base "$ROOT/log" build --base-paths src --symlink-install \
      --cmake-args -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF \
      --event-handlers console_direct- >&2) || { log "ERROR: colcon build failed; see $ROOT/log/latest_build"; exit 1; }
  echo "$src_hash" > "$ROOT/install/.src.sha256"
fi
flock -u 9

set +u
# shellcheck disable=SC1091
. "$ROOT/install/setup.sh"
set -u
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export GRASP_FCE_ROOT="$ROOT"
# Camera-sized messages over shared memory (see the comment in the file).
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$ROOT/config/fastdds_large_data.xml}"
