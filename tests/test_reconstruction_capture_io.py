"""Reading a recorded capture directory into reconstruction's arrays, and reconstructing
a frame set straight from disk."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from drivers.config import CameraConfig, RigConfig, dump_rig
from drivers.recording import CaptureFormatError
from stc_service.jobs.capture_io import Capture, CaptureFrame, open_capture
from stc_service.reconstruction.errors import FailureReason, ReconstructionError
from stc_service.reconstruction.pipeline import FrameMesh, ReconstructionParams, reconstruct_frame

WIDTH, HEIGHT, FOCAL = 240, 180, 230.0
CENTER, RADIUS = np.array([0.05, 0.0, 0.9]), 0.3


def _camera(k: int, n: int) -> CameraConfig:
    angle = 2 * np.pi * k / n
    center = np.array([3.0 * np.cos(angle), 3.0 * np.sin(angle), (0.6, 1.5, 2.4)[k % 3]])
    forward = np.array([0.0, 0.0, 0.9]) - center
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    R = np.stack([right, np.cross(forward, right), forward])
    K = ((FOCAL, 0.0, WIDTH / 2), (0.0, FOCAL, HEIGHT / 2), (0.0, 0.0, 1.0))
    return CameraConfig(
        id=f"c{k:02d}",
        backend="replay",
        width=WIDTH,
        height=HEIGHT,
        K=K,
        dist=(-0.05, 0.01, 0.0, 0.0, 0.0),
        R=tuple(map(tuple, R)),
        t=tuple(-R @ center),
    )


def _sphere_mask(cam: CameraConfig) -> np.ndarray:
    cols, rows = np.meshgrid(np.arange(WIDTH, dtype=np.float64), np.arange(HEIGHT))
    pixels = np.column_stack([cols.ravel(), rows.ravel()]).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(pixels, cam.K_array, cam.dist_array).reshape(-1, 2)
    rays = np.column_stack([xy, np.ones(len(xy))]) @ cam.R_array
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    oc = cam.center - CENTER
    b = rays @ oc
    return (b * b - (oc @ oc - RADIUS**2) > 0).reshape(HEIGHT, WIDTH)


def _write_png(path: Path, rgb: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 16-camera capture of a red ball, two frame sets; in frame 1 camera c03 is missing
    (recorded) and c04 has no file."""
    root = tmp_path_factory.mktemp("capture")
    rng = np.random.default_rng(5)
    cameras = tuple(_camera(k, 16) for k in range(16))
    dump_rig(RigConfig(name="ball", cameras=cameras), root / "rig.yaml")
    frames = []
    for index in (0, 1):
        missing = ["c03"] if index else []
        for cam in cameras:
            plate = np.clip(rng.normal(120, 12, (HEIGHT, WIDTH, 1)) + [0, 5, 15], 0, 255)
            if index == 0:
                _write_png(root / "background" / f"{cam.id}.png", plate.astype(np.uint8))
            if cam.id in missing or (index == 1 and cam.id == "c04"):
                continue
            image = cv2.imread(str(root / "background" / f"{cam.id}.png"))[:, :, ::-1].copy()
            image[_sphere_mask(cam)] = (200, 40, 30)
            noisy = np.clip(image + rng.normal(0, 2, image.shape), 0, 255).astype(np.uint8)
            _write_png(root / "frames" / f"{index:06d}" / f"{cam.id}.png", noisy)
        frames.append({"index": index, "missing": missing})
    (root / "capture.json").write_text(json.dumps({"fps": 10.0, "frames": frames}))
    return root


def _reconstruct(frame: CaptureFrame) -> FrameMesh:
    params = frame.params_for(ReconstructionParams(refine=None))
    return reconstruct_frame(frame.images, frame.backgrounds, frame.cameras, params)


