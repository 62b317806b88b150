"""Importing an uploaded archive (tar or zip) as a sequence, safely.

The body is streamed to a file under ``<data_dir>/tmp`` with a size limit, every member
is checked before anything is unpacked (no absolute paths, no ``..``, no symbolic or
hard links, no devices, a bounded unpacked size), members are written one by one into a
fresh temporary folder, and the content is recognised and validated there. Only then is
it moved into the sequence's folder; on any failure the temporary folder is removed.
"""

from __future__ import annotations

import errno
import json
import math
import re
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
    BACKGROUND_DIR,
    FRAME_DIR_PATTERN,
    FRAMES_DIR,
    IMAGE_SUFFIXES,
    INDEX_FILE,
    RIG_FILE,
    SUMMARY_FILE,
    CaptureFormatError,
    CaptureLayout,
    iter_frame_dirs,
    read_index,
)
from stc_service.api.content_checks import ContentError, check_image, check_ply_header
from stc_service.skeleton.sequence import SkeletonFormatError, SkeletonSequence
from stc_service.store.files import CAMERA_ID_PATTERN

MAX_MEMBERS = 200_000
MAX_NAME_CHARS = 1024
UNPACK_RATIO_LIMIT = 20
"""Unpacked bytes may be at most this many times the archive size (zip-bomb guard)."""
MESH_SUFFIXES = (".ply", ".obj")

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
    if len(name) > MAX_NAME_CHARS or any(len(p.encode("utf-8")) > 255 for p in parts):
        raise UploadRejectedError(
            f"archive member {name[:60]!r}...: the name is longer than a file system allows"
        )
    return PurePosixPath(*parts)


@dataclass(frozen=True)
class _Member:
    path: PurePosixPath
    is_dir: bool
    size: int


def _tar_members(
    archive: tarfile.TarFile, budget: int
) -> Iterator[tuple[_Member, tarfile.TarInfo]]:
    declared = 0
    for count, info in enumerate(archive, start=1):
        # checked member by member: reading on to the next header of a compressed tar means
        # decompressing this member, so an oversized one is refused before that
        declared += max(info.size, 0)
        if declared > budget:
            raise UploadRejectedError(
                f"archive member {info.name[:100]!r}: the archive unpacks to more than its "
                f"limit ({budget / 2**20:.0f} MiB)"
            )
        if count > MAX_MEMBERS:
            raise UploadRejectedError(f"the archive has more than {MAX_MEMBERS} entries")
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
        try:
            if member.is_dir:
                out.mkdir(parents=True, exist_ok=True)
                return
            out.parent.mkdir(parents=True, exist_ok=True)
            if out.exists():
                raise UploadRejectedError(f"archive member {str(member.path)!r} appears twice")
            if reader is None:
                raise UploadRejectedError(f"archive member {str(member.path)!r} cannot be read")
            used += _copy_limited(reader, out, budget - used)
        except (FileExistsError, NotADirectoryError, IsADirectoryError):
            raise UploadRejectedError(
                f"archive member {str(member.path)[:100]!r} collides with another member "
                "(a file and a folder of the same name)"
            ) from None
        except OSError as exc:
            if exc.errno == errno.ENAMETOOLONG:
                raise UploadRejectedError(
                    f"archive member {str(member.path)[:60]!r}...: the name is too long"
                ) from None
            raise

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
            members_t = list(_tar_members(tf, budget))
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


CAPTURE_ENTRIES = frozenset(
    {RIG_FILE, SUMMARY_FILE, INDEX_FILE, FRAMES_DIR, BACKGROUND_DIR, "meshes", "ground_truth.json"}
)
"""What a recorded capture directory holds (``drivers.recording``); nothing else."""
ACTION_PATTERN = re.compile(r"^[A-Za-z0-9_.-]{0,64}$")
"""The rule of ``POST /capture``'s action, for an imported ``capture.json`` too."""
MIN_FPS = 0.1


def _rejected(where: str, exc: ContentError) -> UploadRejectedError:
    return UploadRejectedError(f"{where}: {exc}")


