"""The export registry: every format by name, its media type and suffix, and its refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stc_service.export.checks import ExportError
from stc_service.export.formats import (
    FORMAT_NAMES,
    FORMATS,
    UnknownFormatError,
    export_sequence,
    get_format,
)
from stc_service.export.options import ExportOptions
from stc_service.skeleton.joints import Joint
from stc_service.skeleton.sequence import SkeletonSequence
from tests.test_export_helpers import FPS, empty_take, synthetic_take, with_holes

SIGNATURES = {
    "json": b"{",
    "csv": b"frame,t,hip_center_x",
    "bvh": b"HIERARCHY\nROOT hip_center",
    "trc": b"PathFileType\t4",
    "gltf": b"glTF\x02\x00\x00\x00",
}


def test_the_registry_names_every_format_of_the_issue() -> None:
    assert set(FORMAT_NAMES) == {"json", "csv", "bvh", "trc", "c3d", "gltf"}
    assert get_format(" BVH ").name == "bvh"
    assert get_format("gltf").suffix == ".glb"
    assert get_format("gltf").media_type == "model/gltf-binary"
    for name, fmt in FORMATS.items():
        assert fmt.name == name and fmt.suffix.startswith(".") and "/" in fmt.media_type
    with pytest.raises(UnknownFormatError, match="bvh, trc"):
        get_format("fbx")


@pytest.mark.parametrize("name", sorted(FORMATS))
def test_every_format_exports_a_take_and_refuses_an_empty_one(name: str) -> None:
    take = synthetic_take("jumping_jacks", 8, np.random.default_rng(31))
    data = export_sequence(take, name)
    if name == "c3d":
        assert data[1] == 0x50 and len(data) % 512 == 0  # C3D magic byte, 512-byte blocks
    else:
        assert data.startswith(SIGNATURES[name])
    if name == "gltf":
        assert int.from_bytes(data[8:12], "little") == len(data)
    with pytest.raises(ExportError, match="no frames"):
        export_sequence(empty_take(), name)


def test_json_export_reads_back_as_the_same_sequence() -> None:
    take = synthetic_take("reach_hold", 5, np.random.default_rng(32), first_index=3)
    back = SkeletonSequence.from_dict(json.loads(export_sequence(take, "json")))
    assert np.abs(back.joints - take.joints).max() < 1e-6
    assert np.array_equal(back.frame_indices, take.frame_indices) and back.fps == FPS


@pytest.mark.parametrize("name", sorted(FORMATS))
def test_missing_joints_are_kept_exactly_where_the_format_can_hold_them(name: str) -> None:
    take = synthetic_take("walk_arm_raise", 5, np.random.default_rng(33))
    initial = with_holes(take, "initial", (3, Joint.KNEE_RIGHT))
    keep = ExportOptions(gaps="keep")
    if FORMATS[name].needs_complete:
        with pytest.raises(ExportError, match="frame 3 knee_right"):
            export_sequence(initial, name, keep)
    else:
        assert len(export_sequence(initial, name, keep)) > 0
    assert len(export_sequence(initial, name)) > 0  # the default policy fills the gap
