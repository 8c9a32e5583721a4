#!/usr/bin/env bash
# The CPU recipe of the shipped UOP-Net (trainer/model/): data, training and evaluation on a
# 2-core, 24 GB machine. Run from the repository root:
#   bash trainer/recipe/cpu.sh [data|train|eval|all]      (default: all)
# Environment:
#   UOP      the binary (default: the dev build cargo leaves in $CARGO_TARGET_DIR or target/)
#   WORK     where data, runs and tables go (default: /tmp/uop-recipe)
#   SHARED   the shared meshes (default: ../shared/meshes; without it, generated meshes only)
#   EPOCHS, POINTS, K, BATCH, SYNTH_VIEWS, SEED   training knobs (defaults below)
#   CALIBRATION_VIEWS   validation views per object `uop calibrate` tries (default 2)
#
# Objects the model never sees, from categories it never sees:
# - generated meshes of three whole shape kinds (HELDOUT_KINDS) go to the test set only;
# - random_urdfs 100-149 and the mug go to the test set, 000-099 and the other shared objects
#   to training.
# The training set is split 8:2 into train and validation by `uop dataset split`; after training,
# `uop calibrate` chooses the inference setting on the validation part: the stable-point
# threshold, the point count, the fallback and the resting step (planes rested on the cloud's
# hull).
set -euo pipefail
cd "$(dirname "$0")/../.."

stage="${1:-all}"
target="${CARGO_TARGET_DIR:-target}"
UOP="${UOP:-$target/debug/uop}"
WORK="${WORK:-/tmp/uop-recipe}"
SHARED="${SHARED:-../shared/meshes}"
SYNTH_COUNT="${SYNTH_COUNT:-1200}"
HELDOUT_KINDS="${HELDOUT_KINDS:-bottle,chair,torus}"
EPOCHS="${EPOCHS:-7}"
POINTS="${POINTS:-256}"
K="${K:-16}"
BATCH="${BATCH:-16}"
SYNTH_VIEWS="${SYNTH_VIEWS:-1}"
SEED="${SEED:-15}"
CALIBRATION_VIEWS="${CALIBRATION_VIEWS:-2}"

if [ ! -x "$UOP" ]; then
  echo "recipe: no uop binary at $UOP (build it with: cargo build --workspace, or set UOP)" >&2
  exit 1
fi

data() {
  rm -rf "$WORK/meshes-train" "$WORK/meshes-test" "$WORK/synth-all"
  mkdir -p "$WORK/meshes-train/synth" "$WORK/meshes-test/synth"
  "$UOP" synth --out "$WORK/synth-all" --count "$SYNTH_COUNT" --seed "$SEED"
  # Each side gets its meshes and a synth.json listing only them, so `uop eval` still knows
  # every generated mesh's kind.
  python3 - "$WORK" "$HELDOUT_KINDS" <<'EOF'
import json, shutil, sys
work, heldout = sys.argv[1], set(sys.argv[2].split(","))
manifest = json.load(open(f"{work}/synth-all/synth.json"))
for side, keep in (("train", lambda k: k not in heldout), ("test", lambda k: k in heldout)):
    objects = [o for o in manifest["objects"] if keep(o["kind"])]
    for o in objects:
        shutil.copy(f"{work}/synth-all/{o['file']}", f"{work}/meshes-{side}/synth/{o['file']}")
    json.dump(dict(manifest, objects=objects, count=len(objects)),
              open(f"{work}/meshes-{side}/synth/synth.json", "w"), indent=1)
    print(f"recipe: {len(objects)} generated meshes for {side}")
EOF
  if [ -d "$SHARED/pybullet_data/random_urdfs" ]; then
    for d in "$SHARED"/pybullet_data/random_urdfs/[0-9][0-9][0-9]; do
      n=$(basename "$d")
      [ "$n" = 168 ] && continue # NaN vertices only: a bad-input example, not an object
      side=train
      [ "$((10#$n))" -ge 100 ] && side=test
      mkdir -p "$WORK/meshes-$side/random_urdfs/$n"
      cp "$d/$n.obj" "$WORK/meshes-$side/random_urdfs/$n/"
    done
    mkdir -p "$WORK/meshes-train/objects" "$WORK/meshes-test/objects"
    cp "$SHARED/pybullet_data/objects/mug_col.obj" "$WORK/meshes-test/objects/"
    for f in "$SHARED"/pybullet_data/{jenga,lego,domino}/*.obj; do
      cp "$f" "$WORK/meshes-train/objects/"
    done
  else
    echo "recipe: $SHARED not found; generated meshes only" >&2
  fi
  for side in train test; do
    rm -rf "$WORK/$side"
    "$UOP" farm local --meshes "$WORK/meshes-$side" --out "$WORK/$side" --seed "$SEED"
  done
  "$UOP" dataset split "$WORK/train" --seed "$SEED"
}

train() {
  rev="$(git rev-parse HEAD 2>/dev/null || echo unknown)"
  git diff --quiet HEAD 2>/dev/null || rev="$rev-dirty"
  "$UOP" train --data "$WORK/train" --out "$WORK/model" --epochs "$EPOCHS" --points "$POINTS" \
    --k "$K" --batch-size "$BATCH" --micro-batch "$BATCH" --synth-views "$SYNTH_VIEWS" \
    --seed "$SEED" --patience "$EPOCHS" --source-revision "$rev"
  # The inference setting is chosen on the validation split, never on the test objects.
  # Resampling to more points than training saw is tried too (the neighbourhoods are local).
  "$UOP" calibrate --model "$WORK/model/best.safetensors" --data "$WORK/train" \
    --points "$POINTS,$((2 * POINTS)),$((4 * POINTS))" --max-views "$CALIBRATION_VIEWS" \
    | tee "$WORK/model/calibration.txt"
}

evaluate() {
  "$UOP" eval --data "$WORK/test" --meshes "$WORK/meshes-test" --model "$WORK/model/best.safetensors" \
    --methods chsa,bbf,rpf,uop --views both --unseen-categories "$HELDOUT_KINDS" \
    --out "$WORK/eval" --seed "$SEED"
}

case "$stage" in
  data) data ;;
  train) train ;;
  eval) evaluate ;;
  all) data; train; evaluate ;;
  *) echo "usage: $0 [data|train|eval|all]" >&2; exit 2 ;;
esac
