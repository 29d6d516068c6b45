#!/usr/bin/env bash
# Several sweep files at once on the GPU machine, into one stage store, each sweep in its own process (their
# to-run stages must not overlap; shared done stages are fine). Here, pack the data roots and the done stages
# the sweeps read (bench/device_sweep.sh --pack for the roots; the stages as runs.tar.xz.part00, a tar.xz of
# stages/NAME folders relative to runs/device) into $PACK_DIR, then on the device, from the repo root:
#   PACK_DIR=.devcarry/sweep2 OUT=$OUT LIMIT=480 WORKERS=6 bash bench/device_sweeps.sh sweeps/a.toml sweeps/b.toml
# carrying the wheels (.whl-slim) and $PACK_DIR ($SWEEP_ARGS: more arguments for each sweep, e.g. "--only ROW ..."). On a warm machine a second call resumes the store it left
# (runs/ is not carried, so it stays). What comes back in $OUT/results.tar.xz: every stage folder made on the
# device and the sweeps' record folders, without weights (checkpoints/LEFT_ON_DEVICE.txt marks them). Untar it
# into runs/device here and run `g2g report SWEEP --root runs/device`.
set -u
[ $# -ge 1 ] || { echo "device_sweeps.sh: name at least one sweep file" >&2; exit 2; }
PACK_DIR=${PACK_DIR:-.devcarry/sweep2}; OUT=${OUT:-/tmp/g2g-device-sweeps}; LIMIT=${LIMIT:-480}
WORKERS=${WORKERS:-6}; RUNS=runs/device
mkdir -p "$OUT" "$RUNS"
. bench/device_env.sh
export G2G_CACHE=/tmp/site/cache
[ -d data/g2g-default ] || tar xJf "$PACK_DIR"/roots.tar.xz || exit 1
if [ ! -f "$RUNS/.carried" ]; then
  cat "$PACK_DIR"/runs.tar.xz.part* | xz -dc | tar xf - -C "$RUNS" || exit 1
  # only the stages carried finished: one carried unfinished and finished here is made here (it comes back)
  (cd "$RUNS"/stages && for s in *; do [ -f "$s/done.json" ] && echo "$s"; done) > "$RUNS/.carried"
fi
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/gpu.txt"
for sweep in "$@"; do
  name=$(basename "$sweep" .toml)
  timeout -s INT "$LIMIT" python3 -m g2g sweep "$sweep" --out "$RUNS" --workers "$WORKERS" ${SWEEP_ARGS:-} > "$OUT/$name.log" 2>&1 &
done
wait
for sweep in "$@"; do name=$(basename "$sweep" .toml); echo "== $name"; tail -4 "$OUT/$name.log"; done
ls "$RUNS"/stages | grep -vxF -f "$RUNS/.carried" > "$OUT/made.txt"
while read -r s; do
  if ls "$RUNS/stages/$s"/checkpoints/*.pt >/dev/null 2>&1; then
    echo "weights left on the GPU machine (bench/device_sweeps.sh)" > "$RUNS/stages/$s/checkpoints/LEFT_ON_DEVICE.txt"
  fi
done < "$OUT/made.txt"
records=$(for sweep in "$@"; do name=$(basename "$sweep" .toml); [ -d "$RUNS/$name" ] && echo "$name"; done)
tar cf - -C "$RUNS" --exclude='*.pt' $(sed 's|^|stages/|' "$OUT/made.txt") $records | xz -T0 -3 > "$OUT/results.tar.xz"
du -h "$OUT/results.tar.xz"; echo "stages made: $(wc -l < "$OUT/made.txt"), done: $(cd "$RUNS/stages" && ls -d $(cat "$OUT/made.txt") 2>/dev/null | while read -r s; do [ -f "$s/done.json" ] && echo "$s"; done | wc -l)"
