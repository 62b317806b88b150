#!/usr/bin/env bash
# Set up a fresh machine: system libraries, a virtual environment, the project.
#   ./scripts/setup.sh          runtime (main job, service)
#   ./scripts/setup.sh --dev    + test tools and the headless Chromium of the browser tests
set -euo pipefail
cd "$(dirname "$0")/.."

dev=0
[ "${1:-}" = "--dev" ] && dev=1

as_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }
apt_updated=0
apt_install() {
  if [ "$apt_updated" = 0 ]; then as_root apt-get update -qq; apt_updated=1; fi
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
}

# system libraries the wheels load at import time: open3d (libusb, libGL, libEGL, libudev,
# libgomp) and pyusb (libusb); each is installed only when missing
need=()
for pair in libusb-1.0.so.0:libusb-1.0-0 libgomp.so.1:libgomp1 libGL.so.1:libgl1 \
            libEGL.so.1:libegl1 libudev.so.1:libudev1; do
  ldconfig -p 2>/dev/null | grep -q "${pair%%:*}" || need+=("${pair##*:}")
done
if [ ${#need[@]} -gt 0 ]; then
  echo "setup: installing system packages: ${need[*]}"
  apt_install "${need[@]}"
fi
if [ "$dev" = 1 ] && ! command -v chromium >/dev/null 2>&1; then
  echo "setup: installing chromium (system package, for the browser tests)"
  apt_install chromium
fi

PY=${PYTHON:-python3}
if ! "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then
  echo "setup: needs Python >= 3.11 (tomllib, asyncio's TimeoutError); $PY is $("$PY" --version 2>&1); set PYTHON=python3.11 or newer" >&2
  exit 1
fi
"$PY" -c 'import venv, ensurepip' 2>/dev/null || apt_install python3-venv
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $($PY --version)"
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
# the tested versions (constraints.txt) with the camera SDKs, which the demo and the tests use
if [ "$dev" = 1 ]; then
  .venv/bin/python -m pip install -q -c constraints.txt -e ".[cameras,dev]"
else
  .venv/bin/python -m pip install -q -c constraints.txt -e ".[cameras]"
fi
echo "setup: ready ($(.venv/bin/python --version), $(.venv/bin/stc --help >/dev/null && echo 'stc installed'))"
