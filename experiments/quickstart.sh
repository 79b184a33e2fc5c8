#!/usr/bin/env bash
# The main job on the embedded default: synthesize a small Human3.6M-format dataset,
# inspect it, and draw training batches from it.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bin="${LIFTKIT_BIN:-$root/build/cli/liftkit}"
run="${LIFTKIT_RUN_DIR:-$root/runs/quickstart}"
mkdir -p "$run"
"$bin" data synth --out "$run/synth.h5" --frames 300 --seed 1 --noise-px 2
"$bin" data inspect "$run/synth.h5"
"$bin" bench data --data "$run/synth.h5" --batches 20
