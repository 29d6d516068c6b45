# Sourced by the device scripts (bench/device_synth.sh, bench/device_sweep.sh): installs what g2g needs beyond
# the GPU machine's torch/numpy/scipy/matplotlib/yaml into /tmp/site, once per machine, from the carried wheels
# ($WHEELS, default .whl-slim: the slimmed SAPIEN tarball of bench/slim_sapien.sh and plain wheels), and puts
# /tmp/site and the repo on PYTHONPATH. The machine has no network, so nothing is downloaded.
# A set without the SAPIEN tarball (.whl-lite, bench/device_wheels.sh --lite) installs the plain wheels alone.
WHEELS=${WHEELS:-.whl-slim}
mkdir -p /tmp/site
if [ -f "$WHEELS"/sapien-slim.tar.xz ] && [ ! -d /tmp/site/sapien ]; then
  tar xJf "$WHEELS"/sapien-slim.tar.xz -C /tmp/site || exit 1
  rm -f /tmp/site/.g2g-wheels
fi
if [ ! -f /tmp/site/.g2g-wheels ]; then
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site "$WHEELS"/*.whl || exit 1
  touch /tmp/site/.g2g-wheels
fi
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
