#!/usr/bin/env bash
# The line's own frames for training the region net: 18 closed-loop runs of bench_line.py (5 batches
# each, the default perception and FCE) with every frame saved (--save-frames). Seeds 2000-2017: no
# benchmark of this project uses them, and make_data.py's first frames use 1000-1639.
#   OUT/a: seeds 2000-2011 (496 frames when the shipped net was trained), OUT/b: seeds 2012-2017 (262).
# Then: python scripts/region_net/make_data.py --out DATA/line_a --frames OUT/a (and b), and train.py
# --data DATA/first DATA/line_a DATA/line_b (docs/perception.md, "Twenty-seventh round").
# Usage, in the project's environment (. scripts/setup_env.sh): bash scripts/region_net/line_frames.sh OUT
set -euo pipefail
out=${1:?usage: line_frames.sh OUT}
root=$(cd "$(dirname "$0")/../.." && pwd)
fams=(position_constraints mixed position_constraints cluster_features position_constraints mixed
      position_constraints mixed position_constraints cluster_features position_constraints mixed)
belts_a=(grey green blue white grey blue green grey white grey blue green)
belts_b=(blue grey green grey white blue)
run() {   # run DIR SEED FAMILY BELT
  python "$root/benchmarks/bench_line.py" --family "$3" --seed "$2" --batches 5 --methods improved_fce \
    --belt "$4" --save-frames "$1" --json > /dev/null
  echo "$3 seed $2 belt $4: $(ls "$1" | wc -l) frames in $1"
}
for i in $(seq 0 11); do run "$out/a" $((2000 + i)) "${fams[$i]}" "${belts_a[$i]}"; done
for i in $(seq 0 5); do run "$out/b" $((2012 + i)) "${fams[$i]}" "${belts_b[$i]}"; done
