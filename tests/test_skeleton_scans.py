"""The skeleton on real captured people (../shared/data/scans): truth-free checks.

The scans have no joint truth, so what is checked is what must hold on any person
(``tests/scan_checks.py``): every joint in every frame, no left/right flip from frame to
frame, each hip and shoulder nearer the root of its own thigh / upper arm than the other's,
every joint inside the surface, bone lengths steady.  A run of consecutive frames of each
take goes through the product's steps (per-frame skeleton, left/right alignment, temporal
adjustment); ``benchmarks/bench_scans.py`` runs every frame and draws the pictures in docs/.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from benchmarks.skeleton_protocol import final_stage
from stc_service.skeleton.initial import SURFACE_PARAMS, initial_skeleton
from stc_service.skeleton.joints import JOINT_NAMES
from tests import scan_checks
from tests.conftest import SHARED_DATA

SCANS = SHARED_DATA / "scans"
TAKES = {"pdance": (0, 14), "pjump": (30, 10)}
"""(first frame, number of consecutive frames) checked per take"""
MAX_BONE_CV = 0.03
TRUNK_AND_LIMB_JOINTS = [j for j in range(20) if JOINT_NAMES[j] != "head"]
"""joints held to be inside the surface: all but the head, whose joint on pjump sits on a thin
sheet of the scan's head in some frames (docs/skeleton-method.md)"""


@functools.cache
def _run(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[list[str]]]:
    """(vertices (T, V, 3), faces, initial joints (T, 20, 3), final joints, wrong-side names
    per frame) for the checked frames of one take."""
    vertices, faces = scan_checks.read_scan(SCANS / f"{name}.npz")
    first, count = TAKES[name]
    vertices = vertices[first : first + count]
    joints, confidence, wrong = [], [], []
    for v in vertices:
        sk = initial_skeleton(v, faces, SURFACE_PARAMS)  # what an imported surface gets
        joints.append(sk.joints)
        confidence.append(sk.confidence)
        wrong.append(scan_checks.wrong_side(sk.joints, v, sk.labels))
    initial = np.array(joints)
    return vertices, faces, initial, final_stage(initial, np.array(confidence)), wrong


def _needs_scan(name: str) -> Path:
    path = SCANS / f"{name}.npz"
    if not path.is_file():
        pytest.skip(f"scan {path} not present (real data, only in the team checkout)")
    return path


@pytest.mark.parametrize("name", list(TAKES))
def test_every_joint_every_frame_and_no_flips(name: str) -> None:
    _needs_scan(name)
    _, _, initial, final, _ = _run(name)
    assert np.isfinite(initial).all(), "a per-frame skeleton misses joints"
    assert np.isfinite(final).all()
    flips = np.flatnonzero(scan_checks.flip_frames(final))
    assert flips.size == 0, f"{name}: left/right flips after frames {flips.tolist()}"


@pytest.mark.parametrize("name", list(TAKES))
def test_hips_and_shoulders_sit_on_the_side_of_their_own_limb(name: str) -> None:
    _needs_scan(name)
    *_, wrong = _run(name)
    bad = {k: w for k, w in enumerate(wrong) if w}
    assert not bad, f"{name}: limb roots on the other limb's side in frames {bad}"


@pytest.mark.parametrize("name", list(TAKES))
def test_joints_inside_the_surface_and_bones_steady(name: str) -> None:
    _needs_scan(name)
    vertices, faces, _, final, _ = _run(name)
    inside = np.array(
        [scan_checks.inside_surface(j, v, faces) for j, v in zip(final, vertices, strict=True)]
    )
    outside = {
        JOINT_NAMES[j]: int((~inside[:, j]).sum())
        for j in TRUNK_AND_LIMB_JOINTS
        if not inside[:, j].all()
    }
    print(f"\n{name}: head outside the surface in {int((~inside[:, 3]).sum())} frames")
    assert not outside, f"{name}: joints outside the surface (frames per joint) {outside}"
    cv = scan_checks.bone_length_cv(final)
    print(f"\n{name}: bone-length CV mean {cv.mean() * 100:.2f} %, max {cv.max() * 100:.2f} %")
    assert cv.max() < MAX_BONE_CV, f"{name}: a bone's length varies by {cv.max() * 100:.1f} %"
