#!/usr/bin/env bash
# The GPU judge on the GPU machine: carry MuJoCo Warp there (the warp-lang wheel is 150 MB, a call carries 64 MiB
# with the 22 MB working tree), then time it (bench/bench_warp.py). Make the carry here once per session:
#   bash bench/device_wheels.sh            # .whl-slim (21 MB): g2g's own dependencies (bench/device_env.sh)
#   bash bench/device_wheels.sh --warp     # .whl-warp/base (14 MB) and .whl-warp/p1 .. p4 (35-37 MB each)
# then, on one warm machine (its /tmp and kernel cache live until it is given back; 30 minutes at most), from
# the repo root, one call per carry (any order):
#   bash bench/device_warp.sh          carry .whl-slim .whl-warp/base | .whl-warp/p1 | p2 | p3 | p4
# Each call copies what it carries of .whl-warp into /tmp/warpparts (outside the working tree, so it stays for
# the next call); the call that completes the set joins the parts, checks the wheel's sha256 against the
# MANIFEST and pip installs every wheel into /tmp/site ($WARP_PARTS, $WARP_SITE to change them). Once installed,
# the arguments run bench/bench_warp.py:
#   bash bench/device_warp.sh warm --hands allegro human shadow     # compile MuJoCo Warp's kernels (~/.cache/warp)
#   bash bench/device_warp.sh time --hands allegro --out $OUT/warp-allegro.json
# (stopped after LIMIT seconds, default 570; the time mode warms each (hand, object) itself, so warm is optional)
set -u
PARTS=${WARP_PARTS:-/tmp/warpparts}; SITE=${WARP_SITE:-/tmp/site}   # both outside the working tree
mkdir -p "$PARTS" "$SITE"
for d in .whl-warp/base .whl-warp/p*; do [ -d "$d" ] && cp -n "$d"/* "$PARTS"/; done
if [ -d .whl-slim ] && [ ! -d /tmp/site/sapien ]; then . bench/device_env.sh || exit 1; fi
export PYTHONPATH=$SITE:$PWD PYTHONUNBUFFERED=1
if [ ! -f "$SITE/.warp-installed" ]; then
  if [ ! -f "$PARTS/MANIFEST" ]; then echo "device_warp.sh: no MANIFEST yet: carry .whl-warp/base"; exit 0; fi
  . "$PARTS/MANIFEST"   # wheel=, sha256=, parts=
  have=$(ls "$PARTS"/"$wheel".part* 2>/dev/null | wc -l)
  if [ "$have" -lt "$parts" ]; then echo "device_warp.sh: $have of $parts parts of $wheel in $PARTS"; exit 0; fi
  cat "$PARTS"/"$wheel".part* > "$PARTS/$wheel"
  echo "$sha256  $PARTS/$wheel" | sha256sum -c - || { rm -f "$PARTS/$wheel"; echo "device_warp.sh: bad sha256" >&2; exit 1; }
  rm -f "$PARTS"/"$wheel".part*
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target "$SITE" "$PARTS"/*.whl \
    || exit 1
  touch "$SITE/.warp-installed"
  python3 -c 'import warp, mujoco, mujoco_warp; print("installed: warp", warp.__version__, "mujoco", mujoco.__version__)'
fi
[ $# -gt 0 ] || exit 0
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader; nproc
timeout -s INT "${LIMIT:-570}" python3 bench/bench_warp.py "$@" 2>&1 | grep -v "^Module "   # warp's per-module lines
