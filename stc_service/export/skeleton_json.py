"""Skeleton JSON files (DESIGN.md, "Skeleton JSON"; the optional keys in ``provenance.py``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from stc_service.export.provenance import Provenance, read_provenance, skeleton_document
from stc_service.fileio import atomic_write_json
from stc_service.skeleton.sequence import SkeletonFormatError, SkeletonSequence


def write_skeleton(
    path: Path,
    sequence: SkeletonSequence,
    provenance: Provenance | None = None,
    filled: np.ndarray | None = None,
) -> None:
    """Write the document (schema version, forward axis and any provenance given)."""
    atomic_write_json(Path(path), skeleton_document(sequence, provenance, filled))


def read_skeleton_document(path: Path) -> dict[str, Any]:
    """The parsed JSON object of a skeleton file; SkeletonFormatError with a reason otherwise."""
    path = Path(path)
    if path.is_dir():
        raise SkeletonFormatError(f"{path}: is a folder, not a skeleton JSON file")
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise SkeletonFormatError(f"{path}: no such file") from None
    except OSError as exc:
        raise SkeletonFormatError(f"{path}: cannot read it ({exc.strerror})") from None
    if raw.startswith(b"\x89PNG"):
        raise SkeletonFormatError(f"{path}: is a PNG image, not a skeleton JSON file")
    try:
        doc = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise SkeletonFormatError(f"{path}: not a text file; expected a skeleton JSON") from None
    except json.JSONDecodeError as exc:
        raise SkeletonFormatError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise SkeletonFormatError(f"{path}: a skeleton JSON document is an object")
    return doc


def read_skeleton(path: Path) -> SkeletonSequence:
    return SkeletonSequence.from_dict(read_skeleton_document(path))


def read_skeleton_with_provenance(path: Path) -> tuple[SkeletonSequence, Provenance]:
    """The sequence and its provenance keys (defaults where the file has none)."""
    doc = read_skeleton_document(path)
    return SkeletonSequence.from_dict(doc), read_provenance(doc)
