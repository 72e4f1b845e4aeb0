#!/usr/bin/env bash
# `ros2 run` for this environment (the ros2 CLI is not in the PyPI wheel set):
#   scripts/ros2_run.sh <package> <executable> [args...]
# Sets up what is missing, then runs install/<package>/lib/<package>/<executable>,
# exactly the file `ros2 run` starts on a full ROS 2 install.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
[ $# -ge 2 ] || { echo "usage: $0 <package> <executable> [args...]" >&2; exit 2; }
pkg="$1"; exe="$2"; shift 2
# shellcheck disable=SC1091
. "$ROOT/scripts/setup_env.sh"
path="$ROOT/install/$pkg/lib/$pkg/$exe"
if [ ! -x "$path" ]; then
  echo "no executable '$exe' in package '$pkg'; available:" >&2
  ls "$ROOT/install/$pkg/lib/$pkg" 2>/dev/null >&2 || echo "  (package '$pkg' not built)" >&2
  exit 2
fi
exec "$path" "$@"
