"""Hostile archives cost the server little and are refused with a reason: lying PLY headers,
oversized members, colliding or overlong names, content that only looks right; the
unpacking runs in a limited child process; storage failures are 507, not 500."""

from __future__ import annotations

import gzip
import io
import json
import shutil
import tarfile
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import psutil
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from stc_service.api.import_sandbox import ImportLimits, prepare_in_sandbox
from stc_service.api.uploads import UploadRejectedError
from stc_service.export.ply import ply_bytes
from tests.test_api_helpers import UPLOAD, make_app, service
from tests.test_api_uploads import _capture_files, _png, _tar, _zip

pytestmark = pytest.mark.security


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory) -> FastAPI:
    return make_app(tmp_path_factory.mktemp("uploads"), max_upload_mb=1.0)


@pytest.fixture(scope="module")
def client(app: FastAPI) -> Iterator[TestClient]:
    with TestClient(app) as c:
        yield c


def _lying_ply() -> bytes:
    """299 bytes that declare 50 million vertices."""
    header = (
        b"ply\nformat binary_little_endian 1.0\nelement vertex 50000000\n"
        b"property float x\nproperty float y\nproperty float z\n"
        b"element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    return header + bytes(299 - len(header))


def _big_member_tar_gz() -> bytes:
    """A tar.gz whose first member unpacks to 64 MiB of zeros (the budget is 20 MiB)."""
    out = io.BytesIO()
    with (
        gzip.GzipFile(fileobj=out, mode="wb", compresslevel=1) as gz,
        tarfile.open(fileobj=gz, mode="w") as tf,  # type: ignore[call-overload]
    ):
        info = tarfile.TarInfo("take/big.bin")
        info.size = 64 << 20
        tf.addfile(info, io.BytesIO(bytes(info.size)))
        small = tarfile.TarInfo("take/after.txt")
        small.size = 2
        tf.addfile(small, io.BytesIO(b"hi"))
    return out.getvalue()


def _with(change: Callable[[dict[str, bytes]], None]) -> Callable[[], bytes]:
    def make() -> bytes:
        files = _capture_files(np.random.default_rng(3), n_frames=2)
        change(files)
        return _tar(files)

    return make


def _lying_npy(files: dict[str, bytes]) -> None:
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "|u1", "fortran_order": False, "shape": (100000, 100000, 3)}
    )
    files["take/frames/000000/cam00.npy"] = header.getvalue() + bytes(64)
    del files["take/frames/000000/cam00.png"]


def _corrupt_png(files: dict[str, bytes]) -> None:
    good = files["take/frames/000001/cam12.png"]
    files["take/frames/000001/cam12.png"] = good[:60] + bytes(len(good) - 60)


def _wrong_size_png(files: dict[str, bytes]) -> None:
    files["take/frames/000000/cam00.png"] = _png(np.random.default_rng(1), (20, 30))


def _set_meta(**values: object) -> Callable[[dict[str, bytes]], None]:
    def change(files: dict[str, bytes]) -> None:
        meta = json.loads(files["take/capture.json"])
        files["take/capture.json"] = json.dumps({**meta, **values}).encode()

    return change


def _set(name: str, data: bytes) -> Callable[[dict[str, bytes]], None]:
    def change(files: dict[str, bytes]) -> None:
        files[name] = data

    return change


HOSTILE: dict[str, tuple[Callable[[], bytes], str]] = {
    "lying PLY header": (lambda: _tar({"m/000.ply": _lying_ply()}), "declares"),
    "oversized first member": (_big_member_tar_gz, "'take/big.bin'"),
    "zip file and folder collide": (lambda: _zip({"x": b"1", "x/y.ply": b"2"}), "collides"),
    "zip overlong name": (lambda: _zip({"a" * 300 + ".ply": b"1"}), "longer than"),
    "lying npy header": (_with(_lying_npy), "not a readable .npy"),
    "corrupt PNG body": (_with(_corrupt_png), "cannot be decoded"),
    "image of the wrong size": (_with(_wrong_size_png), "the image is 30x20"),
    "garbage ground truth": (
        _with(_set("take/ground_truth.json", b'{"frames": 7}')),
        "ground_truth.json",
    ),
    "action that POST /capture refuses": (_with(_set_meta(action="../../etc")), "'action'"),
    "fps 1e-300": (_with(_set_meta(fps=1e-300)), "'fps'"),
    "unknown extra file": (_with(_set("take/run.sh", b"rm -rf /")), "'run.sh'"),
}


