"""Importing an uploaded archive (tar or zip) as a sequence, safely.

The body is streamed to a file under ``<data_dir>/tmp`` with a size limit, every member
is checked before anything is unpacked (no absolute paths, no ``..``, no symbolic or
hard links, no devices, a bounded unpacked size), members are written one by one into a
fresh temporary folder, and the content is recognised and validated there. Only then is
it moved into the sequence's folder; on any failure the temporary folder is removed.
"""

from __future__ import annotations

import shutil
import stat
import tarfile
import zipfile
import zlib
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import IO, Literal

import numpy as np

from drivers.config import RigConfigError, load_rig
from drivers.recording import (
    FRAME_DIR_PATTERN,
    IMAGE_SUFFIXES,
    CaptureFormatError,
    CaptureLayout,
    iter_frame_dirs,
    read_index,
)
from stc_service.store.files import CAMERA_ID_PATTERN

MAX_MEMBERS = 200_000
UNPACK_RATIO_LIMIT = 20
"""Unpacked bytes may be at most this many times the archive size (zip-bomb guard)."""
MESH_SUFFIXES = (".ply", ".obj")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
JPEG_MAGIC = b"\xff\xd8\xff"
NPY_MAGIC = b"\x93NUMPY"

Up = Literal["z", "y"]
Units = Literal["m", "dm", "cm", "mm"]
UNIT_SCALE = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001}


class UploadRejectedError(ValueError):
    """The upload cannot be imported; the message says why (a 422 for the client)."""


class UploadTooLargeError(UploadRejectedError):
    """More bytes than the configured limit (a 413)."""


class NotAnArchiveError(UploadRejectedError):
    """Neither a tar nor a zip archive (a 415)."""


async def receive_upload(chunks: AsyncIterator[bytes], dest: Path, max_bytes: int) -> int:
    """Write the streamed body to ``dest``; stop with :class:`UploadTooLargeError` at the limit."""
    size = 0
    with dest.open("wb") as out:
        async for chunk in chunks:
            size += len(chunk)
            if size > max_bytes:
                raise UploadTooLargeError(
                    f"the upload is larger than the limit of {max_bytes / 2**20:.0f} MiB "
                    "(STC_MAX_UPLOAD_MB)"
                )
            out.write(chunk)
    if size == 0:
        raise UploadRejectedError("the request body is empty; send the archive as the body")
    return size


def safe_member_path(name: str) -> PurePosixPath:
    """The relative path of an archive member, or :class:`UploadRejectedError`."""
    if "\x00" in name or "\\" in name:
        raise UploadRejectedError(f"archive member {name!r}: invalid characters in the name")
    path = PurePosixPath(name)
    if path.is_absolute() or (path.parts and ":" in path.parts[0]):
        raise UploadRejectedError(f"archive member {name!r}: absolute paths are not allowed")
    parts = [p for p in path.parts if p not in ("", ".")]
    if not parts:
        raise UploadRejectedError(f"archive member {name!r}: empty name")
    if ".." in parts:
        raise UploadRejectedError(f"archive member {name!r}: '..' in a path is not allowed")
    return PurePosixPath(*parts)


@dataclass(frozen=True)
class _Member:
    path: PurePosixPath
    is_dir: bool
    size: int


def _tar_members(archive: tarfile.TarFile) -> Iterator[tuple[_Member, tarfile.TarInfo]]:
    for info in archive:
        if info.issym() or info.islnk():
            raise UploadRejectedError(f"archive member {info.name!r}: links are not allowed")
        if not (info.isreg() or info.isdir()):
            raise UploadRejectedError(
                f"archive member {info.name!r}: only regular files and folders are allowed"
            )
        yield _Member(safe_member_path(info.name), info.isdir(), info.size), info


def _zip_members(archive: zipfile.ZipFile) -> Iterator[tuple[_Member, zipfile.ZipInfo]]:
    for info in archive.infolist():
        mode = info.external_attr >> 16  # Unix mode, where the zip tool recorded one
        if stat.S_ISLNK(mode):
            raise UploadRejectedError(f"archive member {info.filename!r}: links are not allowed")
        if stat.S_IFMT(mode) and not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
            raise UploadRejectedError(
                f"archive member {info.filename!r}: only regular files and folders are allowed"
            )
        if info.flag_bits & 0x1:
            raise UploadRejectedError(f"archive member {info.filename!r}: encrypted entries")
        yield _Member(safe_member_path(info.filename), info.is_dir(), info.file_size), info


