"""The preview worker process (``capture.preview`` starts it): imports only the quick path.

Messages on its pipe: ``("setup", {...})`` once per take (the rig's calibrations, volume,
shrunk clean plates, facing, and the name and layout of the shared memory block the frame
sets come in), then ``("frame", camera ids)`` when the block holds a new set's views of
those cameras, answered by ``(joints (20, 3), wall seconds, CPU seconds, failure reason or
"")``; ``None`` ends it.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Mapping
from multiprocessing.connection import Connection
from multiprocessing.shared_memory import SharedMemory
from typing import Any

import cv2
import numpy as np

from stc_service.reconstruction.errors import ReconstructionError
from stc_service.reconstruction.preview import (
    PreviewParams,
    PreviewPlate,
    PreviewRig,
    preview_skeleton,
)
from stc_service.skeleton.initial import InitialParams
from stc_service.skeleton.mesh import MeshRejected

FrameLayout = dict[str, tuple[int, tuple[int, ...]]]
"""camera id -> (byte offset, uint8 image shape) of its view in the shared frame block"""


def layout_views(memory: SharedMemory, layout: FrameLayout) -> dict[str, np.ndarray]:
    """camera id -> its uint8 image in the shared frame block (views, no copy); the
    capture's writer and the worker's reader both see the block through these."""
    buffer = memory.buf
    if buffer is None:
        raise ValueError(f"shared memory {memory.name} is closed")
    return {
        camera_id: np.ndarray(shape, np.uint8, buffer=buffer, offset=offset)
        for camera_id, (offset, shape) in layout.items()
    }


WORKER_NICE = 19
"""The default niceness: the worker yields the CPU to the capture (trigger, grabbing,
encoding). On a simulated rig the "cameras" render on the same CPU, so whatever the preview
takes, the simulated take loses; real cameras cost the host only the transfer."""
SKELETON_PARAMS = InitialParams(correction=None)
"""The body correction is fitted on the full pipeline's meshes; the preview's hull is fatter
(its silhouettes grown by a pixel), and the ring placement alone fits it better (measured
on sim-50 at 1/8 scale: 3.6-5.0 cm against 4.1-5.0 cm MPJPE)."""


def worker_main(conn: Connection, params: PreviewParams, nice: int = WORKER_NICE) -> None:
    """The preview process: ("setup", rig) then ("frame", images) -> (joints, s, failure)."""
    with contextlib.suppress(OSError):
        os.nice(max(0, nice - os.nice(0)))
    cv2.setNumThreads(1)  # one core each: the workers run side by side, and beside the capture
    conn.send("ready")
    rig: PreviewRig | None = None
    rigs: dict[Any, PreviewRig] = {}
    plates: Mapping[str, PreviewPlate] = {}
    frames: _SharedViews | None = None
    facing = np.array([0.0, 1.0, 0.0])
    nan = np.full((20, 3), math.nan)
    while True:
        try:
            message = conn.recv()
        except EOFError:
            return
        if message is None:
            if frames is not None:
                frames.close()
            return
        kind, body = message
        if kind == "setup":
            key = body["rig_key"]
            if key not in rigs:
                rigs.clear()
                rigs[key] = PreviewRig(body["cameras"], body["volume"], params)
            rig = rigs[key]
            plates = rig.plates(body["backgrounds"])
            if frames is not None:
                frames.close()
            frames = _SharedViews(*body["frames"])
            facing = np.asarray(body["facing"], dtype=np.float64)
            continue
        start, cpu_start = time.perf_counter(), time.process_time()
        failure = ""
        joints = nan
        if rig is None or frames is None:
            failure = "no rig set up"
        else:
            try:
                images = {camera_id: frames.views[camera_id] for camera_id in body}
                joints = preview_skeleton(rig, images, plates, facing, SKELETON_PARAMS).joints
            except (ReconstructionError, MeshRejected) as exc:
                failure = str(exc)
            except Exception as exc:  # noqa: BLE001 - one odd frame must not end the preview
                failure = f"{type(exc).__name__}: {exc}"
        conn.send((joints, time.perf_counter() - start, time.process_time() - cpu_start, failure))


class _SharedViews:
    """The worker's side of the capture's shared frame block: a view per camera."""

    def __init__(self, name: str, layout: FrameLayout) -> None:
        # the capture process owns the block and unlinks it; this spawned process shares
        # its resource tracker, where attaching registers the same name again (a no-op)
        self.memory = SharedMemory(name=name)
        self.views = layout_views(self.memory, layout)

    def close(self) -> None:
        self.views = {}
        self.memory.close()
