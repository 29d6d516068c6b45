#!/usr/bin/env bash
# SAPIEN's wheel (51 MB) does not fit a device call beside the working tree (64 MiB in all). The physics test
# needs none of its renderer: this writes a tarball of the wheel's files without the C++ headers, the sensor
# patterns and Open Image Denoise (its 19 MB core is mostly network weights that do not compress), whose
# library is replaced by a stub exporting the same oidn* functions (each returns 0: denoising is never
# called), and with debug symbols stripped: 51 -> 11 MB. Extract it into a folder on PYTHONPATH.
#   bash bench/slim_sapien.sh [WHEEL] [OUT]       # WHEEL default: pip download of sapien 3.0.3 for CPython 3.12
set -eu
OUT=${2:-.whl-slim/sapien-slim.tar.xz}
work=$(mktemp -d); trap 'rm -rf "$work"' EXIT
WHEEL=${1:-}
if [ -z "$WHEEL" ]; then
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --platform manylinux_2_28_x86_64 \
    -d "$work/dl" 'sapien==3.0.3'
  WHEEL=$(ls "$work"/dl/sapien-*.whl)
fi
mkdir "$work/tree"; (cd "$work/tree" && unzip -q "$(realpath "$WHEEL")")
cd "$work/tree"
rm -rf sapien/include sapien/sensor/assets
oidn=sapien/oidn_library/libOpenImageDenoise.so.2.0.1
syms=$(nm -D --defined-only "$oidn" | awk '$2 == "T" && $3 ~ /^oidn/ {print $3}')
[ -n "$syms" ] || { echo "slim_sapien: no oidn* symbols in $oidn" >&2; exit 1; }
for s in $syms; do echo "void *$s(void) { return 0; }"; done > "$work/oidn_stub.c"
rm -f sapien/oidn_library/*
gcc -shared -fPIC -O1 -Wl,-soname,libOpenImageDenoise.so.2 -o "$oidn" "$work/oidn_stub.c"
echo "" | gcc -shared -fPIC -x c -o sapien/oidn_library/libOpenImageDenoise_core.so.2.0.1 -
find . -name '*.so*' -type f -exec strip --strip-unneeded {} \;
find . -name __pycache__ -prune -exec rm -rf {} \;
cd - >/dev/null
mkdir -p "$(dirname "$OUT")"
tar cf - -C "$work/tree" . | xz -T0 -6 > "$OUT"
du -h "$OUT"