def _copy_limited(src: IO[bytes], dest: Path, limit: int) -> int:
    written = 0
    with dest.open("xb") as out:
        while chunk := src.read(1 << 20):
            written += len(chunk)
            if written > limit:
                raise UploadRejectedError("the archive unpacks to more than its limit")
            out.write(chunk)
    return written


def unpack_archive(archive_path: Path, dest: Path) -> None:
    """Unpack a tar (optionally compressed) or zip archive into the empty folder ``dest``."""
    budget = max(archive_path.stat().st_size * UNPACK_RATIO_LIMIT, 1 << 20)
    dest_root = dest.resolve()

    def target(member: _Member) -> Path:
        out = (dest_root / member.path).resolve()
        if dest_root not in out.parents and out != dest_root:
            raise UploadRejectedError(f"archive member {str(member.path)!r} leaves the folder")
        return out

    used = 0

    def place(member: _Member, reader: IO[bytes] | None) -> None:
        nonlocal used
        out = target(member)
        if member.is_dir:
            out.mkdir(parents=True, exist_ok=True)
            return
        out.parent.mkdir(parents=True, exist_ok=True)
        if out.exists():
            raise UploadRejectedError(f"archive member {str(member.path)!r} appears twice")
        if reader is None:
            raise UploadRejectedError(f"archive member {str(member.path)!r} cannot be read")
        used += _copy_limited(reader, out, budget - used)

    if zipfile.is_zipfile(archive_path):
        try:
            with zipfile.ZipFile(archive_path) as zf:
                members = list(_zip_members(zf))
                _check_totals([m for m, _ in members], budget)
                for member, info in members:
                    if member.is_dir:
                        place(member, None)
                        continue
                    with zf.open(info) as reader:
                        place(member, reader)
        except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError) as exc:
            raise UploadRejectedError(f"the archive is damaged: {exc}") from None
        return
    try:
        tf = tarfile.open(archive_path, mode="r:*")  # noqa: SIM115 - closed by the with below
    except (tarfile.TarError, OSError, EOFError):
        raise NotAnArchiveError(
            "the body is not a tar (.tar, .tar.gz, .tar.xz, .tar.bz2) or zip archive"
        ) from None
    try:
        with tf:
            members_t = list(_tar_members(tf))
            _check_totals([m for m, _ in members_t], budget)
            for member, tinfo in members_t:
                place(member, None if member.is_dir else tf.extractfile(tinfo))
    except (tarfile.TarError, EOFError, OSError) as exc:
        if isinstance(exc, FileExistsError):
            raise UploadRejectedError("an archive member appears twice") from None
        raise UploadRejectedError(f"the archive is damaged: {exc}") from None


def _check_totals(members: list[_Member], budget: int) -> None:
    if not members:
        raise UploadRejectedError("the archive is empty")
    if len(members) > MAX_MEMBERS:
        raise UploadRejectedError(f"the archive has more than {MAX_MEMBERS} entries")
    if sum(m.size for m in members) > budget:
        raise UploadRejectedError("the archive unpacks to more than its limit")


# --- recognising the content ------------------------------------------------------------
@dataclass(frozen=True)
class ImportedCapture:
    root: Path
    fps: float
    frame_indices: tuple[int, ...]
    action: str


@dataclass(frozen=True)
class ImportedMeshes:
    root: Path
    files: tuple[Path, ...]


def content_root(folder: Path) -> Path:
    """Descend through folders that hold nothing but one folder (``mycapture/...``)."""
    for _ in range(4):
        entries = [e for e in folder.iterdir() if not e.name.startswith(".")]
        if len(entries) == 1 and entries[0].is_dir():
            folder = entries[0]
        else:
            break
    return folder


def _image_magic_ok(path: Path) -> bool:
    with path.open("rb") as fh:
        head = fh.read(8)
    return {
        ".png": head.startswith(PNG_MAGIC),
        ".jpg": head.startswith(JPEG_MAGIC),
        ".jpeg": head.startswith(JPEG_MAGIC),
        ".npy": head.startswith(NPY_MAGIC),
    }[path.suffix.lower()]


