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
#       warp-lang package unpacked without warp-clang.so, xz -9e (81 MB), cut in a first part of FIRST_BYTES (33 MB:
#       it travels with the working tree, .whl-lite, base and the kernel cache) and parts of PART_BYTES (49 MB): two
#       parts, two calls, when the working tree travels without the pretrained weights (4 MB instead of 23; see
#       bench/device_warp.sh); MANIFEST names the tarball, its sha256 and the number of parts.
#   bash bench/device_wheels.sh --lite [DST] # default .whl-lite: .whl-slim without SAPIEN and CoACD (the warp benches)
set -eu
if [ "${1:-}" = "--warp" ]; then
  DST=${2:-.whl-warp}; FIRST_BYTES=${FIRST_BYTES:-33000000}; PART_BYTES=${PART_BYTES:-49000000}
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
  # warp-lang unpacked, without warp-clang.so (Warp's CPU-kernel compiler, 69 MB: the GPU judge compiles CUDA
  # kernels with the NVRTC inside warp.so, and Warp runs without it, CPU device off), then xz -9e: about 80 MB
  # instead of the wheel's 150 MB, so three calls carry it instead of five
  mkdir "$raw/tree" && python3 -m zipfile -e "$raw/$wheel" "$raw/tree"
  rm -f "$raw"/tree/warp/bin/warp-clang.so
  tarball=${wheel%.whl}.no-clang.tar.xz
  (cd "$raw/tree" && tar cf - . | xz -9e -T0 > "$raw/$tarball")
  (cd "$raw" && head -c "$FIRST_BYTES" "$tarball" > "$tarball.part00" && tail -c +"$((FIRST_BYTES + 1))" "$tarball" \
    | split -b "$PART_BYTES" -d -a 2 --numeric-suffixes=1 - "$tarball.part")
  n=0
  for f in "$raw/$tarball".part*; do n=$((n + 1)); mkdir -p "$DST/p$n"; mv "$f" "$DST/p$n/"; done
  printf 'tarball=%s\nsha256=%s\nparts=%s\n' "$tarball" "$(sha256sum "$raw/$tarball" | cut -d' ' -f1)" "$n" > "$DST/base/MANIFEST"
  for d in "$DST"/p*; do cp "$DST/base/MANIFEST" "$d/"; done
  du -sh "$DST"/*; cat "$DST/base/MANIFEST"; exit 0
fi
if [ "${1:-}" = "--lite" ]; then
  # the GPU judge's benches need g2g's plain wheels (CoACD too: the procedural bottles and bowls are decomposed on
  # first use) but not SAPIEN: about 9 MB, so that the first warp call also carries part 1 of warp-lang
  DST=${2:-.whl-lite}; rm -rf "$DST"; mkdir -p "$DST"
  src=${WHEELS:-.whl-slim}; [ -d "$src" ] || { echo "device_wheels.sh --lite: make $src first (bash bench/device_wheels.sh)" >&2; exit 1; }
  cp "$src"/*.whl "$DST"/ && du -sh "$DST" && exit 0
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
