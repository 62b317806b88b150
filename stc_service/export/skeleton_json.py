"""Skeleton JSON files."""

from __future__ import annotations

import json
from pathlib import Path

from stc_service.fileio import atomic_write_json
from stc_service.skeleton.sequence import SkeletonFormatError, SkeletonSequence


def write_skeleton(path: Path, sequence: SkeletonSequence) -> None:
    atomic_write_json(Path(path), sequence.to_dict())


def read_skeleton(path: Path) -> SkeletonSequence:
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SkeletonFormatError(f"{path}: no such file") from None
    except json.JSONDecodeError as exc:
        raise SkeletonFormatError(f"{path}: not valid JSON ({exc})") from None
    return SkeletonSequence.from_dict(doc)
