"""The gap policy of the exports: fill (temporal model, marked), refuse, split, keep.

Ground truth: a synthetic take with constant bone lengths; holes are cut into it (single
joints over a few frames, and whole frames missing), the take is exported, and the files are
read back with third-party readers (``bvh``, ``pygltflib``, ``c3d``) to measure how far the
filled samples are from the truth that was cut out.
"""

from __future__ import annotations

import io
import json
import warnings

import bvh
import c3d as c3d_lib
import numpy as np
import pygltflib
import pytest

from stc_service.export.checks import ExportError
from stc_service.export.formats import FORMATS, export_files
from stc_service.export.gaps import FILLED_REASON
from stc_service.export.gltf import WORLD_TO_GLTF
from stc_service.export.options import ExportOptions
from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS, Joint
from stc_service.skeleton.sequence import SkeletonSequence
from tests.test_export_bvh import _to_world, bvh_forward_kinematics
from tests.test_export_gltf import animated_world_positions
from tests.test_export_helpers import FPS, synthetic_take

DROPPED_FRAMES = (30, 31, 32)
HOLES = ((Joint.KNEE_LEFT, range(10, 13)), (Joint.WRIST_RIGHT, range(25, 26)))


def _gappy_take(seed: int) -> tuple[SkeletonSequence, np.ndarray, np.ndarray]:
    """(take with holes and dropped frames, true joints (T, 20, 3), cut (T, 20) bool)."""
    truth = synthetic_take("walk_arm_raise", 45, np.random.default_rng(seed))
    joints = truth.joints.copy()
    cut = np.zeros((truth.n_frames, N_JOINTS), dtype=bool)
    for joint, frames in HOLES:
        joints[list(frames), joint] = np.nan
        cut[list(frames), joint] = True
    cut[list(DROPPED_FRAMES)] = True
    kept = np.setdiff1d(np.arange(truth.n_frames), DROPPED_FRAMES)
    take = SkeletonSequence.from_arrays(
        joints[kept], FPS, "final", truth.confidence[kept], truth.frame_indices[kept]
    )
    return take, truth.joints, cut


