#!/usr/bin/env bash
# Set up and run the main job on the simulated 50-camera rig.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
out=${STC_DEMO_OUT:-out/arm-stretch}
exec .venv/bin/stc capture --rig rig_config/sim-50.yaml --action arm-stretch \
  --seconds 2 --fps 15 --scale 0.25 -o "$out" --overwrite
