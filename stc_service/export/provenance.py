"""Where a skeleton came from, written into the skeleton JSON as optional keys.

DESIGN.md allows optional keys that older readers ignore. A skeleton JSON written here has:

* ``schema_version`` (``SCHEMA_VERSION``): 2 = the DESIGN.md document plus these keys and the
  per-frame ``filled`` list; a document without the key is version 1.
* ``forward``: the axis the subject faces at the start of the take (``+y`` unless the rig's
  ``actor.facing`` says otherwise), the axis every export's conventions are built on.
* ``sequence_id``: the service's sequence id, when there is one.
* ``calibration``: the identity of the rig calibration that made the take: the rig's name,
  its camera count and ``sha256``, a hash of every camera's id, size, K, dist, R and t (so two
  YAML files that differ only in comments or key order have the same identity, and any
  recalibration a different one).
* per frame, ``filled``: the joints that an export's gap policy filled (omitted when none).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from drivers.config import RigConfig, RigConfigError, load_rig
from drivers.recording import RIG_FILE
from stc_service.skeleton.joints import JOINT_NAMES
from stc_service.skeleton.sequence import SkeletonFormatError, SkeletonSequence

SCHEMA_VERSION = 2
DEFAULT_FORWARD = "+y"
_AXES = "xyz"


class CalibrationIdentity(BaseModel):
    """rig_name : the rig YAML's ``name``; sha256 : hash of the cameras' calibration."""

    model_config = ConfigDict(frozen=True, extra="ignore")

    rig_name: str
    n_cameras: int = Field(ge=1)
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")


class Provenance(BaseModel):
    """The optional provenance keys of a skeleton JSON (module docstring)."""

    model_config = ConfigDict(frozen=True, extra="ignore")

    forward: str = Field(DEFAULT_FORWARD, pattern=r"^[+-][xyz]$")
    sequence_id: str | None = None
    calibration: CalibrationIdentity | None = None


def calibration_identity(rig: RigConfig) -> CalibrationIdentity:
    """The identity of the rig's calibration (cameras sorted by id)."""
    cameras = sorted(rig.cameras, key=lambda c: c.id)
    payload = [
        {"id": c.id, "size": [c.width, c.height], "K": c.K, "dist": c.dist, "R": c.R, "t": c.t}
        for c in cameras
    ]
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    digest = hashlib.sha256(text.encode("utf-8")).hexdigest()
    return CalibrationIdentity(rig_name=rig.name, n_cameras=len(cameras), sha256=digest)


def forward_axis(facing: tuple[float, float, float] | np.ndarray) -> str:
    """'+y' etc.: the world axis nearest to the actor's facing direction (3,)."""
    vector = np.asarray(facing, dtype=float)
    axis = int(np.argmax(np.abs(vector)))
    return ("+" if vector[axis] >= 0 else "-") + _AXES[axis]


def rig_provenance(rig: RigConfig, sequence_id: str | None = None) -> Provenance:
    """Provenance of a take recorded on ``rig``."""
    return Provenance(
        forward=forward_axis(rig.actor.facing),
        sequence_id=sequence_id,
        calibration=calibration_identity(rig),
    )


def capture_provenance(capture_dir: Path | None, sequence_id: str | None = None) -> Provenance:
    """Provenance of a take from its capture folder's ``rig.yaml`` (the calibration it was
    recorded with); only the sequence id where the folder has no readable rig (imported
    meshes)."""
    if capture_dir is not None:
        try:
            return rig_provenance(load_rig(Path(capture_dir) / RIG_FILE), sequence_id)
        except (RigConfigError, OSError):
            pass
    return Provenance(sequence_id=sequence_id)


def skeleton_document(
    sequence: SkeletonSequence,
    provenance: Provenance | None = None,
    filled: np.ndarray | None = None,
) -> dict[str, Any]:
    """The skeleton JSON document with the provenance keys; filled : (T, 20) bool or None."""
    provenance = provenance or Provenance()
    doc = sequence.to_dict()
    doc["schema_version"] = SCHEMA_VERSION
    doc.update(provenance.model_dump(mode="json", exclude_none=True))
    if filled is not None:
        for frame, row in zip(doc["frames"], filled, strict=True):
            if row.any():
                frame["filled"] = [JOINT_NAMES[j] for j in np.flatnonzero(row)]
    return doc


def read_provenance(doc: dict[str, Any]) -> Provenance:
    """The provenance keys of a skeleton JSON document (defaults where absent)."""
    try:
        return Provenance.model_validate(doc)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise SkeletonFormatError(f"skeleton JSON {where}: {first['msg']}") from None


def read_filled(doc: dict[str, Any]) -> np.ndarray:
    """filled : (T, 20) bool from the per-frame ``filled`` lists (False where absent)."""
    frames = doc.get("frames", [])
    filled = np.zeros((len(frames), len(JOINT_NAMES)), dtype=bool)
    index = {name: j for j, name in enumerate(JOINT_NAMES)}
    for i, frame in enumerate(frames):
        for name in frame.get("filled", []) if isinstance(frame, dict) else []:
            if name not in index:
                raise SkeletonFormatError(f"frame {i}: unknown joint {name!r} in 'filled'")
            filled[i, index[name]] = True
    return filled
