#!/usr/bin/env bash
# The paper's Table III on this machine: the category split of Upright-Net's scheme (15 seen and
# 7 unseen categories, 40 training and 10 evaluation objects each), the shipped Upright-Net's
# training, and the evaluation of every method, on the split and on the shared objects outside
# the generator (random_urdfs 100-149 and the mug). Run from the repository root:
#   bash trainer/recipe/table3.sh [data|upright|completion|eval|objects|all]   (default: all)
# Environment:
#   UOP      the binary (default: the release build in $CARGO_TARGET_DIR or target/)
#   WORK     where data, runs and tables go (default: /tmp/uop-table3)
#   SHARED   the shared meshes (default: ../shared/meshes; the `objects` stage needs them)
#   EPOCHS, LR, POINTS, K, BATCH, SYNTH_VIEWS, SEED   Upright-Net's training knobs (defaults below)
#   COMPLETION_EPOCHS   the completion network's epochs (default 6)
#   METHODS  the methods evaluated (default: every one built)
#
# Upright-Net and the completion network train on the seen categories' training objects only,
# as in the paper; the
# evaluation objects of all 22 categories are never trained on. UOP-Net is the model shipped in
# the binary (trainer/model/README.md), trained on UOP-Sim's generated kinds, not on this split.
set -euo pipefail
cd "$(dirname "$0")/../.."

stage="${1:-all}"
target="${CARGO_TARGET_DIR:-target}"
UOP="${UOP:-$target/release/uop}"
WORK="${WORK:-/tmp/uop-table3}"
SHARED="${SHARED:-../shared/meshes}"
EPOCHS="${EPOCHS:-5}"
LR="${LR:-2e-3}"
COMPLETION_EPOCHS="${COMPLETION_EPOCHS:-6}"
POINTS="${POINTS:-256}"
K="${K:-16}"
BATCH="${BATCH:-16}"
SYNTH_VIEWS="${SYNTH_VIEWS:-1}"
SEED="${SEED:-15}"
METHODS="${METHODS:-chsa,bbf,rpf,chsa-completion,upright,uop}"
UNSEEN="basket,helicopter,lamp,pot,skateboard,sofa,tower"

if [ ! -x "$UOP" ]; then
  echo "table3: no uop binary at $UOP (build it with: cargo build --release -p uop, or set UOP)" >&2
  exit 1
fi

data() {
  rm -rf "$WORK/cats" "$WORK/train-meshes" "$WORK/eval-meshes" "$WORK/train" "$WORK/eval"
  mkdir -p "$WORK"
  "$UOP" synth --categories --out "$WORK/cats"
  # Training side: the seen categories' training objects; evaluation side: every category's
  # evaluation objects. Hard links keep the category folders, which name the categories.
  python3 - "$WORK" <<'PY'
import json, os, sys
work = sys.argv[1]
split = json.load(open(f"{work}/cats/split.json"))
counts = {"train": 0, "eval": 0}
for o in split["objects"]:
    side = "train" if o["split"] == "train" else "eval"
    if side == "train" and o["group"] != "seen":
        continue
    dst = f"{work}/{side}-meshes/{o['file']}"
    os.makedirs(os.path.dirname(dst), exist_ok=True)
    os.link(f"{work}/cats/{o['file']}", dst)
    counts[side] += 1
print(f"table3: {counts['train']} training and {counts['eval']} evaluation meshes")
PY
  "$UOP" farm local --meshes "$WORK/train-meshes" --out "$WORK/train" --seed "$SEED"
  "$UOP" farm local --meshes "$WORK/eval-meshes" --out "$WORK/eval" --seed "$SEED"
  "$UOP" dataset split "$WORK/train" --seed "$SEED"
}

revision() {
  rev="$(git rev-parse HEAD 2>/dev/null || echo unknown)"
  git diff --quiet HEAD 2>/dev/null || rev="$rev-dirty"
  echo "$rev"
}

upright() {
  "$UOP" train --arch upright-net --pca-frame --data "$WORK/train" --out "$WORK/upright" \
    --epochs "$EPOCHS" --lr "$LR" --points "$POINTS" --k "$K" --batch-size "$BATCH" \
    --micro-batch "$BATCH" --synth-views "$SYNTH_VIEWS" --seed "$SEED" --patience "$EPOCHS" \
    --source-revision "$(revision)"
}

completion() {
  "$UOP" train --arch completion --data "$WORK/train" --out "$WORK/completion" \
    --epochs "$COMPLETION_EPOCHS" --points "$POINTS" --batch-size "$BATCH" --micro-batch "$BATCH" \
    --synth-views "$SYNTH_VIEWS" --seed "$SEED" --patience "$COMPLETION_EPOCHS" \
    --source-revision "$(revision)"
  "$UOP" complete --data "$WORK/eval" --model "$WORK/completion/best.safetensors" --max-views 2
}

# The models under test: the run's own when they exist, else the ones shipped in the binary.
upright_model() {
  if [ -f "$WORK/upright/best.safetensors" ]; then
    echo "--upright-model $WORK/upright/best.safetensors"
  fi
  if [ -f "$WORK/completion/best.safetensors" ]; then
    echo "--completion-model $WORK/completion/best.safetensors"
  fi
}

evaluate() {
  # shellcheck disable=SC2046
  "$UOP" eval --data "$WORK/eval" --meshes "$WORK/eval-meshes" --methods "$METHODS" \
    $(upright_model) --views both --unseen-categories "$UNSEEN" --out "$WORK/eval-table3" \
    --seed "$SEED"
}

objects() {
  if [ ! -d "$SHARED/pybullet_data/random_urdfs" ]; then
    echo "table3: $SHARED not found; the objects stage needs the shared meshes" >&2
    exit 1
  fi
  rm -rf "$WORK/objects-meshes" "$WORK/objects"
  for n in $(seq 100 149); do
    mkdir -p "$WORK/objects-meshes/random_urdfs/$n"
    cp "$SHARED/pybullet_data/random_urdfs/$n/$n.obj" "$WORK/objects-meshes/random_urdfs/$n/"
  done
  mkdir -p "$WORK/objects-meshes/objects"
  cp "$SHARED/pybullet_data/objects/mug_col.obj" "$WORK/objects-meshes/objects/"
  "$UOP" farm local --meshes "$WORK/objects-meshes" --out "$WORK/objects" --seed "$SEED"
  # shellcheck disable=SC2046
  "$UOP" eval --data "$WORK/objects" --meshes "$WORK/objects-meshes" --methods "$METHODS" \
    $(upright_model) --views both --out "$WORK/eval-objects" --seed "$SEED"
}

case "$stage" in
  data) data ;;
  upright) upright ;;
  completion) completion ;;
  eval) evaluate ;;
  objects) objects ;;
  all) data; upright; completion; evaluate; objects ;;
  *) echo "usage: $0 [data|upright|completion|eval|objects|all]" >&2; exit 2 ;;
esac
