#!/usr/bin/env bash
# The wheels a device call carries (the GPU machine has torch, numpy, scipy, networkx, requests, matplotlib and
# yaml, but none of g2g's own dependencies, and no network). Every session starts from a clean checkout, so this
# remakes the folder from PyPI in one command: CPython 3.12 manylinux wheels of what g2g imports beyond that
# image, POT slimmed (bench/slim_pot_wheel.sh) and SAPIEN slimmed (bench/slim_sapien.sh). About 21 MB; carry it
# as $WHEELS (default .whl-slim) for bench/device_env.sh. CoACD (2.6 MB) is in unless WITHOUT_COACD=1 (the sweeps' convex
# parts of random_urdfs meshes can travel decomposed in .devcarry/synth instead). warp-lang
# (100+ MB) is left out: only the optional 'warp' Jacobian solver imports it.
#   bash bench/device_wheels.sh [DST]        # default .whl-slim (what bench/device_env.sh reads)
set -eu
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
