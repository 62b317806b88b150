"""The colour-informed step's hull on the volume's sides (``HullParams.beyond_volume``).

A sliver of slack reaching the capture volume's side made the colour-informed step's own
hull refuse (OUTSIDE_VOLUME), and the step then added nothing: dark/two-piece lost its
black trousers in every view that sees them against the black floor and its first attempt
collapsed (docs/appearance-cases.md). Cut to the volume, the hull keeps the body as it was
and the step brings the legs back.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from drivers.config import load_rig
from drivers.sim.appearance_sweep import SweepCase, render_case
from stc_service.jobs.capture_io import camera_calibs, volume_box
from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.errors import FailureReason, ReconstructionError
from stc_service.reconstruction.hull import HullParams, SilhouetteView, VolumeBox, visual_hull
from stc_service.reconstruction.pipeline import ReconstructionParams, silhouettes_of
from stc_service.reconstruction.silhouette import signed_distance

WIDTH, HEIGHT, FOCAL = 160, 120, 150.0
VOLUME = VolumeBox((-1.0, -1.0, 0.0), (1.0, 1.0, 2.3))


def _ring_cameras(n: int) -> list[CameraCalib]:
    """``n`` pinhole cameras on three rings 3.5 m out, looking at (0, 0, 0.9)."""
    cams = []
    target = np.array([0.0, 0.0, 0.9])
    for k in range(n):
        angle = 2 * np.pi * k / n
        center = np.array([3.5 * np.cos(angle), 3.5 * np.sin(angle), (0.5, 1.5, 2.6)[k % 3]])
        forward = (target - center) / np.linalg.norm(target - center)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        R = np.stack([right, np.cross(forward, right), forward])
        K = np.array([[FOCAL, 0, WIDTH / 2], [0, FOCAL, HEIGHT / 2], [0, 0, 1]])
        cams.append(CameraCalib(f"c{k:02d}", K, np.zeros(5), R, -R @ center, WIDTH, HEIGHT))
    return cams


def _spheres_mask(cam: CameraCalib, spheres: list[tuple[np.ndarray, float]]) -> np.ndarray:
    """Pixels whose ray meets any of the spheres (centre (3,), radius m): (H, W) bool."""
    cols, rows = np.meshgrid(np.arange(cam.width, dtype=np.float64), np.arange(cam.height))
    xy = np.column_stack(
        [(cols.ravel() - cam.K[0, 2]) / FOCAL, (rows.ravel() - cam.K[1, 2]) / FOCAL]
    )
    rays = np.column_stack([xy, np.ones(len(xy))]) @ cam.R
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    hit = np.zeros(len(rays), bool)
    for centre, radius in spheres:
        oc = cam.center - centre
        b = rays @ oc
        hit |= b * b - (oc @ oc - radius * radius) > 0
    return hit.reshape(cam.height, cam.width)


def _views(spheres: list[tuple[np.ndarray, float]]) -> list[SilhouetteView]:
    return [
        SilhouetteView(cam, signed_distance(_spheres_mask(cam, spheres)))
        for cam in _ring_cameras(18)
    ]


def _inside_points(params: HullParams, views: list[SilhouetteView]) -> np.ndarray:
    hull = visual_hull(views, VOLUME, params)
    return hull.centres(np.argwhere(hull.inside()))


def test_a_sliver_to_the_volumes_side_is_cut_and_the_body_kept() -> None:
    """A body (a 0.3 m sphere at 0.9 m) and a sliver of slack (a 6 cm ball on the -y side
    of the volume, as dark/two-piece's 45 voxels at 1/4). The person's hull refuses it;
    the cut hull keeps every body voxel of the body-only hull and drops the sliver's
    voxels on the side, none of its points within a voxel of the volume's faces."""
    body = (np.array([0.0, 0.0, 0.9]), 0.3)
    sliver = (np.array([0.0, -0.97, 1.3]), 0.06)
    params = HullParams(voxel_size=0.02, levels=3, max_missed_views=1)
    with pytest.raises(ReconstructionError) as raised:
        visual_hull(_views([body, sliver]), VOLUME, params)
    assert raised.value.reason is FailureReason.OUTSIDE_VOLUME
    assert "-y" in str(raised.value)

    cut = _inside_points(replace(params, beyond_volume="cut"), _views([body, sliver]))
    alone = _inside_points(params, _views([body]))
    kept = {tuple(p) for p in np.rint(cut / 0.01).astype(int)}
    assert all(tuple(p) in kept for p in np.rint(alone / 0.01).astype(int))  # every one
    near_body = np.linalg.norm(cut - body[0], axis=1) < 0.4
    assert near_body.sum() <= 1.01 * len(alone)  # and hardly more (the cones' crossings)
    lo, hi = np.asarray(VOLUME.lo), np.asarray(VOLUME.hi)
    assert (cut[:, :2] >= lo[:2] + 0.02).all() and (cut[:, :2] <= hi[:2] - 0.02).all()
    # the sliver inside the volume stays (the person's own hull checks the silhouettes
    # the step adds): it is cut, not dropped
    assert (~near_body).sum() > 0


def test_a_hull_only_on_the_volumes_side_is_no_person() -> None:
    """Nothing left once cut: a clear NO_PERSON, not an empty hull."""
    sliver = (np.array([0.0, -0.985, 1.3]), 0.02)
    params = HullParams(voxel_size=0.02, levels=3, max_missed_views=1, beyond_volume="cut")
    with pytest.raises(ReconstructionError) as raised:
        visual_hull(_views([sliver]), VOLUME, params)
    assert raised.value.reason is FailureReason.NO_PERSON


SIM_50 = Path(__file__).resolve().parent.parent / "rig_config" / "sim-50.yaml"


@pytest.mark.slow
def test_dark_two_piece_keeps_its_legs_on_the_rules_fine_voxels() -> None:
    """dark/two-piece, all 50 sim cameras at 1/8, the first attempt (no fill), the rule on
    1 cm voxels (``voxel_px`` 0.5: the voxel it takes at 1/4, where the frame collapsed).
    The plates and trim lose the black trousers (21 % of the person missing in the median
    view); with the rule's hull refusing the volume's side the rule added nothing (21.4 %,
    measured); cut to the volume it brings the legs back (8.2 %)."""
    rig = load_rig(SIM_50, render_scale=0.125)
    cameras = camera_calibs(rig)
    frame = render_case(SweepCase("dark", "two-piece"), rig, (1.0,))[0]
    now = ReconstructionParams(volume=volume_box(rig), refine=None, fill=None)
    assert now.informative is not None
    params = replace(now, informative=replace(now.informative, voxel_px=0.5))
    masks, _ = silhouettes_of(frame.images, frame.plates, cameras, params, {})
    missing = [
        float((frame.masks[c.id] & ~masks[c.id]).sum()) / max(int(frame.masks[c.id].sum()), 1)
        for c in cameras
    ]
    assert float(np.median(missing)) < 0.12