def read_c3d_points(data: bytes) -> np.ndarray:
    """points : (T, 20, 5) float (x, y, z mm, residual, camera mask) read by the ``c3d``
    package (it warns about the absent analog channels, which these files do not have)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No analog data found in file.")
        reader = c3d_lib.Reader(io.BytesIO(data))
        return np.stack([points for _, points, _ in reader.read_frames()])


def test_fill_is_the_default_and_bvh_and_gltf_recover_the_cut_samples() -> None:
    take, truth, cut = _gappy_take(41)
    bvh_result = export_files(take, "bvh")
    (part,) = bvh_result.parts
    assert (part.first_frame, part.last_frame) == (0, 44)
    report = bvh_result.report
    assert report.missing_samples == 4 and report.missing_frames == ((30, 32),)
    (line,) = report.lines()
    assert "knee_left 3" in line and "wrist_right 1" in line and "30..32" in line

    positions, _ = bvh_forward_kinematics(part.data.decode("utf-8"))
    from_bvh = _to_world(positions, 100.0)
    gltf = pygltflib.GLTF2.load_from_bytes(export_files(take, "gltf").parts[0].data)
    times, world = animated_world_positions(gltf)
    assert np.allclose(times, np.arange(45) / FPS, atol=1e-6)
    from_gltf = world[:, :N_JOINTS] @ WORLD_TO_GLTF
    untouched = ~cut.any(axis=1)
    for name, posed in (("BVH", from_bvh), ("glTF", from_gltf)):
        error = np.linalg.norm(posed - truth, axis=2)
        print(
            f"{name}: filled samples max {error[cut].max() * 100:.2f} cm mean "
            f"{error[cut].mean() * 100:.2f} cm; untouched frames max {error[untouched].max():.1e} m"
        )
        assert error[untouched].max() < 1e-4
        assert error[cut].max() < 0.01  # a cubic-spline fill over at most 3 frames at 30 fps
        assert error.max() < 0.01


def test_filled_samples_are_marked_in_c3d_csv_json_and_gltf() -> None:
    take, _, cut = _gappy_take(42)
    points = read_c3d_points(export_files(take, "c3d").parts[0].data)
    assert points.shape == (45, N_JOINTS, 5)
    residual, cameras = points[..., 3], points[..., 4]
    assert (residual[cut] == 0.0).all() and (cameras[cut] == 0).all()
    assert (residual[~cut] > 0.0).all() and (cameras[~cut] == 1).all()

    rows = export_files(take, "csv").parts[0].data.decode().splitlines()[1:]
    assert len(rows) == 45
    assert rows[11].split(",")[-1] == "knee_left" and rows[31].split(",")[-1].count(" ") == 19

    doc = json.loads(export_files(take, "json").parts[0].data)
    assert [f["index"] for f in doc["frames"]] == list(range(45))
    assert doc["frames"][25]["filled"] == ["wrist_right"]
    assert doc["frames"][31]["filled"] == list(JOINT_NAMES)
    assert "filled" not in doc["frames"][0]
    assert doc["frames"][10]["confidence"][Joint.KNEE_LEFT] == 0.0
    assert {p["index"] for p in doc["problems"] if p["reason"] == FILLED_REASON} == {30, 31, 32}
    back = SkeletonSequence.from_dict(doc)  # an older reader takes the filled take as it is
    assert np.isfinite(back.joints).all()

    gltf = pygltflib.GLTF2.load_from_bytes(export_files(take, "gltf").parts[0].data)
    accessor = gltf.accessors[gltf.extras["stc"]["filled"]]
    view = gltf.bufferViews[accessor.bufferView]
    raw = gltf.binary_blob()[view.byteOffset : view.byteOffset + view.byteLength]
    assert np.array_equal(np.frombuffer(raw, "<f4").reshape(45, N_JOINTS) > 0.5, cut)


def test_refuse_names_the_gaps_and_split_writes_each_complete_stretch() -> None:
    take, _, cut = _gappy_take(43)
    for name in FORMATS:
        with pytest.raises(ExportError, match=r"knee_left 3.*30\.\.32.*--gaps fill"):
            export_files(take, name, ExportOptions(gaps="refuse"))
    result = export_files(take, "bvh", ExportOptions(gaps="split", filename="take.bvh"))
    ranges = [(p.first_frame, p.last_frame) for p in result.parts]
    assert ranges == [(0, 9), (13, 24), (26, 29), (33, 44)]
    covered = np.zeros(45, dtype=bool)
    for part in result.parts:
        doc = bvh.Bvh(part.data.decode("utf-8"))
        assert doc.nframes == part.last_frame - part.first_frame + 1
        assert part.filename == f"take_f{part.first_frame:06d}-{part.last_frame:06d}.bvh"
        covered[part.first_frame : part.last_frame + 1] = True
    assert np.array_equal(covered, ~cut.any(axis=1))  # every complete frame, nothing else


def test_keep_leaves_markers_missing_and_rotation_formats_refuse_it() -> None:
    take, _, _ = _gappy_take(44)
    keep = ExportOptions(gaps="keep")
    trc = export_files(take, "trc", keep).parts[0].data.decode().splitlines()
    assert len(trc) == 6 + take.n_frames  # the dropped frames are not invented
    for name in ("bvh", "gltf"):
        with pytest.raises(ExportError, match="cannot leave gaps"):
            export_files(take, name, keep)


def test_fill_refuses_a_joint_never_seen() -> None:
    take = synthetic_take("reach_hold", 8, np.random.default_rng(45))
    joints = take.joints.copy()
    joints[:, Joint.HAND_RIGHT] = np.nan
    blind = SkeletonSequence.from_arrays(joints, FPS, "final")
    with pytest.raises(ExportError, match="hand_right never found"):
        export_files(blind, "bvh")
    assert len(export_files(blind, "csv", ExportOptions(gaps="keep")).parts) == 1
