"""The skeleton export formats by name: what the CLI's ``--format`` and the API's ``?format=``
accept, with the media type and file suffix to serve each under.

Use: ``result = export_files(sequence, "bvh", ExportOptions(...))`` applies the gap policy
(``gaps.py``) and writes each part; ``get_format(name).export(sequence)`` is the one-file form
(the API's). ``format_for_path`` picks the format from an output file's suffix and refuses a
``--format`` that does not match it.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import PurePath
from types import MappingProxyType

from stc_service.export.bvh import bvh_bytes
from stc_service.export.c3d import c3d_bytes
from stc_service.export.checks import ExportError
from stc_service.export.csv_export import csv_bytes
from stc_service.export.gaps import ExportTake, GapReport, apply_gap_policy
from stc_service.export.gltf import glb_bytes
from stc_service.export.options import ExportOptions
from stc_service.export.provenance import Provenance, skeleton_document
from stc_service.export.trc import trc_bytes
from stc_service.skeleton.sequence import SkeletonSequence


class UnknownFormatError(ExportError):
    """A format name that is not in the registry."""


Writer = Callable[[ExportTake, ExportOptions, Provenance | None], bytes]
"""(take, options, provenance) -> file content."""


@dataclass(frozen=True)
class ExportPart:
    """One written file: its content, its file name, the frames it holds (inclusive) and the
    take as written (gaps filled, or the part's frames)."""

    data: bytes
    filename: str
    first_frame: int
    last_frame: int
    take: ExportTake


@dataclass(frozen=True)
class ExportFormat:
    """name : the ``--format`` / ``?format=`` value; write : one part -> file content."""

    name: str
    label: str
    media_type: str
    suffix: str
    write: Writer
    description: str
    needs_complete: bool
    """True where every joint of every frame must be present (rotation-driven formats)."""

    def export(
        self,
        sequence: SkeletonSequence,
        options: ExportOptions | None = None,
        provenance: Provenance | None = None,
    ) -> bytes:
        """The sequence as one file (default options: gaps filled); ExportError otherwise."""
        result = export_files(sequence, self.name, options, provenance)
        if len(result.parts) != 1:
            raise ExportError(
                f"the gap policy 'split' gives {len(result.parts)} parts, which one "
                f"{self.label} file cannot hold; fill the gaps instead, or export with the CLI"
            )
        return result.parts[0].data


@dataclass(frozen=True)
class ExportResult:
    """The files of one export and what its gap policy found."""

    format: ExportFormat
    parts: tuple[ExportPart, ...]
    report: GapReport


def json_bytes(
    take: ExportTake, options: ExportOptions, provenance: Provenance | None = None
) -> bytes:
    """The skeleton JSON document (``skeleton.document`` + ``provenance.py``), UTF-8."""
    doc = skeleton_document(take.sequence, provenance, take.filled)
    return json.dumps(doc, indent=1, allow_nan=False).encode("utf-8")


def _csv(take: ExportTake, options: ExportOptions, provenance: Provenance | None) -> bytes:
    return csv_bytes(take.sequence, take.filled)


def _bvh(take: ExportTake, options: ExportOptions, provenance: Provenance | None) -> bytes:
    return bvh_bytes(
        take.sequence,
        naming=options.naming,
        rest_pose=options.rest_pose,
        rest_frame=options.rest_frame,
    )


def _trc(take: ExportTake, options: ExportOptions, provenance: Provenance | None) -> bytes:
    return trc_bytes(take.sequence, options.filename or "skeleton.trc")


def _c3d(take: ExportTake, options: ExportOptions, provenance: Provenance | None) -> bytes:
    return c3d_bytes(take.sequence, take.filled)


def _gltf(take: ExportTake, options: ExportOptions, provenance: Provenance | None) -> bytes:
    return glb_bytes(take.sequence, options.naming, options.rest_pose, take.filled)


_FORMATS = (
    ExportFormat(
        "json",
        "JSON",
        "application/json",
        ".json",
        json_bytes,
        "skeleton JSON, world metres",
        False,
    ),
    ExportFormat(
        "csv",
        "CSV",
        "text/csv",
        ".csv",
        _csv,
        "one row per frame: x, y, z, conf per joint",
        False,
    ),
    ExportFormat(
        "bvh",
        "BVH",
        "text/plain",
        ".bvh",
        _bvh,
        "Biovision hierarchy: fixed bone lengths, joint rotations, Y-up centimetres",
        True,
    ),
    ExportFormat(
        "trc", "TRC", "text/plain", ".trc", _trc, "OpenSim markers, millimetres, Y-up", False
    ),
    ExportFormat(
        "c3d",
        "C3D",
        "application/octet-stream",
        ".c3d",
        _c3d,
        "C3D points, millimetres",
        False,
    ),
    ExportFormat(
        "gltf",
        "glTF",
        "model/gltf-binary",
        ".glb",
        _gltf,
        "glTF 2.0 binary: 20-joint skin with the take as an animation",
        True,
    ),
)

FORMATS: Mapping[str, ExportFormat] = MappingProxyType({f.name: f for f in _FORMATS})
FORMAT_NAMES: tuple[str, ...] = tuple(FORMATS)
_BY_SUFFIX: Mapping[str, ExportFormat] = MappingProxyType({f.suffix: f for f in _FORMATS})


def get_format(name: str) -> ExportFormat:
    """The registered format called ``name`` (case-insensitive); UnknownFormatError otherwise."""
    try:
        return FORMATS[name.strip().lower()]
    except KeyError:
        raise UnknownFormatError(
            f"unknown export format {name!r}; choose one of {', '.join(FORMAT_NAMES)}"
        ) from None


def format_for_path(path: PurePath, name: str | None = None) -> ExportFormat:
    """The format to write ``path`` in: ``name`` if given (its suffix must then match the
    file's, when the file has one), else the one the file's suffix names."""
    suffix = path.suffix.lower()
    if name is None:
        if suffix in _BY_SUFFIX:
            return _BY_SUFFIX[suffix]
        known = ", ".join(f.suffix for f in _FORMATS)
        raise UnknownFormatError(
            f"cannot tell the export format from {path.name!r}; name the file with one of "
            f"{known} or give --format"
        )
    fmt = get_format(name)
    if suffix and suffix != fmt.suffix:
        raise ExportError(
            f"{path.name!r} ends in {suffix!r} but --format {fmt.name} writes {fmt.suffix} "
            f"files; name the file *{fmt.suffix}, or leave --format out to write the format "
            "the suffix names"
        )
    return fmt


def part_filename(filename: str, first_frame: int, last_frame: int) -> str:
    """'take.bvh' -> 'take_f000010-000042.bvh': the file name of one part of a split take."""
    path = PurePath(filename)
    return f"{path.stem}_f{first_frame:06d}-{last_frame:06d}{path.suffix}"


def export_files(
    sequence: SkeletonSequence,
    format_name: str,
    options: ExportOptions | None = None,
    provenance: Provenance | None = None,
) -> ExportResult:
    """Apply the gap policy and write every part; ExportError when the format cannot hold the
    sequence or the policy forbids its gaps."""
    fmt = get_format(format_name)
    options = options or ExportOptions()
    takes, report = apply_gap_policy(sequence, options.gaps, fmt.label, fmt.needs_complete)
    filename = PurePath(options.filename or f"skeleton{fmt.suffix}").name
    parts = []
    for take in takes:
        first, last = int(take.sequence.frame_indices[0]), int(take.sequence.frame_indices[-1])
        name = part_filename(filename, first, last) if len(takes) > 1 else filename
        data = fmt.write(take, options.model_copy(update={"filename": name}), provenance)
        parts.append(ExportPart(data, name, first, last, take))
    return ExportResult(fmt, tuple(parts), report)


def export_sequence(
    sequence: SkeletonSequence, format_name: str, options: ExportOptions | None = None
) -> bytes:
    """The sequence as one file of the named format; ExportError when it cannot hold it."""
    return get_format(format_name).export(sequence, options)
