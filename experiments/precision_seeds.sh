#!/usr/bin/env bash
# bf16 against fp32 accuracy over many seeds (docs/scaling.md, "bf16 on the CPU"): trains the
# smoke config (or the longer synthetic run) once per seed in each precision, the same seed
# giving both the same data order and initial weights, two runs at a time with one thread
# each, and prints the paired validation / training MPJPE differences of metrics.csv.
# One seed's validation MPJPE moves by several mm with the seed, so a 1 mm question needs
# the mean of many paired runs.
#   bash experiments/precision_seeds.sh [SEEDS] [smoke|long] [OUT]
# SEEDS defaults to 16; long = 10 epochs on 400 frames per action; OUT (default a temporary
# directory, removed at the end) keeps the runs.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
liftkit="${LIFTKIT:-$root/build/cli/liftkit}"
seeds="${1:-16}"
kind="${2:-smoke}"
case "$kind" in
  smoke | long) ;;
  *) echo "precision_seeds.sh: kind '$kind': expected smoke or long" >&2; exit 2 ;;
esac
if [[ -n "${3:-}" ]]; then
  out="$3"
  mkdir -p "$out"
else
  out="$(mktemp -d)"
  trap 'rm -rf "$out"' EXIT
fi

run() {  # run SEED PRECISION (xargs calls it in a child shell: the variables are exported)
  local dir="$out/${kind}_s$1_$2" extra=()
  [[ "$kind" == long ]] && extra=(--set train.epochs=10 --set synth.frames=400)
  rm -rf "$dir"
  "$liftkit" --threads 1 train --config smoke --out "$dir" --set "train.seed=$1" \
    --set "train.precision=$2" "${extra[@]}" > "$dir.log" 2>&1 || {
    echo "precision_seeds.sh: seed $1 $2 failed; see $dir.log" >&2
    return 1
  }
  echo "seed $1 $2: $(tail -n 1 "$dir/metrics.csv")" >&2
}
export -f run
export liftkit out kind
for ((s = 1; s <= seeds; s++)); do printf '%s fp32\n%s bf16\n' "$s" "$s"; done |
  xargs -P 2 -L 1 bash -c 'run "$0" "$1"'

/usr/bin/python3 - "$out" "$kind" "$seeds" <<'EOF'
import csv, statistics as st, sys
out, kind, seeds = sys.argv[1], sys.argv[2], int(sys.argv[3])
def rows(seed, precision):
    with open(f"{out}/{kind}_s{seed}_{precision}/metrics.csv", newline="") as f:
        return list(csv.DictReader(f))
pick = {
    "last epoch, val": lambda r: float(r[-1]["val_mpjpe_mm"]),
    "best epoch, val": lambda r: min(float(x["val_mpjpe_mm"]) for x in r),
    "last epoch, train": lambda r: float(r[-1]["train_mpjpe_mm"]),
}
print(f"{kind}: {seeds} seeds, fp32 and bf16 paired by seed (MPJPE, mm)")
print("| metric | fp32 mean (sd) | bf16 mean (sd) | bf16 - fp32: mean +- SE (sd of pairs) | bf16 lower |")
print("| --- | --- | --- | --- | --- |")
for name, f in pick.items():
    a = [f(rows(s, "fp32")) for s in range(1, seeds + 1)]
    b = [f(rows(s, "bf16")) for s in range(1, seeds + 1)]
    d = [y - x for x, y in zip(a, b)]
    sd = st.stdev(d) if len(d) > 1 else 0.0
    print(f"| {name} | {st.mean(a):.2f} ({st.stdev(a) if len(a) > 1 else 0:.2f}) | "
          f"{st.mean(b):.2f} ({st.stdev(b) if len(b) > 1 else 0:.2f}) | "
          f"{st.mean(d):+.2f} +- {sd / len(d) ** 0.5:.2f} ({sd:.2f}) | {sum(x < 0 for x in d)}/{len(d)} |")
EOF
