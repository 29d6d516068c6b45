#!/usr/bin/env bash
# Grasp synthesis on the GPU machine's CPU cores (one pair per core, the physics test in each worker), for a
# data root too big for a laptop (conf/tables_data.toml: 768 pairs). The machine has no network and no
# SAPIEN: carry the wheels bench/device_env.sh installs (.whl-slim) and the inputs tarball made by
#   bash bench/device_synth.sh --pack        # here: pybullet's random_urdfs meshes + the CoACD cache, 4.5 MB
#                                            # (into $PACK_DIR, default .devcarry/synth, read there on the device)
# then, on the device, from the repo root:
#   OUT=/tmp/out LIMIT=480 ROOT=data/g2g-tables bash bench/device_synth.sh [CONFIG [g2g data synth args]]
# It resumes the root (carry the merged root as .devcarry/synth/root.tar.xz to skip pairs made elsewhere),
# stops after LIMIT seconds (finished pairs are written atomically; the pairs then running are lost), and
# writes the pairs finished in this call to $OUT/new-pairs.tar.xz (untar into the root here: the next
# `g2g data synth` on the same root picks them up and rewrites the manifest).
set -u
export PACK_DIR=${PACK_DIR:-.devcarry/synth}   # where --pack writes inputs.tar.xz and the device reads it (and root.tar.xz)
if [ "${1:-}" = "--pack" ]; then
  python3 - <<'PY' || exit 1
import os, shutil, subprocess
from pathlib import Path
from g2g.objects.random_urdfs import data_root, usable_numbers
from g2g.runtime import cache_dir
pack = Path(os.environ["PACK_DIR"]); stage = pack / "stage"; shutil.rmtree(stage, ignore_errors=True)
(stage / "pybullet_data/random_urdfs").mkdir(parents=True)
for n in usable_numbers():  # the meshes are 28 KB each: all of them, whatever count the config uses
    shutil.copytree(data_root() / f"{n:03d}", stage / f"pybullet_data/random_urdfs/{n:03d}")
(stage / "pybullet_data/__init__.py").write_text(
    "import os\n\n\ndef getDataPath():\n    return os.path.dirname(os.path.abspath(__file__))\n")
if (cache_dir() / "objects").is_dir():  # CoACD parts made here; the device makes missing ones (coacd wheel)
    shutil.copytree(cache_dir() / "objects", stage / "cache/objects")
subprocess.run(f"tar cf - -C '{stage}' . | xz -T0 -6 > '{pack}/inputs.tar.xz'", shell=True, check=True)
shutil.rmtree(stage)
PY
  du -h "$PACK_DIR/inputs.tar.xz"; exit 0
fi
CONFIG=${1:-conf/tables_data.toml}; shift $(( $# > 0 ? 1 : 0 ))   # the rest goes to `g2g data synth` (e.g. --set data.jobs=12)
OUT=${OUT:-/tmp/g2g-device-synth}; LIMIT=${LIMIT:-480}; ROOT=${ROOT:-data/g2g-tables}
mkdir -p "$OUT"
. bench/device_env.sh
if [ ! -d /tmp/site/pybullet_data ]; then   # a stand-in pybullet_data package and the CoACD cache
  tar xJf "$PACK_DIR"/inputs.tar.xz -C /tmp/site || exit 1
fi
export G2G_CACHE=/tmp/site/cache
if [ -f "$PACK_DIR"/root.tar.xz ] && [ ! -f "$ROOT/synth.toml" ]; then
  mkdir -p "$ROOT" && tar xJf "$PACK_DIR"/root.tar.xz -C "$ROOT" || exit 1
fi
mkdir -p "$ROOT"; touch "$OUT/.start"
nproc; lscpu | grep "Model name"
timeout -s INT "$LIMIT" python3 -m g2g data synth --config "$CONFIG" --out "$ROOT" "$@" 2>&1 \
  | tr '\r' '\n' | grep -v "optimising\|physics [0-9]" | tail -40
(cd "$ROOT" && find grasps -name '*.npz' -newer "$OUT/.start" | sort > "$OUT/new-pairs.txt")
echo "new pairs: $(wc -l < "$OUT/new-pairs.txt"), in the root: $(find "$ROOT/grasps" -name '*.npz' | wc -l)"
tar cf - -C "$ROOT" -T "$OUT/new-pairs.txt" | xz -T0 -3 > "$OUT/new-pairs.tar.xz"
