#!/usr/bin/env bash
# POT's cp312 wheel is 33 MB, almost all of it ot/bsp (a 175 MB extension g2g never imports); a device call
# carries at most 64 MiB with the working tree. This writes a copy of every wheel in SRC (default .whl) into
# DST (default .whl-slim) with POT's ot/bsp extension replaced by a stub that raises when called (ot.solvers
# imports it; g2g never calls it): 8 MB in all.
#   bash bench/slim_pot_wheel.sh [SRC] [DST]
set -eu
SRC=${1:-.whl}; DST=${2:-.whl-slim}
mkdir -p "$DST"; cp "$SRC"/*.whl "$DST"/
pot=$(realpath "$(ls "$DST"/pot-*.whl)"); work=$(mktemp -d)
(cd "$work" && unzip -q "$pot")
python3 - "$work/ot/__init__.py" <<'PY'
import sys
p = sys.argv[1]; s = open(p).read()
old = "from .bsp import compute_bspot_bijection, merge_bijections"
if old in s:
    s = s.replace(old, "try:  # slimmed wheel: ot.bsp removed\n    " + old + "\nexcept ImportError:\n    pass")
open(p, "w").write(s)
PY
rm -f "$work"/ot/bsp/bsp_wrap*.so
printf 'def bsp_solve_c(*args, **kwargs):\n    raise ImportError("ot.bsp was removed from this slimmed wheel")\n\n\nmerge_bijections_c = bsp_solve_c\n' \
  > "$work/ot/bsp/bsp_wrap.py"
record=$(ls "$work"/pot-*.dist-info/RECORD); grep -v "bsp_wrap\|^ot/__init__.py," "$record" > "$record.new"; mv "$record.new" "$record"
echo "ot/bsp/bsp_wrap.py,," >> "$record"; echo "ot/__init__.py,," >> "$record"
rm "$pot"; (cd "$work" && zip -qr "$pot" .)
rm -rf "$work"; du -sh "$DST"
