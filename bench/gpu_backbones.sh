#!/usr/bin/env bash
# The backbone sweep's training on a GPU machine (no SAPIEN there): fit + translate of the U-ViT rows of
# sweeps/backbones.toml at CPU scale; the stage folders come back as $OUT/backbone_stages.tgz, to be unpacked
# into runs/cpu-tables/stages here, where `g2g sweep sweeps/backbones.toml --preset conf/cpu.toml ...` then
# runs only the evaluations (the physics test). Carried (docs/PERFORMANCE.md, "Device runs"): the wheels
# (WHEELS, default .whl), and .devcarry/ holding stages/ (the done data, VAE and object-encoder stages) and
# g2g-default/ (the dataset's grasps, manifest and configs, no caches).
set -u
WHEELS=${WHEELS:-.whl}
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site "$WHEELS"/*.whl || exit 1
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/g2g-gpu-backbones}; mkdir -p "$OUT" runs/cpu-tables data
ln -sfn "$PWD/.devcarry/stages" runs/cpu-tables/stages
ln -sfn "$PWD/.devcarry/g2g-default" data/g2g-default
sed 's/^metrics = /target = "translate"\nmetrics = /' sweeps/backbones.toml > /tmp/backbones_translate.toml
timeout "${LIMIT:-330}" python3 -m g2g sweep /tmp/backbones_translate.toml --preset conf/cpu.toml \
  --set physics.max_depenetration_velocity=1000 --set physics.velocity_iterations=0 --set eval.samples_per_grasp=1 \
  --out runs/cpu-tables --only ${ROWS:-uvit_shared uvit uvit_cached} 2>&1 | grep -v "it/s\]" | tee "$OUT/backbones.log"
cd .devcarry/stages && tar czf "$OUT/backbone_stages.tgz" $(ls -d fit_bridge-* translate-* 2>/dev/null) && ls -la "$OUT"
