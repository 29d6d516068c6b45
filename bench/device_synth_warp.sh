#!/usr/bin/env bash
# Dataset synthesis with the GPU judge (physics.engine = mujoco_warp) on the GPU machine: bench/device_synth.sh's
# job, judged by MuJoCo Warp instead of CPU PhysX, so no SAPIEN travels (.whl-lite and bench/device_warp.sh's
# warp-lang parts instead). Pretrained weights set aside (bench/device_warp.sh header), two calls on one warm machine:
#   bash bench/device_synth_warp.sh prepare        carry .whl-lite .whl-warp/base .whl-warp/p1 .devcarry/synth .devcarry/g2gcache
#   LIMIT=540 JOBS=12 bash bench/device_synth_warp.sh [CONFIG [synth args]]   carry .whl-warp/p2 .devcarry/warpcache
# prepare installs the plain wheels, unpacks the random_urdfs meshes and both convex-part caches into ~/.cache/g2g,
# and runs CoACD for every object of CONFIG still missing one, 16 at once (so that no synthesis worker does;
# the caches come back as $OUT/coacd-cache.tar.xz). The second completes Warp's install, restores the kernel
# cache, runs `g2g data synth ... --set physics.engine=mujoco_warp` for LIMIT seconds into $ROOT (resumes:
# call it again on the same machine for the rate with kernels cached) and writes to $OUT: synth.log.gz
# (everything, Warp's module lines too), smi.csv (GPU use every 5 s), pairs.tsv (each new pair's times) and
# warpcache.tgz (~/.cache/warp).
set -u
OUT=${OUT:-/tmp/g2g-synth-warp}; ROOT=${ROOT:-/tmp/g2g-tables}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 OMP_NUM_THREADS=1
if [ "${1:-}" = "prepare" ]; then
  shift; CONFIG=${1:-conf/tables_data.toml}
  WHEELS=.whl-lite bash bench/device_warp.sh || exit 1   # plain wheels, g2gcache -> ~/.cache/g2g, warp parts saved
  tar xJf .devcarry/synth/inputs.tar.xz -C /tmp/site || exit 1   # stand-in pybullet_data + a CoACD cache
  mkdir -p ~/.cache/g2g/objects && cp -rn /tmp/site/cache/objects/. ~/.cache/g2g/objects/
  export PYTHONPATH=/tmp/site:$PWD
  timeout -k 20 -s INT "${LIMIT:-330}" python3 - "$CONFIG" <<'PY' 2>&1 | tee "$OUT/prepare.log"
import sys, time, tomllib
from concurrent.futures import ProcessPoolExecutor
from g2g.objects import load_object_set, object_set_from_table
def objset():
    return load_object_set(object_set_from_table(tomllib.load(open(sys.argv[1], "rb"))["objects"], "objects"))
def decompose(i):
    t = time.perf_counter()
    try:
        o = objset().get(i)
        return i, (None if o.is_convex else len(o.decomposition().parts)), time.perf_counter() - t, ""
    except Exception as e:  # noqa: BLE001 - reported, the others go on
        return i, None, time.perf_counter() - t, f"{type(e).__name__}: {str(e)[:150]}"
s = objset(); todo = [i for i in s.ids()]
t0 = time.perf_counter()
with ProcessPoolExecutor(16) as pool:
    res = list(pool.map(decompose, todo))
for i, parts, sec, err in res:
    if err or sec > 1: print(i, parts, f"{sec:.1f}s", err)
print(f"{len(res)} objects in {time.perf_counter() - t0:.0f} s; failed: {[r[0] for r in res if r[3]]}")
PY
  tar cJf "$OUT/coacd-cache.tar.xz" -C ~/.cache g2g/objects; du -h "$OUT/coacd-cache.tar.xz"; exit 0
fi
CONFIG=${1:-conf/tables_data.toml}; shift $(( $# > 0 ? 1 : 0 ))
bash bench/device_warp.sh || exit 1   # joins and installs warp-lang, restores ~/.cache/warp
export PYTHONPATH=/tmp/site:$PWD
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader; nproc
nvidia-smi --query-gpu=timestamp,utilization.gpu,memory.used --format=csv -l 5 > "$OUT/smi.csv" & smi=$!
mkdir -p "$ROOT"; touch "$OUT/.start"; before=$(find "$ROOT" -name '*.npz' | wc -l); t0=$(date +%s)
timeout -k 30 -s INT "${LIMIT:-540}" python3 -m g2g data synth --config "$CONFIG" --out "$ROOT" \
  --set physics.engine=mujoco_warp --set data.jobs="${JOBS:-12}" "$@" 2>&1 | tr '\r' '\n' | gzip > "$OUT/synth.log.gz"
echo "synth wall: $(( $(date +%s) - t0 )) s; pairs before: $before"; kill $smi
zcat "$OUT/synth.log.gz" | grep -v "^Module \|^synth: \|^$" | tail -20
zcat "$OUT/synth.log.gz" | awk '/^Module .* took .*\(compiled\)/ {n++; s += $(NF-2)} /\(cached\)/ {c++}
  END {printf "warp modules compiled: %d (%.0f s summed), loaded from cache: %d\n", n, s / 1000, c}'
python3 - "$ROOT" "$OUT" <<'PY'
import sys
from pathlib import Path
from g2g.data.storage import load_grasps
root, out = Path(sys.argv[1]), Path(sys.argv[2]); start = (out / ".start").stat().st_mtime
rows = [load_grasps(f) for f in sorted(root.rglob("*.npz")) if f.stat().st_mtime > start]
with open(out / "pairs.tsv", "w") as f:
    print("hand\tobject\tgrasps\tvalid\ttime_s\toptimise_s\tphysics_s\trounds", file=f)
    for r in rows:
        m = r.meta
        print(f"{r.hand}\t{r.object_id}\t{len(r.g)}\t{int(r.success.sum())}\t{m['time_s']:.1f}\t{m['optimise_s']:.1f}"
              f"\t{m['physics_s']:.1f}\t{m['rounds_run']}", file=f)
n = len(rows); tot = lambda k: sum(r.meta[k] for r in rows)
print(f"new pairs: {n}, in the root: {len(list(root.rglob('*.npz')))}; valid {sum(int(r.success.sum()) for r in rows)} of "
      f"{sum(len(r.g) for r in rows)}; pairs at >= 128 valid: {sum(int(r.success.sum()) >= 128 for r in rows)}")
if n: print(f"per pair (worker seconds): time {tot('time_s') / n:.1f}, optimise {tot('optimise_s') / n:.1f}, physics {tot('physics_s') / n:.1f}")
PY
awk -F', ' 'NR > 1 {u += $2; n++; if ($3 + 0 > m) m = $3 + 0} END {printf "GPU utilisation mean %.0f %% over %d samples, memory max %d MiB\n", u / n, n, m}' "$OUT/smi.csv"
tar czf "$OUT/warpcache.tgz" -C ~/.cache warp; du -h "$OUT/warpcache.tgz"
