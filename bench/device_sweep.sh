#!/usr/bin/env bash
# A sweep on the GPU machine (training on its GPU, the physics evaluation across its 16 cores), resumable
# across device calls. Here, pack the data roots the sweep reads (bench/device_pack.py: grasp files slimmed to
# what sweeps read, no descriptor caches; 11 MiB for data/g2g-tables' 768 pairs):
#   bash bench/device_sweep.sh --pack data/g2g-tables [ROOT ...]   # -> $PACK_DIR/roots.tar.xz (default .devcarry/sweep)
# then on the device, from the repo root, carrying the wheels ($WHEELS, default .whl-slim), $PACK_DIR and, for
# object sets with random_urdfs meshes, .devcarry/synth (bench/device_synth.sh --pack):
#   OUT=/tmp/out LIMIT=500 bash bench/device_sweep.sh sweeps/table1.toml --preset conf/cpu.toml --workers 12 --set ...
# It runs `g2g sweep ... --out runs/device` for at most LIMIT seconds (the stage store is atomic per stage;
# a training stage interrupted mid-way resumes from its last checkpoint), then returns the output root as
# $OUT/runs.tar.xz.partNN (15 MiB pieces: a file back is at most 16 MiB). Training stages whose dependents in
# the sweep are all done travel back without their weights (bench/device_pack.py prunable; a note
# checkpoints/LEFT_ON_DEVICE.txt says so). Here, `cat` the pieces and untar into runs/device — the same
# relative root, so the stage store's recorded paths hold — and `g2g report SWEEP --root runs/device`.
# To resume in the next call, carry the pieces back in $PACK_DIR (the 64 MiB limit in decides whether they fit).
set -u
export PACK_DIR=${PACK_DIR:-.devcarry/sweep}
if [ "${1:-}" = "--pack" ]; then
  shift; [ $# -ge 1 ] || { echo "device_sweep.sh --pack: name at least one data root" >&2; exit 2; }
  mkdir -p "$PACK_DIR"
  for root in "$@"; do
    [ -f "$root/manifest.json" ] || { echo "device_sweep.sh --pack: $root: no manifest.json (not a data root)" >&2; exit 2; }
  done
  python3 "$(dirname "$0")/device_pack.py" roots "$PACK_DIR/roots.tar.xz" "$@" || exit 1
  exit 0
fi
[ $# -ge 1 ] || { echo "device_sweep.sh: name the sweep file, e.g. sweeps/table6.toml" >&2; exit 2; }
OUT=${OUT:-/tmp/g2g-device-sweep}; LIMIT=${LIMIT:-500}; RUNS=runs/device
mkdir -p "$OUT"
. bench/device_env.sh
if [ -f .devcarry/synth/inputs.tar.xz ] && [ ! -d /tmp/site/pybullet_data ]; then
  tar xJf .devcarry/synth/inputs.tar.xz -C /tmp/site || exit 1   # random_urdfs meshes + CoACD parts
fi
export G2G_CACHE=/tmp/site/cache
tar xJf "$PACK_DIR"/roots.tar.xz || exit 1
if ls "$PACK_DIR"/runs.tar.xz.part* >/dev/null 2>&1 && [ ! -d "$RUNS" ]; then
  mkdir -p "$RUNS" && cat "$PACK_DIR"/runs.tar.xz.part* | tar xJf - -C "$RUNS" || exit 1
fi
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader 2>/dev/null | tee "$OUT/gpu.txt"
nproc; lscpu | grep "Model name"
timeout -s INT "$LIMIT" python3 -m g2g sweep "$@" --out "$RUNS" 2>&1 | tail -60
echo "sweep exit ${PIPESTATUS[0]}"
python3 bench/device_pack.py prunable "$RUNS" "$@" > "$OUT/pruned.txt"
while read -r ck; do
  echo "weights left on the GPU machine (its dependents were all done there)" > "$ck/LEFT_ON_DEVICE.txt"
done < "$OUT/pruned.txt"
python3 bench/device_pack.py inference-only "$RUNS" "$@" > "$OUT/slimmed.txt"   # done stages the next call reads
sed "s|^$RUNS/||; s|\$|/*.pt|" "$OUT/pruned.txt" > "$OUT/exclude.txt"
if [ "${NO_PARTIAL:-0}" = 1 ]; then   # unfinished training stages come back without weights (too big to return)
  for d in "$RUNS"/stages/*/checkpoints; do
    [ -f "$(dirname "$d")/done.json" ] || echo "${d#$RUNS/}/*.pt" >> "$OUT/exclude.txt"
  done
fi
# a weights file over MAX_PT_MIB (default 30) would push the pieces past what comes back (and a missing piece loses
# the whole tarball), so it stays on the device with a note: e.g. a mid-size bridge whose translations did not finish
find "$RUNS"/stages -name '*.pt' -size +"${MAX_PT_MIB:-30}"M | while read -r pt; do
  echo "${pt#$RUNS/}" >> "$OUT/exclude.txt"
  echo "weights over ${MAX_PT_MIB:-30} MiB left on the GPU machine (MAX_PT_MIB)" > "$(dirname "$pt")/LEFT_ON_DEVICE.txt"
done
tar cf - -C "$RUNS" --exclude-from="$OUT/exclude.txt" . | xz -T0 -3 | split -b 15M -d - "$OUT/runs.tar.xz.part"
du -ch "$OUT"/runs.tar.xz.part* | tail -1; echo "pruned weights of $(wc -l < "$OUT/pruned.txt") stages, slimmed $(wc -l < "$OUT/slimmed.txt")"
for f in "$RUNS"/stages/*/metrics.jsonl; do   # step rates in the call's output, whatever comes back
  echo "$(basename "$(dirname "$f")") $(tail -1 "$f" | cut -c1-300)"
done
