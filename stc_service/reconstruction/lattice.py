"""Fixed grids of the capture volume, projected once through each camera and kept.

The visual hull's coarsest level and every level of the collapse check's loose hulls
evaluate centres of the same grids on every frame of a take (the grids hang from the
rig's volume box; only the silhouettes change). Their projections through the lens model
(``CameraCalib.project_columns``) are computed once per camera and grid and kept across
frames, bounded in bytes. A camera is known by its values (id, K, distortion, pose, image
size), so the fresh :class:`CameraCalib` that every frame set builds finds them again. The
kept values are those ``project_columns`` gives for the same float32 centres, so a field
evaluated from them is the field evaluated from the points, bit for bit.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

import numpy as np

from stc_service.reconstruction.calib import CameraCalib

MAX_KEPT_BYTES = 256 * 2**20
"""Projections kept at most (per process): the sim-50 rig's grids take about 125 MB."""
_CHUNK = 65536


@dataclass(frozen=True)
class Lattice:
    """The centres ``corner + (index + 0.5) * size`` of a regular grid.

    corner : world metres of the grid's lower corner (not a centre)
    size : cell edge, metres
    shape : cells along x, y, z
    """

    corner: tuple[float, float, float]
    size: float
    shape: tuple[int, int, int]

    @classmethod
    def of(cls, corner: np.ndarray, size: float, shape: tuple[int, ...]) -> Lattice:
        x, y, z = (float(c) for c in corner)
        i, j, k = (int(n) for n in shape)
        return cls((x, y, z), float(size), (i, j, k))

    @property
    def count(self) -> int:
        return self.shape[0] * self.shape[1] * self.shape[2]

    def centres(self, index: np.ndarray) -> np.ndarray:
        """Integer cell indices (N, 3) -> world centres (N, 3) float64."""
        corner = np.asarray(self.corner, dtype=np.float64)
        return corner + (np.asarray(index).astype(np.float64) + 0.5) * self.size

    def flat(self, index: np.ndarray) -> np.ndarray:
        """Integer cell indices (N, 3) -> (N,) int64 positions in C order."""
        return np.ravel_multi_index(tuple(np.asarray(index).T), self.shape).astype(np.int64)


@dataclass(frozen=True)
class ProjectedLattice:
    """One camera's projection of every centre of a :class:`Lattice`, in C order.

    u, v : (n,) float32 pixels; valid : (n,) bool (``CameraCalib.project_columns``);
    depth : (n,) float32 metres, or None where only the side of the silhouette is asked
    """

    u: np.ndarray
    v: np.ndarray
    valid: np.ndarray
    depth: np.ndarray | None

    @property
    def nbytes(self) -> int:
        arrays = (self.u, self.v, self.valid, self.depth)
        return sum(a.nbytes for a in arrays if a is not None)


def camera_key(cam: CameraCalib) -> tuple[object, ...]:
    """What makes two calibrations project alike: id, K, distortion, pose, image size."""
    arrays = (cam.K, cam.dist, cam.R, cam.t)
    return (cam.id, cam.width, cam.height, *(np.ascontiguousarray(a).tobytes() for a in arrays))


class _Sized(Protocol):
    @property
    def nbytes(self) -> int: ...


_V = TypeVar("_V", bound=_Sized)


class KeptByKey(Generic[_V]):
    """Values by key, at most ``max_bytes`` of them, least recently used dropped first
    (shared by threads; the floor-shadow grid keeps its own, ``floor_grid.py``)."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self.entries: OrderedDict[Hashable, _V] = OrderedDict()
        self.bytes = 0
        self.lock = threading.Lock()

    def get(self, key: Hashable) -> _V | None:
        with self.lock:
            found = self.entries.get(key)
            if found is not None:
                self.entries.move_to_end(key)
            return found

    def put(self, key: Hashable, value: _V) -> None:
        with self.lock:
            old = self.entries.pop(key, None)
            if old is not None:
                self.bytes -= old.nbytes
            if value.nbytes > self.max_bytes:
                return
            self.entries[key] = value
            self.bytes += value.nbytes
            while self.bytes > self.max_bytes:
                _, dropped = self.entries.popitem(last=False)
                self.bytes -= dropped.nbytes

    def clear(self) -> None:
        with self.lock:
            self.entries.clear()
            self.bytes = 0


_KEPT: KeptByKey[ProjectedLattice] = KeptByKey(MAX_KEPT_BYTES)
_CENTRES: KeptByKey[np.ndarray] = KeptByKey(64 * 2**20)
"""Each lattice's float32 centres, made once for all cameras (sim-50's grids: about 2 MB)."""


def float32_centres(lattice: Lattice) -> np.ndarray:
    """Every centre of ``lattice`` in C order, (count, 3) float32, read-only, kept across
    calls: the float64 centres rounded to float32."""
    found = _CENTRES.get(lattice)
    if found is not None:
        return found
    n = lattice.count
    centres = np.empty((n, 3), np.float32)
    for start in range(0, n, _CHUNK):
        stop = min(start + _CHUNK, n)
        index = np.column_stack(np.unravel_index(np.arange(start, stop), lattice.shape))
        centres[start:stop] = lattice.centres(index)
    centres.flags.writeable = False
    _CENTRES.put(lattice, centres)
    return centres


def projected(cam: CameraCalib, lattice: Lattice, need_depth: bool = True) -> ProjectedLattice:
    """``cam.project_columns`` of every float32 centre of ``lattice`` (kept across calls)."""
    key = (camera_key(cam), lattice)
    found = _KEPT.get(key)
    if found is not None and not (need_depth and found.depth is None):
        return found
    n = lattice.count
    u = np.empty(n, np.float32)
    v = np.empty(n, np.float32)
    valid = np.empty(n, bool)
    depth = np.empty(n, np.float32) if need_depth else None
    centres = float32_centres(lattice)  # the same for every camera
    for start in range(0, n, _CHUNK):
        stop = min(start + _CHUNK, n)
        cu, cv, cdepth, cvalid = cam.project_columns(centres[start:stop])
        u[start:stop], v[start:stop], valid[start:stop] = cu, cv, cvalid
        if depth is not None:
            depth[start:stop] = cdepth
    out = ProjectedLattice(u, v, valid, depth)
    _KEPT.put(key, out)
    return out


def forget_projections() -> None:
    """Drop every kept projection (tests; a process that changes rigs need not call it)."""
    _KEPT.clear()
    _CENTRES.clear()
