"""A short simulated take at a given scale, rendered once into a cache directory.

Rendering is not part of the per-frame path, so ``bench_fullres.py`` renders its take once
(``/tmp/stc-fullres-cache/scale-<s>/``) and then only decodes the stored files. Each frame
is kept in the two lossless capture formats ``drivers/recording.py`` writes (PNG at
compression 1 and raw ``.npy``), with the clean plates, the true mesh and the true joints.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.recording import encode_image, read_image

REPO = Path(__file__).resolve().parent.parent
DEFAULT_ROOT = Path("/tmp/stc-fullres-cache")
TAKE: tuple[tuple[str, float], ...] = (
    ("arm-stretch", 1.0),
    ("walk", 0.3),
    ("squat", 1.5),
    ("arm-stretch", 0.0),
)
"""(action, seconds) of each frame of the take: arms out, a stride, a crouch, arms down."""


@dataclass(frozen=True)
class CachedFrame:
    """One rendered frame set on disk.

    folder : the frame's folder (``<camera_id>.png`` and ``<camera_id>.npy``)
    true_vertices : (V, 3) float, true_faces : (F, 3) int, the posed mesh (world metres)
    true_joints : (20, 3) float, the simulator's joints (``JOINT_NAMES`` order)
    """

    name: str
    folder: Path
    true_vertices: np.ndarray
    true_faces: np.ndarray
    true_joints: np.ndarray


def cache_dir(root: Path, scale: float) -> Path:
    return root / f"scale-{scale:g}"


def render_take(root: Path, scale: float, n_frames: int, seed: int = 0) -> list[CachedFrame]:
    """Render (or reuse) the first ``n_frames`` of ``TAKE`` at ``scale`` under ``root``."""
    from drivers.config import load_rig
    from drivers.sim.actions import make_action
    from drivers.sim.body import BODY_SHAPES, BodyModel, load_body_asset
    from drivers.sim.render import Renderer, SurfaceMesh

    folder = cache_dir(root, scale)
    rig = load_rig(REPO / "rig_config" / "sim-50.yaml", render_scale=scale)
    body = BodyModel(load_body_asset(), BODY_SHAPES["default"])
    renderer: Renderer | None = None
    frames = []
    for k, (action, t) in enumerate(TAKE[:n_frames]):
        frame_dir = folder / f"{k:06d}"
        posed = body.pose(make_action(action, body).pose_at(t))
        done = frame_dir / "done"
        if not done.is_file():
            start = time.perf_counter()
            if renderer is None:
                renderer = Renderer(rig.cameras, seed=seed)
                plates = folder / "background"
                plates.mkdir(parents=True, exist_ok=True)
                for cam in rig.cameras:
                    plate = renderer.clean_plate(cam.id)
                    (plates / f"{cam.id}.png").write_bytes(encode_image(plate, "png"))
                    (plates / f"{cam.id}.npy").write_bytes(encode_image(plate, "npy"))
            mesh = SurfaceMesh(posed.vertices, posed.faces, posed.texcoords, posed.material)
            images = renderer.render(mesh, k)
            frame_dir.mkdir(parents=True, exist_ok=True)
            for cam_id, image in images.items():
                (frame_dir / f"{cam_id}.png").write_bytes(encode_image(image, "png"))
                (frame_dir / f"{cam_id}.npy").write_bytes(encode_image(image, "npy"))
            done.write_text("ok\n")
            print(f"  rendered frame {k} at scale {scale:g}: {time.perf_counter() - start:.1f} s")
        frames.append(
            CachedFrame(
                name=f"{action}@{t:.1f}s",
                folder=frame_dir,
                true_vertices=np.asarray(posed.vertices, dtype=np.float64),
                true_faces=np.asarray(posed.faces, dtype=np.int64),
                true_joints=np.asarray(posed.joints, dtype=np.float64),
            )
        )
    return frames


def read_views(folder: Path, suffix: str) -> dict[str, np.ndarray]:
    """Camera id -> image of every ``*<suffix>`` file in ``folder`` (decoded as a capture is)."""
    return {path.stem: read_image(path) for path in sorted(folder.glob(f"*{suffix}"))}


def plates_of(root: Path, scale: float, suffix: str) -> dict[str, np.ndarray]:
    return read_views(cache_dir(root, scale) / "background", suffix)


def iter_names(frames: list[CachedFrame]) -> Iterator[str]:
    yield from (f.name for f in frames)


def as_capture(
    root: Path, scale: float, frames: list[CachedFrame], out: Path, suffix: str, repeat: int = 1
) -> Path:
    """A recorded capture directory (``drivers/recording.py`` layout) of the cached take in
    one format (``.png`` or ``.npy``), the frames ``repeat`` times over; files are hard
    links into the cache (no copies of 300 MB frame sets)."""
    import os

    from drivers.config import dump_rig, load_rig
    from drivers.recording import CaptureLayout, FrameRecord, IndexWriter

    rig = load_rig(REPO / "rig_config" / "sim-50.yaml", render_scale=scale)
    layout = CaptureLayout(out)
    out.mkdir(parents=True, exist_ok=True)
    dump_rig(rig, layout.rig_path)
    layout.background_dir.mkdir(parents=True, exist_ok=True)
    for plate in sorted((cache_dir(root, scale) / "background").glob(f"*{suffix}")):
        os.link(plate, layout.background_dir / plate.name)
    cameras = [c.id for c in rig.cameras]
    n = len(frames) * repeat
    index = IndexWriter(
        out,
        {
            "action": "cached take",
            "notes": "",
            "source": "sim",
            "fps": 30.0,
            "frames_planned": n,
            "cameras": cameras,
        },
    )
    for k in range(n):
        folder = layout.frame_dir(k)
        folder.mkdir(parents=True)
        for image in sorted(frames[k % len(frames)].folder.glob(f"*{suffix}")):
            os.link(image, folder / image.name)
        stamps = {c: int(k * 1e9 / 30.0) for c in cameras}
        index.append(
            FrameRecord(index=k, timestamps_ns=stamps, frame_ids=dict.fromkeys(cameras, k))
        )
    import json

    layout.summary_path.write_text(json.dumps(index.finish("complete")), encoding="utf-8")
    return out
