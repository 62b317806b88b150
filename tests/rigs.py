"""Small rigs for tests: a subset of the simulated 50-camera rig at a low render scale."""

from __future__ import annotations

from pathlib import Path

from drivers.config import RigConfig, load_rig

SIM_50 = Path(__file__).resolve().parent.parent / "rig_config" / "sim-50.yaml"


def small_sim_rig(n_cameras: int = 6, scale: float = 0.125, fps: float = 15.0) -> RigConfig:
    """``n_cameras`` cameras spread over the sim-50 rig, at ``scale`` (0.125: 256x136)."""
    rig = load_rig(SIM_50, render_scale=scale)
    step = max(1, len(rig.cameras) // n_cameras)
    cameras = rig.cameras[::step][:n_cameras]
    trigger = rig.trigger.model_copy(update={"fps": fps})
    return rig.model_copy(update={"cameras": cameras, "trigger": trigger, "name": "sim-small"})
