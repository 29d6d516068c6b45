#!/usr/bin/env bash
# The GPU judge on the GPU machine: carry MuJoCo Warp there (warp-lang is 150 MB as a wheel, 81 MB as bench/
# device_wheels.sh packs it; a call carries 64 MiB with the working tree), then time it (bench/bench_warp.py).
# Make the carry here once per session:
#   bash bench/device_wheels.sh && bash bench/device_wheels.sh --lite   # .whl-lite (9 MB): g2g's plain wheels
#   bash bench/device_wheels.sh --warp     # .whl-warp/base (14 MB), .whl-warp/p1 (33 MB), .whl-warp/p2 (48 MB)
# The working tree travels too, 23 MB of it the pretrained weights: set them aside for the two calls
# (mkdir -p /tmp/pt && mv g2g/pretrained/*.pt /tmp/pt/; afterwards mv /tmp/pt/*.pt g2g/pretrained/), so that
# the tree is 4 MB. Then, on one warm machine (its /tmp and kernel cache live until it is given back), from the
# repo root, one call per carry:
#   WHEELS=.whl-lite bash bench/device_warp.sh   carry .whl-lite .whl-warp/base .whl-warp/p1
#   bash bench/device_warp.sh stored --hands allegro --out $OUT/warp-stored.json    carry .whl-warp/p2 .devcarry/sweep .devcarry/g2gcache .devcarry/warpcache
# (2026-12-25, H100: the second call ran `warm --data data/g2g-default --split test --jobs 14` instead, compiling all
# 36 (hand, test object) scenes in 363 s, and brought the cache back; later calls carry .devcarry/sweep alone. Make
# .devcarry/g2gcache/g2gcache.tar.xz with `tar cJf ... -C ~/.cache g2g/objects g2g/physics_urdf`.)
# Each call copies what it carries of .whl-warp into /tmp/warpparts (outside the working tree, so it stays for
# the next call); the call that completes the set joins the parts, checks the sha256 against the MANIFEST,
# installs (the small wheels with pip, warp-lang by unpacking) into /tmp/site ($WARP_PARTS, $WARP_SITE to change
# them). .devcarry/warpcache/warpcache.tgz, if carried, is a kernel cache (~/.cache/warp, sm_90: H100 and H200)
# brought back by an earlier call (`tar czf $OUT/warpcache.tgz -C ~/.cache warp`): the first use of a scene
# compiles MuJoCo Warp's kernels for minutes (2026-12-24: over 400 s for the first three test objects on an H200).
# Once installed, the arguments run bench/bench_warp.py:
#   bash bench/device_warp.sh warm --hands allegro human shadow     # compile MuJoCo Warp's kernels (~/.cache/warp)
#   bash bench/device_warp.sh warm --data data/g2g-default --split test --jobs 14   # every test object, 14 at once
#   bash bench/device_warp.sh time --hands allegro --out $OUT/warp-allegro.json
#   bash bench/device_warp.sh profile --hands allegro --objects box_000 --worlds 16384 --variants base determinism=all
# (2026-12-25 04:20Z, H200: the kernels of determinism "contacts", the default since, came back in .devcarry/warpcache,
# now 9.7 MB; with it the first call's carry passed 64 MiB, hence the split above)
# (stopped after LIMIT seconds, default 570; the time mode warms each (hand, object) itself, so warm is optional)
set -u
PARTS=${WARP_PARTS:-/tmp/warpparts}; SITE=${WARP_SITE:-/tmp/site}   # both outside the working tree
mkdir -p "$PARTS" "$SITE"
for d in .whl-warp/base .whl-warp/p*; do [ -d "$d" ] && cp -n "$d"/* "$PARTS"/; done
WHEELS=${WHEELS:-.whl-slim}
if [ -d "$WHEELS" ]; then . bench/device_env.sh || exit 1; fi
[ -f .devcarry/sweep/roots.tar.xz ] && [ ! -d data/g2g-default ] && tar xJf .devcarry/sweep/roots.tar.xz
if [ -f .devcarry/warpcache/warpcache.tgz ] && [ ! -f "$HOME/.cache/.g2g-warpcache" ]; then
  mkdir -p "$HOME/.cache" && tar xzf .devcarry/warpcache/warpcache.tgz -C "$HOME/.cache" && touch "$HOME/.cache/.g2g-warpcache"
fi
# .devcarry/g2gcache/g2gcache.tar.xz, if carried: g2g's convex decompositions and physics URDFs (~/.cache/g2g/objects,
# physics_urdf; keyed by content, so they hit there), so that no process runs CoACD on the GPU machine
if [ -f .devcarry/g2gcache/g2gcache.tar.xz ] && [ ! -f "$HOME/.cache/.g2g-objcache" ]; then
  mkdir -p "$HOME/.cache" && tar xJf .devcarry/g2gcache/g2gcache.tar.xz -C "$HOME/.cache" && touch "$HOME/.cache/.g2g-objcache"
fi
export PYTHONPATH=$SITE:$PWD PYTHONUNBUFFERED=1
if [ ! -f "$SITE/.warp-installed" ]; then
  if [ ! -f "$PARTS/MANIFEST" ]; then echo "device_warp.sh: no MANIFEST yet: carry .whl-warp/base"; exit 0; fi
  . "$PARTS/MANIFEST"   # tarball=, sha256=, parts=
  have=$(ls "$PARTS"/"$tarball".part* 2>/dev/null | wc -l)
  if [ "$have" -lt "$parts" ]; then echo "device_warp.sh: $have of $parts parts of $tarball in $PARTS"; exit 0; fi
  cat "$PARTS"/"$tarball".part* > "$PARTS/$tarball"
  echo "$sha256  $PARTS/$tarball" | sha256sum -c - || { rm -f "$PARTS/$tarball"; echo "device_warp.sh: bad sha256" >&2; exit 1; }
  rm -f "$PARTS"/"$tarball".part*
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target "$SITE" "$PARTS"/*.whl \
    || exit 1
  tar xJf "$PARTS/$tarball" -C "$SITE" || exit 1
  touch "$SITE/.warp-installed"
  python3 -c 'import warp, mujoco, mujoco_warp; print("installed: warp", warp.__version__, "mujoco", mujoco.__version__)'
fi
[ $# -gt 0 ] || exit 0
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader; nproc
timeout -s INT "${LIMIT:-570}" python3 bench/bench_warp.py "$@" 2>&1 | grep -v "^Module "   # warp's per-module lines
