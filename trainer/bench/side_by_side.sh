#!/usr/bin/env bash
# UOP-Net on the CPU beside PyTorch, in one run on one machine, and the shipped model's CPU time
# per view in `uop predict`: the figures the README states. Optional and never run in CI
# (PyTorch CPU is a ~5 GB install). From the repository root:
#
#   PYTHON=/path/to/venv/bin/python bash trainer/bench/side_by_side.sh [shard.mcap]
#
# PYTHON is an interpreter with torch (default: python3); UOP is the binary (default:
# target/release/uop, built with `cargo build --release -p uop`). The shapes are the issue's:
# training steps at batch 8 x 2048 points, k 40, inference of one 2048-point cloud, 2 threads
# each. Each side runs twice, alternated, and the ratio is taken from each side's best run (the
# machine is shared and noisy; the best is the least disturbed). With a shard, `uop predict
# --json` runs over all its partial views three times and the least CPU time (user + system,
# `/usr/bin/time`) per view is printed.
set -euo pipefail
cd "$(dirname "$0")/../.."
python="${PYTHON:-python3}"
uop="${UOP:-target/release/uop}"
threads="${THREADS:-2}"
shape=(--batch-size 8 --points 2048 --k 40 --steps 2)

mean_of() { sed -n "/$1/s/.*mean \([0-9.]*\) \(s\|ms\).*/\1/p" | head -1; }

best() { printf '%s\n' "$@" | sort -g | head -1; }

torch_train=() torch_infer=() uop_train=() uop_infer=()
for round in 1 2; do
  out=$("$python" trainer/bench/torch_reference.py "${shape[@]}" --calls 5 --threads "$threads")
  echo "$out"
  torch_train+=("$(echo "$out" | mean_of "torch train step")")
  torch_infer+=("$(echo "$out" | mean_of "torch inference")")
  out=$(RAYON_NUM_THREADS="$threads" "$uop" bench train "${shape[@]}")
  echo "$out"
  uop_train+=("$(echo "$out" | mean_of "train step")")
  out=$(RAYON_NUM_THREADS="$threads" "$uop" bench infer --points 2048 --k 40 --calls 5)
  echo "$out"
  uop_infer+=("$(echo "$out" | sed -n 's/.*network alone: mean \([0-9.]*\) ms.*/\1/p')")
done

tt=$(best "${torch_train[@]}") ut=$(best "${uop_train[@]}")
ti=$(best "${torch_infer[@]}") ui=$(best "${uop_infer[@]}")
echo "== best of two"
echo "train step: torch $tt s, uop $ut s, ratio $(python3 -c "print(f'{$tt/$ut:.2f}')")x"
echo "inference, network: torch $ti ms, uop $ui ms, ratio $(python3 -c "print(f'{$ti/$ui:.2f}')")x"

if [[ $# -ge 1 ]]; then
  views=$("$uop" predict --cloud "$1" --json | wc -l)
  runs=()
  for _ in 1 2 3; do
    t=$({ /usr/bin/time -f "%U %S" "$uop" predict --cloud "$1" --json >/dev/null; } 2>&1 | tail -1)
    runs+=("$(python3 -c "u, s = '$t'.split(); print(f'{(float(u) + float(s)) * 1000 / $views:.1f}')")")
  done
  echo "uop predict, shipped model, $views views of $1: CPU per view ${runs[*]} ms (least $(best "${runs[@]}") ms)"
fi
