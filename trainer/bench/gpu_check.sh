#!/usr/bin/env bash
# The CUDA check for the next session with a GPU (CI has none). Run from the repository root:
#   bash trainer/bench/gpu_check.sh
# It builds `uop` with `--features cuda` (burn's CUDA backend with fusion and autotune; the
# driver is loaded at run time, no nvcc), runs the CUDA-vs-CPU tests, times training steps and
# a short training, and prints the figures to report. It must print, in this order:
#   1. `test result: ok. 2 passed` for trainer/tests/cuda.rs (kNN on the device picks the same
#      neighbours as the CPU; forward, a weight gradient and inference agree with the CPU to
#      1e-3 / 1e-2 / 1e-3 relative);
#   2. `train step, Cuda, batch 32 (micro-batches of 32) x 2048 points, k 40 ... mean X s`
#      and the same line for batch 8: X is the CUDA step time to report (the first step
#      includes autotuning and kernel compilation and is reported separately);
#   3. `train step, Cpu, batch 8 ...` on the same machine, for the ratio;
#   4. the final lines of a 3-epoch `uop train --device cuda` on a small labelled dataset
#      (`best val loss ... model .../best.safetensors`), then `uop predict` on one of its
#      views with the CUDA-trained checkpoint on the CPU (a ranked plane table).
# Any failing step stops the script with a non-zero exit status.
set -euo pipefail
cd "$(dirname "$0")/../.."

work="${GPU_CHECK_DIR:-/tmp/uop-gpu-check}"
mkdir -p "$work"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true

echo "== 1. CUDA against CPU"
cargo test --release -p uop-trainer --features cuda --test cuda -- --test-threads 1

echo "== 2-3. training step times"
cargo build --release -p uop --features cuda
uop=target/release/uop
if [ -n "${CARGO_TARGET_DIR:-}" ]; then uop="$CARGO_TARGET_DIR/release/uop"; fi
"$uop" bench train --device cuda --batch-size 32 --micro-batch 32 --steps 5
"$uop" bench train --device cuda --batch-size 8 --micro-batch 8 --steps 5
"$uop" bench train --device cpu --batch-size 8 --steps 2

echo "== 4. a short CUDA training, then CPU prediction from its checkpoint"
rm -rf "$work/data" "$work/model"
"$uop" farm local --synth 24 --out "$work/data"
"$uop" train --data "$work/data" --out "$work/model" --device cuda --epochs 3 \
  --micro-batch 32
shard=$(ls "$work"/data/shards/*.mcap 2>/dev/null | head -1 || true)
if [ -z "$shard" ]; then shard=$(find "$work/data" -name '*.mcap' | head -1); fi
"$uop" predict --model "$work/model/best.safetensors" --cloud "$shard" --view 0 | head -40
