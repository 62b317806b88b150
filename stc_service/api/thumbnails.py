"""Small PNG previews of each camera's latest image, for the status page's camera grid."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Mapping

import cv2
import numpy as np

THUMBNAIL_WIDTH = 192


def encode_png(image: np.ndarray) -> bytes:
    """RGB (H, W, 3) or mono (H, W) uint8 -> PNG bytes."""
    bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
    ok, data = cv2.imencode(".png", bgr)
    if not ok:
        raise ValueError("PNG encoding failed")
    return data.tobytes()


def shrink(image: np.ndarray, width: int = THUMBNAIL_WIDTH) -> np.ndarray:
    """Resize to ``width`` pixels wide keeping the aspect ratio (never enlarges)."""
    h, w = image.shape[:2]
    if w <= width:
        return image
    height = max(1, round(h * width / w))
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)


class ThumbnailCache:
    """camera id -> latest thumbnail PNG; refreshed at most every ``min_interval_s``."""

    def __init__(self, min_interval_s: float = 1.0) -> None:
        self.min_interval_s = min_interval_s
        self._lock = threading.Lock()
        self._png: dict[str, bytes] = {}
        self._last_update = 0.0
        self.snapshot_lock = asyncio.Lock()
        """Held by the request that takes a preview snapshot of the rig."""

    def due(self) -> bool:
        return time.monotonic() - self._last_update >= self.min_interval_s

    def update(self, images: Mapping[str, np.ndarray], force: bool = False) -> None:
        if not force and not self.due():
            return
        self._last_update = time.monotonic()
        encoded = {cam: encode_png(shrink(img)) for cam, img in images.items()}
        with self._lock:
            self._png.update(encoded)

    def get(self, camera_id: str) -> bytes | None:
        with self._lock:
            return self._png.get(camera_id)

    def __len__(self) -> int:
        with self._lock:
            return len(self._png)
