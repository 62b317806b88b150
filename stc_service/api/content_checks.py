"""Checks of imported files by their content, cheap ones before costly ones.

A PLY header's declared element counts are checked against the file's size before any
reader allocates for them; an image is checked against the rig's resolution from its
header, then decoded in full (a PNG with the right magic bytes and a damaged body is
refused); a ``.npy`` image is opened memory-mapped, so a lying header costs nothing.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

MAX_MESH_ELEMENTS = 20_000_000
"""More vertices or faces than any body mesh has (the reconstruction makes ~100 k)."""

PLY_TYPE_BYTES = {
    "char": 1,
    "uchar": 1,
    "int8": 1,
    "uint8": 1,
    "short": 2,
    "ushort": 2,
    "int16": 2,
    "uint16": 2,
    "int": 4,
    "uint": 4,
    "int32": 4,
    "uint32": 4,
    "float": 4,
    "float32": 4,
    "double": 8,
    "float64": 8,
}
MAX_PLY_HEADER = 64 * 1024


class ContentError(ValueError):
    """A file's content is not what its name says; the message says why."""


def check_ply_header(path: Path) -> None:
    """Raise :class:`ContentError` when the header is not PLY or declares more elements than
    the file can hold (binary: the exact minimum; ASCII: two bytes per value)."""
    with path.open("rb") as fh:
        head = fh.read(MAX_PLY_HEADER)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        raise ContentError("not a PLY file (no 'ply' ... 'end_header' header)")
    try:
        lines = head[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise ContentError("the PLY header is not ASCII text") from None
    file_format = ""
    elements: list[tuple[str, int, list[list[str]]]] = []
    for line in lines[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            file_format = words[1]
        elif words[0] == "element" and len(words) == 3 and re.fullmatch(r"\d{1,12}", words[2]):
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            elements[-1][2].append(words[1:])
        else:
            raise ContentError(f"the PLY header line {line[:60]!r} is not understood")
    if file_format not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ContentError(f"PLY format {file_format[:30]!r} is not ascii or binary")
    body = path.stat().st_size - (end + len("end_header"))
    needed = 0
    for name, count, properties in elements:
        if count > MAX_MESH_ELEMENTS:
            raise ContentError(f"the PLY declares {count} {name} elements (more than a body mesh)")
        per_element = 0
        for prop in properties:
            try:
                if prop[0] == "list":  # list <count type> <item type>: at least the count
                    per_element += PLY_TYPE_BYTES[prop[1]] if file_format != "ascii" else 2
                else:
                    per_element += PLY_TYPE_BYTES[prop[0]] if file_format != "ascii" else 2
            except (KeyError, IndexError):
                raise ContentError(f"PLY property {' '.join(prop)[:40]!r} is not known") from None
        needed += count * per_element
    if needed > body:
        raise ContentError(
            f"the PLY header declares {needed} bytes of elements but the file holds {body}"
        )


def _check_size(found: tuple[int, int], expected: tuple[int, int]) -> None:
    if found != expected:
        raise ContentError(
            f"the image is {found[0]}x{found[1]}, the camera in rig.yaml is "
            f"{expected[0]}x{expected[1]}"
        )


def check_image(path: Path, width: int, height: int) -> None:
    """Raise :class:`ContentError` unless ``path`` decodes to a ``width`` x ``height`` image."""
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            array = np.load(path, mmap_mode="r", allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise ContentError(f"not a readable .npy array ({exc})") from None
        if array.dtype != np.uint8 or array.ndim not in (2, 3):
            raise ContentError(f"a .npy image is uint8 (H, W[, 3]); found {array.dtype}")
        if array.ndim == 3 and array.shape[2] not in (1, 3):
            raise ContentError(f"a .npy image has 1 or 3 channels; found {array.shape[2]}")
        _check_size((int(array.shape[1]), int(array.shape[0])), (width, height))
        return
    from PIL import Image, UnidentifiedImageError

    expected_format = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG"}[suffix]
    try:
        with Image.open(path) as image:
            if image.format != expected_format:
                raise ContentError(f"the content is {image.format}, not {expected_format}")
            _check_size(image.size, (width, height))
            image.verify()  # chunk checksums
        with Image.open(path) as image:
            image.load()  # the whole compressed body
    except (
        OSError,
        SyntaxError,
        ValueError,
        UnidentifiedImageError,
        Image.DecompressionBombError,
    ) as exc:
        if isinstance(exc, ContentError):
            raise
        raise ContentError(f"the image cannot be decoded ({exc})") from None
