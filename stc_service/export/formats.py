"""The skeleton export formats by name: what the CLI's ``--format`` and the API's ``?format=``
accept, with the media type and file suffix to serve each under.

Use: ``fmt = get_format(name)``, then serve ``fmt.export(sequence)`` as ``fmt.media_type`` or
write it to a file ending in ``fmt.suffix``.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

from stc_service.export.bvh import bvh_bytes
from stc_service.export.c3d import c3d_bytes
from stc_service.export.checks import ExportError, check_exportable
from stc_service.export.csv_export import csv_bytes
from stc_service.export.gltf import glb_bytes
from stc_service.export.trc import trc_bytes
from stc_service.skeleton.sequence import SkeletonSequence


class UnknownFormatError(ExportError):
    """A format name that is not in the registry."""


@dataclass(frozen=True)
class ExportFormat:
    """name : the ``--format`` / ``?format=`` value; export : sequence -> file content."""

    name: str
    media_type: str
    suffix: str
    export: Callable[[SkeletonSequence], bytes]
    description: str
    needs_complete: bool
    """True where every joint of every frame must be present (rotation-driven formats)."""


def json_bytes(sequence: SkeletonSequence) -> bytes:
    """The skeleton JSON document (``skeleton.document.SkeletonDocument``), UTF-8."""
    check_exportable(sequence, "JSON")
    return json.dumps(sequence.to_dict(), indent=1, allow_nan=False).encode("utf-8")


_FORMATS = (
    ExportFormat(
        "json", "application/json", ".json", json_bytes, "skeleton JSON, world metres", False
    ),
    ExportFormat(
        "csv", "text/csv", ".csv", csv_bytes, "one row per frame: x, y, z, conf per joint", False
    ),
    ExportFormat(
        "bvh",
        "text/plain",
        ".bvh",
        bvh_bytes,
        "Biovision hierarchy: fixed bone lengths, joint rotations, Y-up centimetres",
        True,
    ),
    ExportFormat(
        "trc", "text/plain", ".trc", trc_bytes, "OpenSim markers, millimetres, Y-up", False
    ),
    ExportFormat(
        "c3d", "application/octet-stream", ".c3d", c3d_bytes, "C3D points, millimetres", False
    ),
    ExportFormat(
        "gltf",
        "model/gltf-binary",
        ".glb",
        glb_bytes,
        "glTF 2.0 binary: 20-joint skin with the take as an animation",
        True,
    ),
)

FORMATS: Mapping[str, ExportFormat] = MappingProxyType({f.name: f for f in _FORMATS})
FORMAT_NAMES: tuple[str, ...] = tuple(FORMATS)


def get_format(name: str) -> ExportFormat:
    """The registered format called ``name`` (case-insensitive); UnknownFormatError otherwise."""
    try:
        return FORMATS[name.strip().lower()]
    except KeyError:
        raise UnknownFormatError(
            f"unknown export format {name!r}; choose one of {', '.join(FORMAT_NAMES)}"
        ) from None


def export_sequence(sequence: SkeletonSequence, format_name: str) -> bytes:
    """The sequence in the named format; ExportError when that format cannot hold it."""
    return get_format(format_name).export(sequence)