def _check_images(folder: Path, where: str, sizes: dict[str, tuple[int, int]]) -> None:
    for image in sorted(folder.iterdir()):
        suffix = image.suffix.lower()
        if suffix not in IMAGE_SUFFIXES or not image.is_file():
            raise UploadRejectedError(f"{where}/{image.name}: not an image file")
        if image.stem not in sizes or not CAMERA_ID_PATTERN.match(image.stem):
            raise UploadRejectedError(
                f"{where}/{image.name}: camera {image.stem!r} is not in rig.yaml"
            )
        try:
            check_image(image, *sizes[image.stem])
        except ContentError as exc:
            raise _rejected(f"{where}/{image.name}", exc) from None


def _check_ground_truth(root: Path) -> None:
    path = root / "ground_truth.json"
    if not path.exists():
        return
    try:
        sequence = SkeletonSequence.from_dict(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, SkeletonFormatError) as exc:
        raise UploadRejectedError(f"ground_truth.json is not a skeleton document: {exc}") from None
    if not (math.isfinite(sequence.fps) and MIN_FPS <= sequence.fps <= 1000):
        raise UploadRejectedError("ground_truth.json: 'fps' must be a number in [0.1, 1000]")


def _check_meshes(folder: Path) -> None:
    for mesh in sorted(folder.iterdir()):
        if not (mesh.is_file() and FRAME_DIR_PATTERN.match(mesh.stem) and mesh.suffix == ".ply"):
            raise UploadRejectedError(f"meshes/{mesh.name}: expected <frame:06d>.ply files")
        try:
            check_ply_header(mesh)
        except ContentError as exc:
            raise _rejected(f"meshes/{mesh.name}", exc) from None


def check_capture_dir(root: Path) -> ImportedCapture:
    """Validate a recorded capture directory (``drivers.recording``) as strictly as a
    captured one: every image decoded at the rig's resolution, the ground truth and the
    action checked, no unknown files; raise :class:`UploadRejectedError`."""
    try:
        rig = load_rig(root / "rig.yaml")
    except RigConfigError as exc:
        raise UploadRejectedError(f"rig.yaml: {exc}") from None
    unknown = sorted(e.name for e in root.iterdir() if e.name not in CAPTURE_ENTRIES)
    if unknown:
        raise UploadRejectedError(
            f"{unknown[0][:80]!r} is not part of a capture directory (it holds only "
            f"{', '.join(sorted(CAPTURE_ENTRIES))})"
        )
    try:
        index = read_index(root)
    except CaptureFormatError as exc:  # the message without the server's temporary path
        raise UploadRejectedError(
            str(exc).replace(f"{root}/", "").replace(str(root), ".")
        ) from None
    fps = index.fps
    if not (math.isfinite(fps) and MIN_FPS <= fps <= 1000):
        raise UploadRejectedError("the capture index: 'fps' must be a number in [0.1, 1000]")
    action = index.meta.get("action", "")
    if not isinstance(action, str) or not ACTION_PATTERN.match(action):
        raise UploadRejectedError(
            "the capture index: 'action' must be at most 64 letters, digits, '_', '.' or '-'"
        )
    frames_dir = CaptureLayout(root).frames_dir
    if not frames_dir.is_dir():
        raise UploadRejectedError("a capture directory needs a frames/ folder")
    sizes = {cam.id: (cam.width, cam.height) for cam in rig.cameras}
    indices: list[int] = []
    for entry in iter_frame_dirs(root):  # not the staging folders of unfinished sets
        if not entry.is_dir() or not FRAME_DIR_PATTERN.match(entry.name):
            raise UploadRejectedError(
                f"frames/{entry.name}: expected folders named by frame number (000000)"
            )
        _check_images(entry, f"frames/{entry.name}", sizes)
        indices.append(int(entry.name))
    if not indices:
        raise UploadRejectedError("frames/ holds no frame set")
    for name in ("background", "meshes"):
        if (root / name).exists() and not (root / name).is_dir():
            raise UploadRejectedError(f"{name} must be a folder")
    if (root / "background").is_dir():
        _check_images(root / "background", "background", sizes)
    if (root / "meshes").is_dir():
        _check_meshes(root / "meshes")
    _check_ground_truth(root)
    return ImportedCapture(root, float(fps), tuple(indices), action)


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
        if path.suffix.lower() == ".ply":
            try:
                check_ply_header(path)
            except ContentError as exc:
                raise _rejected(str(path.relative_to(meshes.root)), exc) from None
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
