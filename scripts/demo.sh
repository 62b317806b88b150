#!/usr/bin/env bash
# Set up and run the main job on the simulated 50-camera rig: the service records the
# arm-stretch action through POST /capture, processes it and serves it until Ctrl-C.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
# 0.5 scale (1024x544) on the fast per-frame path: hands and feet are not cut short there
# as at 0.25, and it costs less per frame (docs/performance.md)
exec .venv/bin/stc demo --rig rig_config/sim-50.yaml --scale 0.5 --reconstruction fast \
  --action arm-stretch --seconds 2 --fps 15 -o "${STC_DEMO_OUT:-out/demo}" "$@"