def test_frames_cameras_and_missing_views_are_read(capture: Path) -> None:
    cap = Capture(capture)
    assert cap.frame_indices == (0, 1) and cap.fps == 10.0
    frame = cap.frame(1)
    assert len(frame.cameras) == 16 and len(frame.images) == 14
    assert set(frame.missing) == {"c03", "c04"}
    assert frame.images["c00"].shape == (HEIGHT, WIDTH, 3)
    # RGB order survives the file: the ball is red
    ball = frame.images["c00"][_sphere_mask(_camera(0, 16))]
    assert ball[:, 0].mean() > 150 and ball[:, 2].mean() < 80
    assert np.allclose(frame.facing, (0.0, 1.0, 0.0))


def test_reconstruct_a_frame_set_from_disk(capture: Path) -> None:
    frame = open_capture(capture).frame(1)
    assert open_capture(capture) is open_capture(capture)  # opened once per take
    result = _reconstruct(frame)
    radial = np.linalg.norm(result.vertices - CENTER, axis=1)
    assert np.abs(radial - RADIUS).mean() < 0.006
    assert result.stats.watertight and set(result.stats.views_missing) == {"c03", "c04"}


def test_npy_jpg_and_rescaled_images(capture: Path, tmp_path: Path) -> None:
    root = tmp_path / "copy"
    cap = Capture(capture)
    root.mkdir()
    dump_rig(cap.rig, root / "rig.yaml")
    (root / "capture.json").write_text((capture / "capture.json").read_text())
    frame = cap.frame(0)
    for k, (cam_id, image) in enumerate(frame.images.items()):
        folder = root / "frames" / "000000"
        folder.mkdir(parents=True, exist_ok=True)
        half = cv2.resize(image, (WIDTH // 2, HEIGHT // 2), interpolation=cv2.INTER_AREA)
        if k % 2:
            np.save(folder / f"{cam_id}.npy", half)
        else:
            cv2.imwrite(str(folder / f"{cam_id}.jpg"), half[:, :, ::-1])
        plate = cv2.resize(frame.backgrounds[cam_id], (WIDTH // 2, HEIGHT // 2))
        _write_png(root / "background" / f"{cam_id}.png", plate)
    small = Capture(root).frame(0)
    assert all(img.shape == (HEIGHT // 2, WIDTH // 2, 3) for img in small.images.values())
    cam = small.cameras[0]
    assert (cam.width, cam.height) == (WIDTH // 2, HEIGHT // 2)
    assert cam.K[0, 0] == pytest.approx(FOCAL / 2)


def test_a_damaged_file_is_a_typed_frame_error_or_skipped(capture: Path, tmp_path: Path) -> None:
    root = tmp_path / "damaged"
    root.mkdir()
    for name in ("rig.yaml", "capture.json"):
        (root / name).write_bytes((capture / name).read_bytes())
    for folder in ("background", "frames/000000"):
        (root / folder).mkdir(parents=True)
        for path in (capture / folder).iterdir():
            (root / folder / path.name).write_bytes(path.read_bytes())
    damaged = root / "frames" / "000000" / "c05.png"
    damaged.write_bytes(damaged.read_bytes()[:200])  # truncated mid-stream
    with pytest.raises(ReconstructionError, match="c05.png") as info:
        Capture(root).frame(0)
    assert info.value.reason is FailureReason.CORRUPTED_IMAGE
    frame = Capture(root).frame(0, on_unreadable="skip")
    assert "c05" in frame.unreadable and "c05" not in frame.images


def test_not_a_capture_and_absent_frames(capture: Path, tmp_path: Path) -> None:
    with pytest.raises(CaptureFormatError, match="rig.yaml"):
        Capture(tmp_path)
    with pytest.raises(ReconstructionError) as info:
        Capture(capture).frame(7)
    assert info.value.reason is FailureReason.EMPTY_FRAME_SET


def test_the_capture_volume_reaches_reconstruction(capture: Path) -> None:
    frame = Capture(capture).frame(0)
    narrow = replace(frame, volume=replace(frame.volume, hi=(0.1, 1.0, 2.3)))
    with pytest.raises(ReconstructionError) as info:
        _reconstruct(narrow)
    assert info.value.reason is FailureReason.OUTSIDE_VOLUME
