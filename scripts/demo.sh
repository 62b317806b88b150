#!/usr/bin/env bash
# Set up and run the main job on the simulated 50-camera rig: the service records the
# arm-stretch action through POST /capture, processes it and serves it until Ctrl-C.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
exec .venv/bin/stc demo --rig rig_config/sim-50.yaml --action arm-stretch --seconds 2 --fps 15 \
  -o "${STC_DEMO_OUT:-out/demo}" "$@"
