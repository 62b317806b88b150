"""Fault injection for the simulated rig: what real rigs do wrong, on demand and reproducibly."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field


class FaultConfig(BaseModel):
    """Faults to inject; all off by default. Every draw is seeded by (seed, camera, frame).

    drop_rate : probability that a camera's frame is lost in transfer (exposed, not delivered)
    missed_trigger_rate : probability that a camera misses a trigger (no exposure at all)
    disconnect_at : camera id -> trigger index from which the camera is gone
    trigger_jitter_ns : std of per-camera exposure-start jitter
    timestamp_skew_ns : camera id -> constant clock offset of its device timestamps
    corrupt : (camera id, trigger index) pairs whose image arrives as garbage
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    drop_rate: float = Field(0.0, ge=0.0, le=1.0)
    missed_trigger_rate: float = Field(0.0, ge=0.0, le=1.0)
    disconnect_at: dict[str, int] = Field(default_factory=dict)
    trigger_jitter_ns: float = Field(0.0, ge=0.0)
    timestamp_skew_ns: dict[str, int] = Field(default_factory=dict)
    corrupt: tuple[tuple[str, int], ...] = ()

    def rng(self, seed: int, camera_index: int, trigger_index: int) -> np.random.Generator:
        return np.random.default_rng([seed, 7919, camera_index, trigger_index])

    def corrupt_image(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A broken transfer: the lower part of the image is random bytes, a band is zeroed."""
        out = image.copy()
        h = out.shape[0]
        cut = int(h * rng.uniform(0.3, 0.7))
        out[cut:] = rng.integers(0, 256, size=out[cut:].shape, dtype=np.uint8)
        out[max(0, cut - 8) : cut] = 0
        return out
