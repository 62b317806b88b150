"""A bulky upper arm pulls its shoulder in (``RingPlacement.shoulder_bulk``).

On the muscular heavy man the upper arm's rings measure 2.2-2.3 forearm radii (ordinary arms
1.5-1.9) and the shoulders placed from their line sit 3-5 cm too far out and 2 cm behind
the truth (docs/skeleton-method.md, sixth round).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from benchmarks import skeleton_protocol as protocol
from benchmarks.shoulder_bulk_protocol import BULK_RATIOS, fit_shoulder_bulk
from stc_service.skeleton.initial import (
    OWN_ARM_PLACEMENT,
    SHOULDER_BULK,
    InitialParams,
    initial_skeleton,
    upper_arm_bulk,
)
from stc_service.skeleton.joints import Joint
from stc_service.skeleton.mesh import clean_mesh, coarsen_mesh
from stc_service.skeleton.segment import Limb, SegmentParams, segment_body
from tests import scan_checks
from tests.conftest import SHARED_DATA

SHOULDERS = [Joint.SHOULDER_LEFT, Joint.SHOULDER_RIGHT]
WITHOUT = InitialParams(
    rings=dataclasses.replace(OWN_ARM_PLACEMENT, shoulder_bulk=None), correction=None
)
WITH = InitialParams(rings=OWN_ARM_PLACEMENT, correction=None)


def test_a_bodys_own_surface_gets_the_shift() -> None:
    assert OWN_ARM_PLACEMENT.shoulder_bulk == SHOULDER_BULK


@functools.cache
def _walk_frame(shape: str) -> protocol.Cell:
    walk = next(m for m in protocol.PROTOCOL_MOTIONS if m.name == "walk")
    return protocol.make_cell(shape, walk, n_frames=1, fps=30.0)


def _bulk(cell: protocol.Cell) -> list[float]:
    params = SegmentParams()
    working = coarsen_mesh(clean_mesh(cell.vertices[0], cell.faces), params.max_graph_vertices)
    seg = segment_body(working, params, np.array([0.0, 1.0, 0.0]))
    return [
        upper_arm_bulk(seg, limb, OWN_ARM_PLACEMENT, SHOULDER_BULK[0])
        for limb in (Limb.ARM_L, Limb.ARM_R)
    ]


def test_a_bulky_upper_arm_pulls_its_shoulders_in() -> None:
    cell = _walk_frame("muscular-heavy-man")
    vertices, truth = cell.vertices[0], cell.truth[0]
    assert min(_bulk(cell)) > 0.01  # measured 1.46 / 1.50 cm beyond 1.9 forearm radii
    before = initial_skeleton(vertices, cell.faces, WITHOUT)
    after = initial_skeleton(vertices, cell.faces, WITH)
    err_before = np.linalg.norm(before.joints[SHOULDERS] - truth[SHOULDERS], axis=1)
    err_after = np.linalg.norm(after.joints[SHOULDERS] - truth[SHOULDERS], axis=1)
    print(f"\nmuscular heavy man, walk: shoulders {err_before * 100} -> {err_after * 100} cm")
    assert (err_after < err_before - 0.01).all()  # measured 6.1 / 7.9 -> 4.6 / 5.8 cm

    def width(joints: np.ndarray) -> float:
        return float(np.linalg.norm(joints[Joint.SHOULDER_LEFT] - joints[Joint.SHOULDER_RIGHT]))

    # too wide by 8.4 cm before, 3.8 after
    assert abs(width(after.joints) - width(truth)) < abs(width(before.joints) - width(truth)) - 0.03


@pytest.mark.parametrize("shape", ["slim-woman", "heavy-man"])
def test_an_ordinary_or_fat_arm_is_not_bulky(shape: str) -> None:
    """A heavy arm is thick all along (its forearm too): its shoulders stay where they were."""
    cell = _walk_frame(shape)
    assert _bulk(cell) == [0.0, 0.0]
    before = initial_skeleton(cell.vertices[0], cell.faces, WITHOUT)
    after = initial_skeleton(cell.vertices[0], cell.faces, WITH)
    np.testing.assert_array_equal(before.joints, after.joints)


def test_the_fit_recovers_a_known_shift_and_ignores_outward_noise() -> None:
    rng = np.random.default_rng(11)
    forearm = rng.uniform(0.025, 0.04, (300, 1)) * np.ones((1, 2))
    upper = forearm * rng.uniform(1.5, 2.4, (300, 1)) + rng.normal(0.0, 0.001, (300, 2))
    bulk = np.maximum(0.0, upper - 2.0 * forearm).min(axis=1)
    noise = rng.normal(0.0, 0.003, (300, 2, 2))
    error = np.stack([1.5 * bulk, -1.2 * bulk], axis=1)[:, None, :] + noise  # out and behind
    ratio, inward, forward = fit_shoulder_bulk(upper, forearm, error)
    assert ratio == 2.0 and ratio in BULK_RATIOS
    assert abs(inward - 1.5) < 0.15 and abs(forward - 1.2) < 0.15
    # arms placed too far *in* where bulky: no outward shift is fitted
    ratio, inward, forward = fit_shoulder_bulk(upper, forearm, -error)
    assert inward == 0.0 and forward == 0.0
    # no arm beyond any ratio: no shift
    assert fit_shoulder_bulk(forearm * 1.6, forearm, noise)[1:] == (0.0, 0.0)
    # one bulky arm (a loose sleeve) is not a bulky body
    one_sided = np.column_stack([upper[:, 0], forearm[:, 1] * 1.6])
    assert fit_shoulder_bulk(one_sided, forearm, error)[1:] == (0.0, 0.0)


def test_one_bulky_sleeve_moves_no_shoulder_on_a_scan() -> None:
    """The jumper's loose sleeve measures 2.2 cm of bulk on one arm in 2 of 10 frames; judged
    arm by arm it moved that shoulder 4.6 cm in those frames alone."""
    path = SHARED_DATA / "scans" / "pjump.npz"
    if not path.is_file():
        pytest.skip(f"scan {path} not present (real data, only in the team checkout)")
    vertices, faces = scan_checks.read_scan(path)
    params = SegmentParams()
    for v in vertices[30:32]:  # left upper arm 1.8 and 2.2 cm beyond 1.9 forearm radii
        working = coarsen_mesh(clean_mesh(v, faces), params.max_graph_vertices)
        seg = segment_body(working, params, np.array([0.0, 1.0, 0.0]))
        ratio = SHOULDER_BULK[0]
        assert upper_arm_bulk(seg, Limb.ARM_L, OWN_ARM_PLACEMENT, ratio) > 0.015
        assert upper_arm_bulk(seg, Limb.ARM_R, OWN_ARM_PLACEMENT, ratio) == 0.0
        with_bulk = initial_skeleton(v, faces, WITH)
        without = initial_skeleton(v, faces, WITHOUT)
        np.testing.assert_array_equal(with_bulk.joints[SHOULDERS], without.joints[SHOULDERS])
