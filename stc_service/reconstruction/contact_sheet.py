"""A contact sheet of one frame: every view, its silhouette, and the hull's outline on it.

Where the views disagree (a part missing from some silhouettes, carved away from the hull)
a person sees it at a glance: the silhouette (tinted) and the hull's projection (outlined)
do not cover the same pixels. Pure function on arrays; the caller writes the picture.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.fill import hull_projection
from stc_service.reconstruction.hull import VoxelField

SILHOUETTE_TINT = np.array([255, 64, 32], np.float32)
HULL_OUTLINE = (40, 255, 40)
LABEL = (255, 255, 255)


def _crop_to_person(
    tile: np.ndarray, mask: np.ndarray | None, outline: np.ndarray | None, grow: float = 0.3
) -> np.ndarray:
    """The tile cut to the silhouette and the hull's projection, grown by ``grow``."""
    union = np.zeros(tile.shape[:2], bool)
    for part in (mask, outline):
        if part is not None:
            union |= part.astype(bool)
    if not union.any():
        return tile
    rows, cols = np.nonzero(union.any(axis=1))[0], np.nonzero(union.any(axis=0))[0]
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    dr, dc = int(grow * (r1 - r0)) + 4, int(grow * (c1 - c0)) + 4
    h, w = tile.shape[:2]
    return tile[max(r0 - dr, 0) : min(r1 + dr, h), max(c0 - dc, 0) : min(c1 + dc, w)]


def _fit(tile: np.ndarray, width: int, height: int) -> np.ndarray:
    """The tile scaled to fit (width, height), centred on black."""
    h, w = tile.shape[:2]
    scale = min(width / w, height / h)
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_NEAREST
    scaled = cv2.resize(tile, size, interpolation=interpolation)
    out = np.zeros((height, width, 3), np.uint8)
    top, left = (height - size[1]) // 2, (width - size[0]) // 2
    out[top : top + size[1], left : left + size[0]] = scaled
    return out


def contact_sheet(
    images: Mapping[str, np.ndarray],
    masks: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    hull: VoxelField | None,
    tile_width: int = 240,
    notes: Mapping[str, str] | None = None,
) -> np.ndarray:
    """Every view of a frame in a grid.

    images : camera id -> (H, W, 3) or (H, W) uint8
    masks : camera id -> (H, W) bool, the silhouettes (a view without one is shown plain)
    hull : the frame's hull (its projection is outlined in every view) or None
    notes : camera id -> a short text printed under the camera id (e.g. "dropped")
    returns : (rows * tile_h, cols * tile_width, 3) uint8 RGB
    """
    cams = [c for c in cameras if c.id in images]
    if not cams:
        raise ValueError("contact_sheet: no image of any given camera")
    cols = int(np.ceil(np.sqrt(len(cams))))
    rows = int(np.ceil(len(cams) / cols))
    first = cams[0]
    tile_h = max(1, round(tile_width * first.height / first.width))
    sheet = np.zeros((rows * tile_h, cols * tile_width, 3), np.uint8)
    for k, cam in enumerate(cams):
        image = np.asarray(images[cam.id])
        rgb = np.repeat(image[:, :, None], 3, axis=2) if image.ndim == 2 else image
        view = rgb.astype(np.float32)
        mask = masks.get(cam.id)
        if mask is not None:
            view[mask] = 0.55 * view[mask] + 0.45 * SILHOUETTE_TINT
        tile = view.clip(0, 255).astype(np.uint8)
        outline = None
        if hull is not None:
            outline = hull_projection(hull, cam).astype(np.uint8)
            contours, _ = cv2.findContours(outline, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            thickness = max(1, round(cam.width / tile_width))
            tile = np.ascontiguousarray(tile)
            cv2.drawContours(tile, contours, -1, HULL_OUTLINE, thickness)
        tile = _fit(_crop_to_person(tile, mask, outline), tile_width, tile_h)
        text = cam.id + (f" {notes[cam.id]}" if notes and cam.id in notes else "")
        cv2.putText(tile, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, LABEL, 1, cv2.LINE_AA)
        r, c = divmod(k, cols)
        sheet[r * tile_h : (r + 1) * tile_h, c * tile_width : (c + 1) * tile_width] = tile
    return sheet
