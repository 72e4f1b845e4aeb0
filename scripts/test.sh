#!/usr/bin/env bash
# The test command: sets up what is missing, lints, runs every test.
# Extra arguments go to pytest (e.g. scripts/test.sh -k fce).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
. "$ROOT/scripts/setup_env.sh"
cd "$ROOT"
echo "[test] ruff check"
ruff check src test scripts benchmarks
echo "[test] pytest"
python -m pytest "$@"
