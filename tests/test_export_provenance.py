"""Confidence and provenance in the exports: C3D residuals and camera masks read back with the
``c3d`` package, the skeleton JSON's optional keys (schema version, forward axis, sequence id,
calibration identity) written, read back, and ignored by the plain reader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from drivers.config import load_rig
from stc_service.cli import main
from stc_service.export.c3d import residual_confidence
from stc_service.export.formats import export_files
from stc_service.export.provenance import (
    SCHEMA_VERSION,
    Provenance,
    calibration_identity,
    read_provenance,
    rig_provenance,
)
from stc_service.export.skeleton_json import read_skeleton_with_provenance, write_skeleton
from stc_service.skeleton.joints import Joint
from stc_service.skeleton.sequence import SkeletonSequence
from tests.rigs import SIM_50
from tests.test_export_gaps import read_c3d_points
from tests.test_export_helpers import FPS, synthetic_take, with_holes


def test_c3d_residuals_carry_the_confidence_of_every_measured_point() -> None:
    take = synthetic_take("walk_arm_raise", 25, np.random.default_rng(71))
    confidence = take.confidence.copy()
    confidence[4] = 0.0
    confidence[5] = 1.0
    take = SkeletonSequence.from_arrays(take.joints, FPS, "final", confidence)
    points = read_c3d_points(export_files(take, "c3d").parts[0].data)
    residual = points[..., 3]
    assert (residual > 0).all()
    back = residual_confidence(residual)
    print(f"confidence through C3D residuals: max error {np.abs(back - confidence).max():.4f}")
    assert np.abs(back - confidence).max() <= 0.0021  # 0.1 mm steps over a 25 mm span
    assert residual[5].max() < residual[4].min()  # trusted points have small residuals
    assert (points[..., 4] == 1).all()  # camera mask: measured
    assert np.abs(points[..., :3] / 1000.0 - take.joints).max() < 1e-6


def test_skeleton_json_carries_schema_forward_sequence_and_calibration(tmp_path: Path) -> None:
    rig = load_rig(SIM_50)
    take = synthetic_take("reach_hold", 6, np.random.default_rng(72))
    provenance = rig_provenance(rig, sequence_id="seq-0042")
    path = tmp_path / "skeleton.json"
    write_skeleton(path, take, provenance)
    doc = json.loads(path.read_text())
    assert doc["schema_version"] == SCHEMA_VERSION == 2
    assert doc["forward"] == "+y" and doc["sequence_id"] == "seq-0042"
    assert doc["calibration"]["rig_name"] == rig.name
    assert doc["calibration"]["n_cameras"] == 50 and len(doc["calibration"]["sha256"]) == 64
    plain = SkeletonSequence.from_dict(doc)  # the DESIGN.md reader ignores the new keys
    assert np.allclose(plain.joints, take.joints, atol=1e-6)
    sequence, back = read_skeleton_with_provenance(path)
    assert back == provenance and sequence.n_frames == 6
    assert read_provenance({"frames": []}) == Provenance()  # a version-1 file: defaults


def test_calibration_identity_follows_the_cameras_not_the_yaml_text(tmp_path: Path) -> None:
    rig = load_rig(SIM_50)
    original = calibration_identity(rig)
    doc = yaml.safe_load(SIM_50.read_text())
    reordered = tmp_path / "reordered.yaml"
    doc["cameras"] = list(reversed(doc["cameras"]))
    reordered.write_text("# the same rig, cameras listed backwards\n" + yaml.safe_dump(doc))
    assert calibration_identity(load_rig(reordered)) == original
    doc["cameras"][0]["t"][0] += 0.001  # one camera moved by a millimetre
    moved = tmp_path / "moved.yaml"
    moved.write_text(yaml.safe_dump(doc))
    assert calibration_identity(load_rig(moved)).sha256 != original.sha256


def test_export_to_json_keeps_the_provenance_of_its_input(tmp_path: Path) -> None:
    take = synthetic_take("jumping_jacks", 8, np.random.default_rng(73))
    source = tmp_path / "in.json"
    provenance = rig_provenance(load_rig(SIM_50), sequence_id="abc")
    write_skeleton(source, with_holes(take, "final", (3, Joint.HEAD)), provenance)
    out = tmp_path / "out.json"
    assert main(["export", str(source), "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert read_provenance(doc) == provenance
    assert doc["frames"][3]["filled"] == ["head"] and doc["frames"][3]["confidence"][3] == 0.0
