"""What a take's clean plates give every frame, computed once per plate.

The clean plates are fixed for a take, and a worker hands the same arrays to every frame
(``jobs.capture_io.Capture.backgrounds``), so their coarse level (``coarse_to_fine.shrink``)
need not be made again for each frame set. A plate is known by the array itself (held
weakly: a plate that is let go takes its entry with it) and a sample of its pixels, so a
plate overwritten in place is shrunk anew.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable, Hashable

import numpy as np

_SAMPLE_STEP = (61, 67)
"""Rows and columns between the pixels that fingerprint a plate (about 600 at 2048x1088)."""

_lock = threading.Lock()
_kept: dict[tuple[int, Hashable], tuple[weakref.ref[np.ndarray], bytes, np.ndarray]] = {}


def _fingerprint(plate: np.ndarray) -> bytes:
    return bytes(np.ascontiguousarray(plate[:: _SAMPLE_STEP[0], :: _SAMPLE_STEP[1]]).data)


def derived_once(
    plate: np.ndarray, tag: Hashable, derive: Callable[[np.ndarray], np.ndarray]
) -> np.ndarray:
    """``derive(plate)``, kept while ``plate`` lives and its sampled pixels stay the same.

    tag : tells apart what is derived from one plate (the shrink factor; the floor-shadow
        grid's pixels, ``floor_grid.py``)
    returns : the derived array (read-only: shared by every frame)
    """
    key = (id(plate), tag)
    sample = _fingerprint(plate)
    with _lock:
        found = _kept.get(key)
    if found is not None and found[0]() is plate and found[1] == sample:
        return found[2]
    derived = np.asarray(derive(plate))
    derived.flags.writeable = False

    def forget(_: weakref.ref[np.ndarray], key: tuple[int, Hashable] = key) -> None:
        with _lock:
            entry = _kept.get(key)
            if entry is not None and entry[0]() is None:
                del _kept[key]

    try:
        ref = weakref.ref(plate, forget)
    except TypeError:  # a view of a buffer that takes no weak reference: not kept
        return derived
    with _lock:
        _kept[key] = (ref, sample, derived)
    return derived


def kept_count() -> int:
    """How many derived plates are kept (tests)."""
    with _lock:
        return len(_kept)