def test_hostile_archives_are_refused_cheaply(client: TestClient, app: FastAPI) -> None:
    files = service(app).store.files
    root = files.data_dir.parent

    def outside() -> set[Path]:
        return {p for p in root.rglob("*") if files.data_dir not in (p, *p.parents)}

    before = outside()
    process = psutil.Process()
    client.post("/sequences", content=HOSTILE["lying PLY header"][0](), headers=UPLOAD)
    rss_before = process.memory_info().rss
    for case, (make, reason) in HOSTILE.items():
        reply = client.post("/sequences", content=make(), headers=UPLOAD)
        assert reply.status_code == 422, (case, reply.text)
        assert reason in reply.json()["detail"], (case, reply.json())
        assert str(files.data_dir) not in reply.text, case
    growth = process.memory_info().rss - rss_before
    assert growth < 50 * 2**20, f"the server grew {growth / 2**20:.0f} MiB"
    assert client.get("/sequences").json()["total"] == 0
    assert not any(files.tmp_root.iterdir()) and not any(files.sequences_root.iterdir())
    assert outside() == before  # nothing was written outside the data directory
    # the same content, honest, is accepted
    honest = client.post(
        "/sequences", content=_tar(_capture_files(np.random.default_rng(3))), headers=UPLOAD
    )
    assert honest.status_code == 201, honest.text


def _grid_mesh(n: int) -> bytes:
    """An n x n vertex grid, 2 (n-1)^2 triangles, as PLY bytes."""
    u, v = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    vertices = np.stack([u.ravel(), v.ravel(), np.zeros(n * n)], axis=1) * 1e-3
    corner = (u[:-1, :-1] * n + v[:-1, :-1]).ravel()
    faces = np.concatenate(
        [
            np.stack([corner, corner + n, corner + 1], 1),
            np.stack([corner + 1, corner + n, corner + n + 1], 1),
        ]
    )
    return ply_bytes(vertices, faces)


def test_the_unpacking_child_is_limited_in_time_and_memory(tmp_path: Path) -> None:
    mesh = ply_bytes(np.eye(3), np.array([[0, 1, 2]]))
    # The limited imports read a mesh of 160 000 vertices: reading it needs several MiB of
    # new address space and far more than a millisecond, whatever the allocator kept free
    # (with a one-triangle mesh, one CI run saw a limited import succeed).
    big = _grid_mesh(400)
    for limits, reason in (
        (ImportLimits(seconds=0.001), "longer than"),
        (ImportLimits(memory_bytes=64 << 20), "more memory"),
    ):
        work = tmp_path / f"work-{limits.seconds}"
        work.mkdir()
        (work / "upload").write_bytes(_tar({"m/000.ply": big}))
        with pytest.raises(UploadRejectedError, match=reason):
            prepare_in_sandbox(work / "upload", work, "z", "m", limits)
    work = tmp_path / "work-ok"
    work.mkdir()
    (work / "upload").write_bytes(_tar({"m/000.ply": mesh}))
    prepared = prepare_in_sandbox(work / "upload", work, "z", "m", ImportLimits())
    assert prepared.kind == "meshes" and prepared.n_frames == 1
    # the child stopped at the deadline is gone (killed and reaped by the forkserver)
    servers = [p for p in psutil.Process().children() if "forkserver" in " ".join(p.cmdline())]
    assert servers and all(not s.children() for s in servers)


def test_storage_failures_are_507_with_the_fix(tmp_path: Path) -> None:
    app = make_app(tmp_path)
    with TestClient(app) as client:
        tmp_root = service(app).store.files.tmp_root
        shutil.rmtree(tmp_root)
        tmp_root.write_text("in the way")  # data/tmp is a file
        reply = client.post("/sequences", content=_tar({"m/000.ply": b"x"}), headers=UPLOAD)
        assert reply.status_code == 507, reply.text
        assert "STC_DATA_DIR" in reply.json()["detail"]
        assert str(tmp_path) not in reply.text
