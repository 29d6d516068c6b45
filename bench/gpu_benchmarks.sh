#!/usr/bin/env bash
# Issue 13's GPU figures in one go (P1 inference, P4 training step, cost matrices, 6-D IoU), JSON into $OUT.
# Run on a GPU machine from the repo root, with the wheels g2g needs beyond torch in .whl/ (docs/PERFORMANCE.md):
#   OUT=/tmp/out bash bench/gpu_benchmarks.sh [NAME ...]      # all (~13 min), or only these benchmarks
# A device call is at most 10 minutes: run it as calls of a few names each, e.g.
# `train_step train_step_compiled inference_shared` and `inference_uvit inference_cached iou6 costs`.
set -u
WHEELS=${WHEELS:-.whl}
if ls "$WHEELS"/*.whl >/dev/null 2>&1; then
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site "$WHEELS"/*.whl || exit 1
  export PYTHONPATH=/tmp/site:$PWD
fi
export PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/g2g-gpu-bench}; mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
WANT=" ${*:-inference_uvit inference_cached inference_shared train_step train_step_compiled train_step_compiled_uvit iou6 costs inference_compiled} "
b() { local name=$1 limit=$2; shift 2; [[ $WANT == *" $name "* ]] || return 0; echo "== $name"; timeout "$limit" python3 -m g2g bench --out "$OUT/$name.json" "$@" || echo "!! $name exited $?"; }
# limits from the 2026-12-15 H100 runs (docs/PERFORMANCE.md): the paper's U-ViT takes ~150 s for all six
# shapes, the cached one ~60 s; the paper's U-ViT at batch 512 fits in 80 GB only with activation checkpointing
b inference_uvit 240 inference -- --batches 1 64 512 --steps 100 10 --repeats 1 --backbones uvit
b inference_cached 120 inference -- --batches 1 64 512 --steps 100 10 --repeats 1 --backbones uvit_cached
b inference_shared 120 inference -- --batches 1 64 512 --steps 100 10 --repeats 1 --backbones uvit_shared
b train_step 200 train_step -- --batch 512 --objects 2 --repeats 3 --backbones uvit uvit_cached uvit_shared --checkpoint 0 1
b train_step_compiled 200 train_step -- --batch 512 --objects 2 --repeats 3 --backbones uvit_shared --compile
b train_step_compiled_uvit 200 train_step -- --batch 512 --objects 2 --repeats 3 --backbones uvit --checkpoint 1 --compile
b iou6 45 iou6 -- --device cuda --root data/g2g-default --objects box_000 cylinder_000 sphere_000 torus_000 bottle_000 cone_000 --pairs 6
b costs 120 costs -- --device cuda --batch 256 --reps 5
b inference_compiled 200 inference -- --batches 512 --steps 100 --repeats 1 --backbones uvit_cached uvit_shared --compile