def check_capture_dir(root: Path) -> ImportedCapture:
    """Validate a recorded capture directory (``drivers.recording``); raise
    :class:`UploadRejectedError`."""
    try:
        rig = load_rig(root / "rig.yaml")
    except RigConfigError as exc:
        raise UploadRejectedError(f"rig.yaml: {exc}") from None
    try:
        index = read_index(root)
    except CaptureFormatError as exc:  # the message without the server's temporary path
        raise UploadRejectedError(
            str(exc).replace(f"{root}/", "").replace(str(root), ".")
        ) from None
    if not index.fps <= 1000:
        raise UploadRejectedError("the capture index: 'fps' must be a number in (0, 1000]")
    frames_dir = CaptureLayout(root).frames_dir
    if not frames_dir.is_dir():
        raise UploadRejectedError("a capture directory needs a frames/ folder")
    cameras = set(rig.camera_ids)
    indices: list[int] = []
    for entry in iter_frame_dirs(root):  # not the staging folders of unfinished sets
        if not entry.is_dir() or not FRAME_DIR_PATTERN.match(entry.name):
            raise UploadRejectedError(
                f"frames/{entry.name}: expected folders named by frame number (000000)"
            )
        for image in entry.iterdir():
            suffix = image.suffix.lower()
            if suffix not in IMAGE_SUFFIXES or not image.is_file():
                raise UploadRejectedError(f"frames/{entry.name}/{image.name}: not an image file")
            if image.stem not in cameras or not CAMERA_ID_PATTERN.match(image.stem):
                raise UploadRejectedError(
                    f"frames/{entry.name}/{image.name}: camera {image.stem!r} is not in rig.yaml"
                )
            if not _image_magic_ok(image):
                raise UploadRejectedError(
                    f"frames/{entry.name}/{image.name}: the content is not a {suffix[1:]} image"
                )
        indices.append(int(entry.name))
    if not indices:
        raise UploadRejectedError("frames/ holds no frame set")
    return ImportedCapture(root, index.fps, tuple(indices), index.action[:64])


def check_mesh_sequence(root: Path) -> ImportedMeshes:
    files = sorted(
        (p for p in root.rglob("*") if p.is_file() and not p.name.startswith(".")),
        key=lambda p: str(p.relative_to(root)),
    )
    meshes = [p for p in files if p.suffix.lower() in MESH_SUFFIXES]
    if not meshes:
        raise UploadRejectedError(
            "the archive holds neither a capture directory (rig.yaml, capture.json, frames/) "
            "nor a mesh sequence (.ply / .obj files)"
        )
    others = [p for p in files if p.suffix.lower() not in MESH_SUFFIXES]
    if others:
        raise UploadRejectedError(
            f"a mesh sequence holds only .ply / .obj files; found {others[0].relative_to(root)}"
        )
    return ImportedMeshes(root, tuple(meshes))


def recognise(folder: Path) -> ImportedCapture | ImportedMeshes:
    root = content_root(folder)
    layout = CaptureLayout(root)
    if layout.has_index or layout.rig_path.is_file():
        return check_capture_dir(root)
    return check_mesh_sequence(root)


def convert_meshes(meshes: ImportedMeshes, out_dir: Path, up: Up, units: Units) -> int:
    """Read each mesh, convert to world metres with +z up, write ``<frame:06d>.ply``."""
    import open3d as o3d

    from stc_service.export.ply import write_ply

    out_dir.mkdir(parents=True, exist_ok=True)
    scale = UNIT_SCALE[units]
    for k, path in enumerate(meshes.files):
        mesh = o3d.io.read_triangle_mesh(path)
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.triangles, dtype=np.int64)
        if len(vertices) == 0 or len(faces) == 0:
            raise UploadRejectedError(f"{path.relative_to(meshes.root)}: not a readable mesh")
        if not np.isfinite(vertices).all():
            raise UploadRejectedError(f"{path.relative_to(meshes.root)}: non-finite vertices")
        if up == "y":  # y-up to z-up: rotate +90 degrees about x
            vertices = np.stack([vertices[:, 0], -vertices[:, 2], vertices[:, 1]], axis=1)
        write_ply(out_dir / f"{k:06d}.ply", vertices * scale, faces)
    return len(meshes.files)


def remove_tree(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)
