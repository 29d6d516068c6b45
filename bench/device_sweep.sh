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
# $OUT/runs.tar.xz.partNN (15 MiB pieces: a file back is at most 16 MiB). Done training stages travel
# inference-only; those whose dependents in the sweep are all done come back without their weights when these
# are over KEEP_PRUNED_MIB (bench/device_pack.py return-excludes; a note checkpoints/LEFT_ON_DEVICE.txt says so). Here, `cat` the pieces and untar into runs/device — the same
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
# what comes back (bench/device_pack.py return-excludes): done stages slimmed to inference-only; the weights of
# stages nothing left reads stay here when over KEEP_PRUNED_MIB (default 8: a conf/cpu.toml VAE comes back, a
# conf/gpu.toml one does not), any weights file over MAX_PT_MIB (default 30) stays (a missing piece would lose the
# whole tarball), and with NO_PARTIAL=1 unfinished training stages come back without weights; a note
# checkpoints/LEFT_ON_DEVICE.txt marks each
python3 bench/device_pack.py return-excludes "$RUNS" "${KEEP_PRUNED_MIB:-8}" "${MAX_PT_MIB:-30}" "${NO_PARTIAL:-0}" "$@" \
  > "$OUT/exclude.txt" || { echo "return-excludes failed: the logs and results come back, no weights" >&2; echo '*.pt' > "$OUT/exclude.txt"; }
tar cf - -C "$RUNS" --exclude-from="$OUT/exclude.txt" . | xz -T0 -3 | split -b 15M -d - "$OUT/runs.tar.xz.part"
du -ch "$OUT"/runs.tar.xz.part* | tail -1; echo "weights left on the GPU machine: $(find "$RUNS"/stages -name LEFT_ON_DEVICE.txt | wc -l) stages"
for f in "$RUNS"/stages/*/metrics.jsonl; do   # step rates in the call's output, whatever comes back
  echo "$(basename "$(dirname "$f")") $(tail -1 "$f" | cut -c1-300)"
done
