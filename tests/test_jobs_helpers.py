"""Builders for the worker-queue tests (no tests here): posed-body mesh sequences, small
recorded captures and the faults they are given, and per-frame task functions that drive
the queue's mechanics (worker death) with the same contract as the real tasks.

Task functions defined here travel to Dask workers by value (cloudpickle), so workers need
not import the ``tests`` package.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cloudpickle
import numpy as np

from drivers.config import RigConfig
from drivers.recording import encode_image
from drivers.registry import RigOptions
from drivers.rig import Rig
from drivers.sim.faults import FaultConfig
from drivers.sim.scene import SimOptions, SimScene
from stc_service.capture.session import run_capture
from stc_service.capture.writer import CaptureWriter
from stc_service.export.ply import write_ply
from stc_service.jobs.meshes import Y_UP_TO_Z_UP
from stc_service.jobs.outcome import FrameOutcome
from stc_service.jobs.params import UNIT_TO_METRES, PipelineParams
from stc_service.jobs.tasks import frame_task, mesh_task
from stc_service.reconstruction.hull import HullParams
from stc_service.reconstruction.mesh import MeshParams
from stc_service.reconstruction.pipeline import ReconstructionParams
from tests.rigs import small_sim_rig

cloudpickle.register_pickle_by_value(sys.modules[__name__])

FPS = 15.0

FAST = PipelineParams(
    reconstruction=ReconstructionParams(
        hull=HullParams(voxel_size=0.012), mesh=MeshParams(poisson_depth=7, downsample_voxel=0.01)
    )
)
"""The real pipeline at coarser voxels and Poisson depth: about 3x faster per frame on the
small test rigs (8 cameras at 1/8 scale)."""


def wait_until(condition: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Poll ``condition`` every 0.1 s; TimeoutError naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} did not happen within {timeout_s} s")
        time.sleep(0.1)


def body_sequence(
    n_frames: int, fps: float = FPS
) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
    """The simulated actor (arm-stretch) at frames 0..n-1: [(vertices (V, 3), faces (F, 3))]
    and the true joints (T, 20, 3), world metres."""
    rig = small_sim_rig(1, fps=fps)
    scene = SimScene(rig, SimOptions())
    meshes, joints = [], []
    for k in range(n_frames):
        truth = scene.ground_truth(k)
        meshes.append((np.asarray(truth.vertices, float), np.asarray(truth.faces, np.int64)))
        joints.append(truth.joints)
    return meshes, np.stack(joints)


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    lines = [f"v {x:.7g} {y:.7g} {z:.7g}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n", encoding="ascii")


def write_mesh_folder(
    folder: Path,
    meshes: list[tuple[np.ndarray, np.ndarray]],
    units: str = "m",
    up: str = "z",
    obj_every: int = 0,
) -> list[Path]:
    """World-metre meshes -> files in the given units and up axis (every ``obj_every``-th as
    OBJ, the others PLY), named so that name order is frame order."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, (vertices, faces) in enumerate(meshes):
        local = vertices @ Y_UP_TO_Z_UP if up == "y" else vertices  # inverse of to_world
        local = local / UNIT_TO_METRES[units]
        if obj_every and k % obj_every == obj_every - 1:
            path = folder / f"body_{k:04d}.obj"
            write_obj(path, local, faces)
        else:
            path = folder / f"body_{k:04d}.ply"
            write_ply(path, local, faces)
        paths.append(path)
    return paths


def small_rig(n_cameras: int = 8, scale: float = 0.125) -> RigConfig:
    return small_sim_rig(n_cameras=n_cameras, scale=scale, fps=FPS)


def record_capture(
    out: Path,
    n_frames: int,
    rig: RigConfig | None = None,
    faults: FaultConfig | None = None,
) -> RigConfig:
    """Record the arm-stretch action on a small simulated rig into ``out``."""
    rig = rig or small_rig()
    options = RigOptions(backend_options={"sim": SimOptions(faults=faults or FaultConfig())})
    writer = CaptureWriter(out, rig, fps=FPS, frames_planned=n_frames, action="arm-stretch")
    with Rig.from_config(rig, options) as live:
        run_capture(live, writer, n_frames, FPS)
    return rig


def empty_frame_set(capture_dir: Path, index: int) -> None:
    """Frame set ``index`` as the writer leaves it when every camera missed the trigger: the
    folder is there, with no image, and capture.json lists every camera as missing."""
    folder = capture_dir / "frames" / f"{index:06d}"
    for image in folder.iterdir():
        image.unlink()
    meta_path = capture_dir / "capture.json"
    meta = json.loads(meta_path.read_text())
    for entry in meta["frames"]:
        if entry["index"] == index:
            entry["missing"] = list(meta["cameras"])
            entry["timestamps_ns"], entry["frame_ids"] = {}, {}
    meta_path.write_text(json.dumps(meta))


def shift_person(
    capture_dir: Path, index: int, rig: RigConfig, offset: tuple[float, float, float]
) -> None:
    """Re-render frame set ``index`` with the actor moved by ``offset`` (world metres), e.g.
    half out of the capture volume."""
    from drivers.sim.render import SurfaceMesh

    scene = SimScene(rig, SimOptions())
    body = scene.posed(index)
    moved = SurfaceMesh(
        np.asarray(body.vertices) + np.asarray(offset), body.faces, body.texcoords, body.material
    )
    images = scene.renderer.render(moved, frame_index=index)
    folder = capture_dir / "frames" / f"{index:06d}"
    for cam_id, image in images.items():
        (folder / f"{cam_id}.png").write_bytes(encode_image(image, "png"))


def _mark_start(out_dir: str, index: int) -> None:
    started = Path(out_dir) / "started"
    started.mkdir(parents=True, exist_ok=True)
    (started / f"{index:06d}-{os.getpid()}").touch()


def started_by(out_dir: Path) -> dict[int, list[int]]:
    """frame index -> pids of the processes that started it (one entry per attempt)."""
    out: dict[int, list[int]] = {}
    for marker in sorted((out_dir / "started").glob("*-*")):
        index, pid = marker.name.split("-")
        out.setdefault(int(index), []).append(int(pid))
    return out


def marked_frame_task(
    capture_dir: str, index: int, out_dir: str, params: PipelineParams
) -> FrameOutcome:
    """The real frame task, after leaving a marker ``started/<index>-<pid>`` per attempt."""
    _mark_start(out_dir, index)
    return frame_task(capture_dir, index, out_dir, params)


def dying_task(source: str, index: int, out_dir: str, params: PipelineParams) -> FrameOutcome:
    """Frame 1 takes down every worker it runs on; the other frames succeed at once."""
    if index == 1:
        os._exit(17)
    return FrameOutcome(index=index, ok=True, joints=(), worker=str(os.getpid()))


def truth_mesh_task(
    capture_dir: str, index: int, out_dir: str, params: PipelineParams
) -> FrameOutcome:
    """The real mesh task on a simulated capture's true mesh ``meshes/<index>.ply`` (written
    just after the frame set, so it is waited for a little)."""
    path = Path(capture_dir) / "meshes" / f"{index:06d}.ply"
    for _ in range(100):
        if path.is_file():
            break
        time.sleep(0.05)
    return mesh_task(str(path), index, out_dir, params)


def truncate_image(capture_dir: Path, index: int, camera_id: str) -> None:
    """Cut a stored image short, as a transfer or disk that failed mid-write leaves it."""
    path = capture_dir / "frames" / f"{index:06d}" / f"{camera_id}.png"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
