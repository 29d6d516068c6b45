#!/usr/bin/env bash
# The wheels a device call carries (the GPU machine has torch, numpy, scipy, networkx, requests, matplotlib and
# yaml, but none of g2g's own dependencies, and no network). Every session starts from a clean checkout, so this
# remakes the folder from PyPI in one command: CPython 3.12 manylinux wheels of what g2g imports beyond that
# image, POT slimmed (bench/slim_pot_wheel.sh) and SAPIEN slimmed (bench/slim_sapien.sh). About 21 MB; carry it
# as $WHEELS (default .whl-slim) for bench/device_env.sh. CoACD (2.6 MB) is in unless WITHOUT_COACD=1 (the sweeps' convex
# parts of random_urdfs meshes can travel decomposed in .devcarry/synth instead). warp-lang
# (150 MB) is left out of it: the GPU judge's set is made apart, with --warp.
#   bash bench/device_wheels.sh [DST]        # default .whl-slim (what bench/device_env.sh reads)
#   bash bench/device_wheels.sh --warp [DST] # default .whl-warp: the MuJoCo Warp judge's wheels for bench/device_warp.sh:
#       DST/base (13 MB: mujoco-core, mujoco-warp and its small dependencies, MANIFEST) and DST/p1 .. DST/pN, the
#       warp-lang wheel cut in parts of at most PART_BYTES (default 38000000) so that one part and the working tree
#       (22 MB) fit in a call's 64 MiB; MANIFEST names the wheel, its sha256 and the number of parts.
set -eu
if [ "${1:-}" = "--warp" ]; then
  DST=${2:-.whl-warp}; PART_BYTES=${PART_BYTES:-38000000}
  raw=$(mktemp -d); trap 'rm -rf "$raw"' EXIT
  # warp-lang and mujoco-core at the versions installed here (the judge's numbers must be the same releases);
  # mujoco-warp at mujoco's version (its releases track MuJoCo's); its small dependencies at the pins below
  read -r -a pkgs <<< "$(python3 -c 'import importlib.metadata as m; w, c = m.version("warp-lang"), m.version("mujoco-core")
print(f"warp-lang=={w} mujoco-core=={c} mujoco-warp=={c}")')" \
    || { echo "device_wheels.sh: run it in the README's venv with the mujoco extra" >&2; exit 1; }
  pkgs+=(absl-py==2.5.1 etils==1.15.0 fsspec==2026.9.0 importlib_resources==7.1.0 zipp==4.1.2)
  for p in "${pkgs[@]}"; do
    python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
      --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
      --platform manylinux2014_x86_64 --platform any -d "$raw" "$p" \
      || { echo "device_wheels.sh: no cp312 manylinux wheel for $p" >&2; exit 1; }
  done
  rm -rf "$DST"; mkdir -p "$DST/base"
  wheel=$(cd "$raw" && ls warp_lang-*.whl)
  mv "$raw"/*.whl "$DST/base/"; mv "$DST/base/$wheel" "$raw/"
  (cd "$raw" && split -b "$PART_BYTES" -d -a 2 "$wheel" "$wheel.part")
  n=0
  for f in "$raw/$wheel".part*; do n=$((n + 1)); mkdir -p "$DST/p$n"; mv "$f" "$DST/p$n/"; done
  printf 'wheel=%s\nsha256=%s\nparts=%s\n' "$wheel" "$(sha256sum "$raw/$wheel" | cut -d' ' -f1)" "$n" > "$DST/base/MANIFEST"
  for d in "$DST"/p*; do cp "$DST/base/MANIFEST" "$d/"; done
  du -sh "$DST"/*; cat "$DST/base/MANIFEST"; exit 0
fi
DST=${1:-.whl-slim}
here=$(cd "$(dirname "$0")" && pwd)
raw=$(mktemp -d); trap 'rm -rf "$raw"' EXIT
# the versions installed here (run from the README's venv), so both machines run the same releases
names="POT trimesh pytorch-kinematics arm_pytorch_utilities pytorch_seed manifold3d rtree transforms3d"
[ "${WITHOUT_COACD:-0}" = 1 ] || names="$names coacd"
read -r -a pkgs <<< "$(python3 -c 'import sys, importlib.metadata as m; print(" ".join(f"{n}=={m.version(n)}" for n in sys.argv[1:]))' $names)" \
  || { echo "device_wheels.sh: run it in the README's venv (one of: $names is not installed)" >&2; exit 1; }
for p in "${pkgs[@]}"; do
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
    --platform manylinux2014_x86_64 --platform manylinux1_x86_64 --platform any -d "$raw" "$p" \
    || { echo "device_wheels.sh: no cp312 manylinux wheel for $p" >&2; exit 1; }
done
rm -rf "$DST"
bash "$here/slim_pot_wheel.sh" "$raw" "$DST"
bash "$here/slim_sapien.sh" "" "$DST/sapien-slim.tar.xz"
du -sh "$DST"; ls -la "$DST"
