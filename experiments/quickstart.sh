#!/usr/bin/env bash
# The main job on the embedded default: synthesize a small Human3.6M-format dataset,
# inspect it, draw training batches from it, train configs/smoke.toml on it, evaluate
# the best checkpoint and print the per-action table, then animate one evaluated sequence
# as a BVH file and its HTML viewer. A few minutes on 2 cores.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bin="${LIFTKIT_BIN:-$root/build/cli/liftkit}"
run="${LIFTKIT_RUN_DIR:-$root/runs/quickstart}"
mkdir -p "$run"
data="$run/synth.h5"

echo "== 1/6 synthesize Human3.6M-format data"
"$bin" data synth --out "$data" --subjects S1,S5,S9,S11 --frames 120 --seed 1
echo "== 2/6 inspect it"
"$bin" data inspect "$data" | head -n 16
echo "== 3/6 sampler throughput"
"$bin" bench data --data "$data" --batches 10
echo "== 4/6 train configs/smoke.toml"
rm -rf "$run/smoke"
"$bin" train --config "$root/configs/smoke.toml" --data "$data" --out "$run/smoke"
echo "== 5/6 evaluate on S9 and S11"
"$bin" eval --checkpoint "$run/smoke/best.pt" --data "$data" --subjects S9,S11 \
    --json "$run/smoke/eval.json" --save-predictions "$run/smoke/predictions.h5"
echo "== 6/6 animate S9 / Walking 1 (camera 54138969) as BVH, with a viewer"
"$bin" bvh --positions "$run/smoke/predictions.h5" --subject S9 --action "Walking 1" --camera 54138969 \
    --out "$run/smoke/S9_walking_1.bvh"
"$bin" view "$run/smoke/S9_walking_1.bvh" --out "$run/smoke/S9_walking_1.html"
echo "run directory: $run/smoke (config.toml, metrics.csv, loss.svg, last.pt, best.pt, eval.json, predictions.h5)"
echo "animation: $run/smoke/S9_walking_1.bvh (import into Blender, Maya, MotionBuilder, Unity);"
echo "  open $run/smoke/S9_walking_1.html in a browser to play it"
