"""POST /sequences: importing capture directories and mesh sequences; hostile archives."""

from __future__ import annotations

import io
import json
import tarfile
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from drivers.config import dump_rig
from stc_service.export.ply import ply_bytes
from tests.rigs import small_sim_rig
from tests.test_api_helpers import UPLOAD, make_app, service

CAMERAS = ("cam00", "cam12")


@pytest.fixture
def app(tmp_path: Path) -> FastAPI:
    return make_app(tmp_path, max_upload_mb=2.0)


@pytest.fixture
def client(app: FastAPI) -> Iterator[TestClient]:
    with TestClient(app) as c:
        yield c


def _png(rng: np.random.Generator, shape: tuple[int, int] = (68, 128)) -> bytes:
    ok, data = cv2.imencode(".png", rng.integers(0, 255, (*shape, 3), dtype=np.uint8))
    assert ok
    return data.tobytes()


def _capture_files(rng: np.random.Generator, n_frames: int = 3) -> dict[str, bytes]:
    """A recorded capture directory (``drivers.recording`` format) as name -> bytes."""
    rig = small_sim_rig(n_cameras=2, scale=0.0625)
    rig = rig.model_copy(
        update={
            "cameras": tuple(
                c.model_copy(update={"id": cid})
                for c, cid in zip(rig.cameras, CAMERAS, strict=True)
            )
        }
    )
    files: dict[str, bytes] = {}
    with tempfile.TemporaryDirectory() as tmp:
        dump_rig(rig, Path(tmp) / "rig.yaml")
        files["take/rig.yaml"] = (Path(tmp) / "rig.yaml").read_bytes()
    files["take/capture.json"] = json.dumps(
        {"fps": 24.0, "action": "walk", "frame_count": n_frames}
    ).encode()
    for k in range(n_frames):
        for cam in CAMERAS:
            files[f"take/frames/{k:06d}/{cam}.png"] = _png(rng)
    return files


def _tar(files: dict[str, bytes], mode: str = "w:gz") -> bytes:
    out = io.BytesIO()
    with tarfile.open(fileobj=out, mode=mode) as tf:  # type: ignore[call-overload]
        for name, data in files.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tf.addfile(info, io.BytesIO(data))
    return out.getvalue()


def _zip(files: dict[str, bytes]) -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return out.getvalue()


def _box(size: float) -> tuple[np.ndarray, np.ndarray]:
    """A ``size`` x ``size`` x ``2 size`` box from the origin: vertices (8, 3), faces (12, 3)."""
    import open3d as o3d

    box = o3d.geometry.TriangleMesh.create_box(width=size, height=size, depth=2 * size)
    return np.asarray(box.vertices), np.asarray(box.triangles)


