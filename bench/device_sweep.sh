#!/usr/bin/env bash
# A sweep's training stages on the GPU machine (e.g. Table 6's twelve VAEs), resumable across device calls.
# Here, pack the data roots the sweep reads (their grasps, manifests and configs; the cost-descriptor caches are
# left out, they are remade where needed):
#   bash bench/device_sweep.sh --pack data/g2g-default [ROOT ...]   # -> $PACK_DIR/roots.tar.xz (default .devcarry/sweep)
# then on the device, from the repo root, carrying .whl-slim and $PACK_DIR:
#   OUT=/tmp/out LIMIT=500 bash bench/device_sweep.sh sweeps/table6.toml --preset conf/cpu.toml --workers 6 \
#       --set physics.max_depenetration_velocity=1000 --set physics.velocity_iterations=0   # data/g2g-default's judge
# It runs `g2g sweep ... --out runs/device` for at most LIMIT seconds (the stage store is atomic per stage;
# a training stage interrupted mid-way resumes from its last checkpoint), then writes the whole output root to
# $OUT/runs.tar.xz. Carry that file back as $PACK_DIR/runs.tar.xz to resume in the next call; here, untar it
# into a folder and merge its stages/ into the local store (`g2g report SWEEP --root FOLDER` reads it as is).
set -u
export PACK_DIR=${PACK_DIR:-.devcarry/sweep}
if [ "${1:-}" = "--pack" ]; then
  shift; [ $# -ge 1 ] || { echo "device_sweep.sh --pack: name at least one data root" >&2; exit 2; }
  mkdir -p "$PACK_DIR"
  for root in "$@"; do
    [ -f "$root/manifest.json" ] || { echo "device_sweep.sh --pack: $root: no manifest.json (not a data root)" >&2; exit 2; }
  done
  tar cf - --exclude='cache' "$@" | xz -T0 -6 > "$PACK_DIR/roots.tar.xz" || exit 1
  du -h "$PACK_DIR/roots.tar.xz"; exit 0
fi
[ $# -ge 1 ] || { echo "device_sweep.sh: name the sweep file, e.g. sweeps/table6.toml" >&2; exit 2; }
OUT=${OUT:-/tmp/g2g-device-sweep}; LIMIT=${LIMIT:-500}; RUNS=runs/device
mkdir -p "$OUT"
. bench/device_env.sh
tar xJf "$PACK_DIR"/roots.tar.xz || exit 1
if [ -f "$PACK_DIR"/runs.tar.xz ] && [ ! -d "$RUNS" ]; then
  mkdir -p "$RUNS" && tar xJf "$PACK_DIR"/runs.tar.xz -C "$RUNS" || exit 1
fi
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader 2>/dev/null | tee "$OUT/gpu.txt"
timeout -s INT "$LIMIT" python3 -m g2g sweep "$@" --out "$RUNS" 2>&1 | tail -60
echo "sweep exit ${PIPESTATUS[0]}"
tar cf - -C "$RUNS" . | xz -T0 -3 > "$OUT/runs.tar.xz"
du -h "$OUT/runs.tar.xz"
