"""The simulated rig's ground truth agrees with what its cameras film."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from drivers.config import CameraConfig
from drivers.sim.actions import make_action
from drivers.sim.body import BODY_SHAPES, BodyModel, Pose, load_body_asset
from drivers.sim.motion import axis_angle
from drivers.sim.render import Renderer, SurfaceMesh
from stc_service.skeleton.joints import Joint
from tests.rigs import small_sim_rig


def _project(cam: CameraConfig, points: np.ndarray) -> np.ndarray:
    rvec, _ = cv2.Rodrigues(cam.R_array)
    pix, _ = cv2.projectPoints(
        points.astype(np.float64), rvec, cam.t_array, cam.K_array, cam.dist_array
    )
    return pix.reshape(-1, 2)


def _inside(mask: np.ndarray, pix: np.ndarray) -> np.ndarray:
    xy = np.round(pix).astype(int)
    h, w = mask.shape
    ok = (xy[:, 0] >= 0) & (xy[:, 0] < w) & (xy[:, 1] >= 0) & (xy[:, 1] < h)
    out = np.zeros(len(xy), dtype=bool)
    out[ok] = mask[xy[ok, 1], xy[ok, 0]]
    return out


@pytest.mark.parametrize(("action", "shape"), [("arm-stretch", "default"), ("squat", "broad")])
def test_ground_truth_joints_project_inside_the_silhouettes(action: str, shape: str) -> None:
    rig = small_sim_rig(n_cameras=8, scale=0.25)
    body = BodyModel(load_body_asset(), BODY_SHAPES[shape])
    motion = make_action(action, body)
    renderer = Renderer(rig.cameras, seed=1)
    for t in (0.0, motion.duration_s / 2):
        posed = body.pose(motion.pose_at(t))
        mesh = SurfaceMesh(posed.vertices, posed.faces, posed.texcoords, posed.material)
        _, masks = renderer.render_with_masks(mesh, frame_index=0)
        for cam in rig.cameras:
            inside = _inside(masks[cam.id], _project(cam, posed.joints))
            # every joint lies inside the body, so it projects into every silhouette
            assert inside.all(), (cam.id, t, [Joint(j).name for j in np.flatnonzero(~inside)])


def test_shoulder_left_is_the_subjects_own_left_in_a_front_camera() -> None:
    """Raise only the left arm; a camera in front of the subject sees it on its right."""
    rig = small_sim_rig(n_cameras=50, scale=0.25)
    asset = load_body_asset()
    body = BodyModel(asset, BODY_SHAPES["default"])
    rotations = np.repeat(np.eye(3)[None], asset.n_bones, axis=0)
    # abduct the left upper arm (at -x) up over the head: rotate about +y (forward)
    rotations[asset.bone_index("upperarm01.L")] = axis_angle(np.array([0.0, 1.0, 0.0]), 2.2)
    posed = body.pose(Pose(np.zeros(3), rotations))
    hand_l, hand_r = posed.joints[Joint.HAND_LEFT], posed.joints[Joint.HAND_RIGHT]
    assert hand_l[2] > posed.joints[Joint.HEAD, 2] > hand_r[2]

    forward = np.array([0.0, 1.0, 0.0])
    front = max(rig.cameras, key=lambda c: float(c.center @ forward) / np.linalg.norm(c.center))
    assert float(front.center @ forward) / np.linalg.norm(front.center) > 0.9
    renderer = Renderer([front], seed=0)
    mesh = SurfaceMesh(posed.vertices, posed.faces, posed.texcoords, posed.material)
    _, masks = renderer.render_with_masks(mesh, frame_index=0)
    mask = masks[front.id]

    # the raised hand is where the image shows the person, the lowered side's mirror is empty
    pix = _project(
        front, np.stack([hand_l, hand_r, posed.joints[Joint.HEAD], posed.joints[Joint.HIP_CENTER]])
    )
    assert _inside(mask, pix[:2]).all()
    mirrored = hand_l * np.array([-1.0, 1.0, 1.0])  # where a raised right hand would be
    assert not _inside(mask, _project(front, mirrored[None]))[0]
    # in the viewer's frame (image up = head above the hips) the raised arm is on the right
    up = pix[2] - pix[3]
    viewer_right = np.array([-up[1], up[0]])
    assert float((pix[0] - pix[2]) @ viewer_right) > 0
