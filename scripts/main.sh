#!/usr/bin/env bash
# The main job: sets up what is missing, then runs the whole sorting line in
# simulation (robot_sim_node + perception_node + evaluator_node, each its own
# process as users start them) over generated batches, once with the improved
# FCE and once with the existing-FCE baseline, and prints the comparison.
# Extra arguments go to scripts/run_pipeline.py (see --help).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
. "$ROOT/scripts/setup_env.sh"
cd "$ROOT"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 90) + 110 ))}"
exec python "$ROOT/scripts/run_pipeline.py" "$@"
