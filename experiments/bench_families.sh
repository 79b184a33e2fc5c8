#!/usr/bin/env bash
# Training and evaluation throughput of the three published 27-frame models in one run:
# `liftkit bench train` and `liftkit bench eval`, each repeated REPEATS times (default 3),
# medians printed at the end with the targets of docs/models.md. Run it on an idle machine.
#   bash experiments/bench_families.sh [REPEATS]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
liftkit="${LIFTKIT:-$root/build/cli/liftkit}"
repeats="${1:-3}"
configs=(videopose3d_27f graph_attention_27f gcn_attention_27f)
log="$(mktemp)"
trap 'rm -f "$log"' EXIT

median() { sort -g | awk '{ v[NR] = $1 } END { print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }'; }

declare -A train_sps train_gf eval_fps eval_gf
for config in "${configs[@]}"; do
  sps=() gf=() fps=() egf=()
  for ((i = 1; i <= repeats; i++)); do
    "$liftkit" bench train --config "$config" --batches 10 --warmup 2 > "$log"
    sps+=("$(sed -n 's/^samples\/s (median step): \([0-9.]*\).*/\1/p' "$log")")
    gf+=("$(sed -n 's/^achieved: \([0-9.]*\) GFLOP.*/\1/p' "$log")")
    echo "$config train run $i: ${sps[-1]} samples/s, ${gf[-1]} GFLOP/s" >&2
    "$liftkit" bench eval --config "$config" --frames 10000 --repeats 1 --long-frames 0 > "$log"
    # "evaluate (+metrics)  fp32   8224 frames/s   140.6 GFLOP/s" (the precision column since bf16)
    read -r f g < <(sed -n 's/^ *evaluate (+metrics) *\(fp32\|bf16\)\? *\([0-9.]*\) frames\/s *\([0-9.]*\) GFLOP.*/\2 \3/p' "$log")
    fps+=("$f") egf+=("$g")
    echo "$config eval run $i: $f frames/s, $g GFLOP/s" >&2
  done
  train_sps[$config]="$(printf '%s\n' "${sps[@]}" | median)"
  train_gf[$config]="$(printf '%s\n' "${gf[@]}" | median)"
  eval_fps[$config]="$(printf '%s\n' "${fps[@]}" | median)"
  eval_gf[$config]="$(printf '%s\n' "${egf[@]}" | median)"
done

printf '\n%-22s %14s %14s %14s %14s\n' config "train samp/s" "train GFLOP/s" "eval frames/s" "eval GFLOP/s"
for config in "${configs[@]}"; do
  printf '%-22s %14s %14s %14s %14s\n' "$config" "${train_sps[$config]}" "${train_gf[$config]}" \
    "${eval_fps[$config]}" "${eval_gf[$config]}"
done
vp=videopose3d_27f
awk -v ga="${train_sps[graph_attention_27f]}" -v vp="${train_sps[$vp]}" \
    -v gt="${train_gf[gcn_attention_27f]}" -v vt="${train_gf[$vp]}" \
    -v ge="${eval_gf[gcn_attention_27f]}" -v ve="${eval_gf[$vp]}" 'BEGIN {
  printf "graph_attention training samples/s vs VideoPose3D single-frame: %.2fx (target >= 0.8)\n", ga / vp
  printf "gcn_attention GFLOP/s vs VideoPose3D: training %.2fx, evaluation %.2fx (target >= 0.6)\n", gt / vt, ge / ve
}'
echo "medians of $repeats runs; $(nproc) cores"
# Window evaluation of graph attention in bounded memory: peak RSS for a 100,000-frame sequence.
"$liftkit" bench eval --config graph_attention_27f --frames 1000 --repeats 1 --long-frames 100000 |
  grep 'peak memory'