def _obj(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    lines = [f"v {x} {y} {z}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return ("\n".join(lines) + "\n").encode()


def _snapshot_outside(tmp_path: Path, data_dir: Path) -> set[Path]:
    return {p for p in tmp_path.rglob("*") if data_dir not in p.parents and p != data_dir}


def test_import_capture_directory(client: TestClient, app: FastAPI) -> None:
    files = _capture_files(np.random.default_rng(5))
    response = client.post("/sequences", content=_tar(files), headers=UPLOAD)
    assert response.status_code == 201, response.text
    body = response.json()
    assert body["kind"] == "imported_capture" and body["frames"] == 3 and body["fps"] == 24.0
    assert body["status"] == "captured"
    sid = body["sequence_id"]
    image = client.get(f"/sequences/{sid}/frames/1/images/cam12")
    assert image.status_code == 200 and image.content == files["take/frames/000001/cam12.png"]
    seq = client.get(f"/sequences/{sid}").json()
    assert seq["action"] == "walk" and seq["frames_captured"] == 3
    assert not any(service(app).store.files.tmp_root.iterdir())


def test_import_mesh_sequence_converts_units_and_up_axis(client: TestClient) -> None:
    vertices, faces = _box(10.0)  # centimetres, y up
    files = {f"meshes/{k:03d}.ply": ply_bytes(vertices + [k, 0, 0], faces) for k in range(2)}
    files["meshes/002.obj"] = _obj(vertices + [2, 0, 0], faces)
    response = client.post("/sequences?fps=25&up=y&units=cm", content=_zip(files), headers=UPLOAD)
    assert response.status_code == 201, response.text
    body = response.json()
    assert body["kind"] == "imported_meshes" and body["frames"] == 3 and body["fps"] == 25.0
    sid = body["sequence_id"]
    import open3d as o3d

    for k in range(3):
        ply = client.get(f"/sequences/{sid}/frames/{k}/mesh")
        assert ply.status_code == 200 and ply.content.startswith(b"ply\n")
        path = Path(f"/tmp/stc-test-mesh-{sid}-{k}.ply")
        path.write_bytes(ply.content)
        mesh = o3d.io.read_triangle_mesh(str(path))
        path.unlink()
        got = np.asarray(mesh.vertices)
        # (x, y, z) cm y-up -> (x, -z, y) m z-up
        source = vertices + [k, 0, 0]
        expected = np.stack([source[:, 0], -source[:, 2], source[:, 1]], axis=1) * 0.01
        np.testing.assert_allclose(np.sort(got, axis=0), np.sort(expected, axis=0), atol=1e-6)
        assert got[:, 2].max() == pytest.approx(0.10, abs=1e-6)  # 10 cm tall along +y -> +z
    assert client.get(f"/sequences/{sid}/frames/3/mesh").status_code == 404


def _tar_with(member: tarfile.TarInfo, data: bytes = b"") -> bytes:
    base = _capture_files(np.random.default_rng(0), n_frames=1)
    out = io.BytesIO()
    with tarfile.open(fileobj=out, mode="w") as tf:
        for name, content in base.items():
            info = tarfile.TarInfo(name)
            info.size = len(content)
            tf.addfile(info, io.BytesIO(content))
        member.size = len(data) if member.isreg() else 0
        tf.addfile(member, io.BytesIO(data) if member.isreg() else None)
    return out.getvalue()


def _named(name: str) -> tarfile.TarInfo:
    return tarfile.TarInfo(name)


def _symlink(name: str, target: str) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type, info.linkname = tarfile.SYMTYPE, target
    return info


def _hardlink(name: str, target: str) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type, info.linkname = tarfile.LNKTYPE, target
    return info


def _device(name: str) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type = tarfile.CHRTYPE
    return info


def _zip_symlink() -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as zf:
        info = zipfile.ZipInfo("take/link")
        info.external_attr = 0o120777 << 16
        zf.writestr(info, "/etc/passwd")
    return out.getvalue()


def _zip_bomb() -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("take/zeros.ply", b"\0" * (8 << 20))  # 8 MiB from ~8 KiB
    return out.getvalue()


def _bad_png_capture() -> bytes:
    files = _capture_files(np.random.default_rng(1), n_frames=1)
    files["take/frames/000000/cam00.png"] = b"#!/bin/sh\necho not an image\n"
    return _tar(files)


def _unknown_camera_capture() -> bytes:
    files = _capture_files(np.random.default_rng(1), n_frames=1)
    files["take/frames/000000/intruder.png"] = files["take/frames/000000/cam00.png"]
    return _tar(files)


HOSTILE: dict[str, tuple[Callable[[], bytes], int, str]] = {
    "dot-dot path": (lambda: _tar_with(_named("take/../../evil.txt"), b"pwned"), 422, ".."),
    "absolute path": (lambda: _tar_with(_named("/tmp/stc-evil.txt"), b"pwned"), 422, "absolute"),
    "symlink": (lambda: _tar_with(_symlink("take/frames/link", "/etc")), 422, "links"),
    "hardlink": (lambda: _tar_with(_hardlink("take/hard", "/etc/passwd")), 422, "links"),
    "device": (lambda: _tar_with(_device("take/dev")), 422, "regular files"),
    "zip dot-dot": (lambda: _zip({"../evil.txt": b"pwned"}), 422, ".."),
    "zip symlink": (_zip_symlink, 422, "links"),
    "zip bomb": (_zip_bomb, 422, "unpacks to more"),
    "not an archive": (lambda: b"GIF89a" + bytes(100), 415, "not a tar"),
    "neither format": (lambda: _tar({"notes/readme.txt": b"hello"}), 422, "neither"),
    "fake image": (_bad_png_capture, 422, "cannot be decoded"),
    "unknown camera": (_unknown_camera_capture, 422, "not in rig.yaml"),
    "bad rig": (
        lambda: _tar({"take/rig.yaml": b"cameras: 3\n", "take/capture.json": b"{}"}),
        422,
        "rig.yaml",
    ),
    "empty body": (lambda: b"", 422, "empty"),
}


@pytest.mark.parametrize("case", list(HOSTILE))
def test_hostile_or_invalid_uploads_are_refused_and_leave_nothing(
    case: str, client: TestClient, app: FastAPI, tmp_path: Path
) -> None:
    make, code, reason = HOSTILE[case]
    payload = make()
    data_dir = service(app).store.files.data_dir
    before = _snapshot_outside(tmp_path, data_dir)
    response = client.post("/sequences", content=payload, headers=UPLOAD)
    assert response.status_code == code, response.text
    assert reason in response.json()["detail"]
    assert _snapshot_outside(tmp_path, data_dir) == before
    assert not Path("/tmp/stc-evil.txt").exists() and not (tmp_path / "evil.txt").exists()
    files = service(app).store.files
    assert not any(files.tmp_root.iterdir()), "temporary upload files were left behind"
    assert not any(files.sequences_root.iterdir()), "something was kept"
    assert client.get("/sequences").json()["total"] == 0


def test_oversized_uploads_are_413_with_or_without_content_length(
    client: TestClient, app: FastAPI
) -> None:
    big = bytes(3 << 20)  # the limit is 2 MiB
    declared = client.post("/sequences", content=big, headers=UPLOAD)
    assert declared.status_code == 413 and "limit" in declared.json()["detail"]

    def chunks() -> Iterator[bytes]:  # chunked transfer: the size is only known by reading
        for _ in range(12):
            yield bytes(256 << 10)

    streamed = client.post("/sequences", content=chunks(), headers=UPLOAD)
    assert streamed.status_code == 413
    files = service(app).store.files
    assert not any(files.tmp_root.iterdir()) and not any(files.sequences_root.iterdir())
