"""Hands, wrists, feet and ankles of a visual hull: a small correction in each limb's frame.

The ring placement puts an extremity joint at the centroid of the limb's level-set ring a
fixed fraction of the limb scale from its tip (``RingPlacement.hand_ring`` ...).  On a body's
own surface the tip is the fingertip or the toe.  A visual hull from the studio's images is
shorter and blunter there: the tip of the fused hand falls 1-5 cm short of the fingertips, the
foot's tip lies 1.5-3 cm behind the toes and off to the outer corner, and the arm's scale
comes out a few centimetres long.  Every ring measured from such a tip lies
towards the trunk: on sim-50 at 1/4 scale the hull's hands ~5 cm and its wrists ~3 cm up the
arm (arms hanging), its feet ~4 cm behind and its ankles ~2 cm above the skeleton of the
same frames' true meshes (docs/appearance-hull-skeleton.md).  The error is much the same on
every body, motion and studio tried (within 1-2 cm), so it is corrected by a constant offset
per joint kind, in metres, in frames that turn with the limb:

* arm (wrist, hand): ``along`` the forearm (elbow -> wrist, towards the tip), ``forward``
  the body's forward direction made perpendicular to the forearm (the body's up where the
  forearm points forwards), ``outward`` the third axis, pointing away from the body's
  midline for either side;
* leg (ankle, foot): ``along`` the foot (ankle -> foot, horizontal in the body frame),
  ``outward`` horizontal, away from the midline, ``up`` the body's up.

Left and right share one offset, mirrored.  The offsets are fitted on visual hulls of
training bodies against their true meshes' skeletons (``fit_extremity_offsets``; the fit and
its held-out scores are in docs/appearance-hull-skeleton.md); only visual hulls get them
(``HULL_PARAMS`` in ``initial.py``).  Pure functions on arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stc_service.skeleton.body_fit import body_frame
from stc_service.skeleton.joints import Joint

Vec3 = tuple[float, float, float]

ARM_JOINTS: tuple[tuple[Joint, Joint, Joint, float], ...] = (
    # (elbow, wrist, hand, side): side +1 for the left (the body frame's +x), -1 the right
    (Joint.ELBOW_LEFT, Joint.WRIST_LEFT, Joint.HAND_LEFT, 1.0),
    (Joint.ELBOW_RIGHT, Joint.WRIST_RIGHT, Joint.HAND_RIGHT, -1.0),
)
LEG_JOINTS: tuple[tuple[Joint, Joint, float], ...] = (
    # (ankle, foot, side)
    (Joint.ANKLE_LEFT, Joint.FOOT_LEFT, 1.0),
    (Joint.ANKLE_RIGHT, Joint.FOOT_RIGHT, -1.0),
)
EXTREMITIES: tuple[str, ...] = ("wrist", "hand", "ankle", "foot")
"""The corrected joint kinds, in the order of ``ExtremityOffsets`` and of the fit's output."""

_PARALLEL = 0.9
"""|cosine| beyond which a reference direction is too close to the limb's axis to be used"""


@dataclass(frozen=True)
class ExtremityOffsets:
    """Joint minus placed joint, metres, in the limb frames of the module docstring.

    wrist, hand : (along the forearm, forward, outward); ankle, foot : (along the foot,
    outward, up).  All zero: the ring placement unchanged.
    """

    wrist: Vec3 = (0.0, 0.0, 0.0)
    hand: Vec3 = (0.0, 0.0, 0.0)
    ankle: Vec3 = (0.0, 0.0, 0.0)
    foot: Vec3 = (0.0, 0.0, 0.0)

    def matrix(self) -> np.ndarray:
        """(4, 3) float, rows in the order of ``EXTREMITIES``."""
        return np.array([self.wrist, self.hand, self.ankle, self.foot], dtype=np.float64)


def _unit(v: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 and np.isfinite(n) else None


def _perpendicular(reference: np.ndarray, axis: np.ndarray) -> np.ndarray | None:
    if abs(float(reference @ axis)) > _PARALLEL:
        return None
    return _unit(reference - float(reference @ axis) * axis)


def arm_frame(
    elbow: np.ndarray, wrist: np.ndarray, body: np.ndarray, side: float
) -> np.ndarray | None:
    """(3, 3) float, columns (along, forward, outward) of one arm, or None when the elbow or
    wrist is missing.  body : (3, 3) ``body_frame`` columns (x left, y forward, z up)."""
    along = _unit(wrist - elbow)
    if along is None:
        return None
    forward = _perpendicular(body[:, 1], along)
    if forward is None:  # forearm pointing forwards: the body's up stands in
        forward = _perpendicular(body[:, 2], along)
    if forward is None:
        return None
    outward = side * np.cross(forward, along)
    return np.stack([along, forward, outward], axis=1)


def leg_frame(
    ankle: np.ndarray, foot: np.ndarray, body: np.ndarray, side: float
) -> np.ndarray | None:
    """(3, 3) float, columns (along, outward, up) of one foot, or None when the ankle or
    foot is missing.  The foot's direction is taken horizontal in the body frame; a foot
    placed straight below its ankle points the body's forward."""
    up = body[:, 2]
    flat = foot - ankle
    along = _unit(flat - float(flat @ up) * up)
    if along is None:
        along = body[:, 1]
    outward = side * np.cross(up, along)
    return np.stack([along, outward, up], axis=1)


def limb_frames(joints: np.ndarray) -> dict[Joint, np.ndarray]:
    """The frame (3, 3) each extremity joint of joints (20, 3) is corrected in, for the
    joints that have one (none without a body frame)."""
    body = body_frame(joints)
    if body is None:
        return {}
    frames: dict[Joint, np.ndarray] = {}
    for elbow, wrist, hand, side in ARM_JOINTS:
        frame = arm_frame(joints[elbow], joints[wrist], body, side)
        if frame is not None:
            frames[wrist] = frames[hand] = frame
    for ankle, foot, side in LEG_JOINTS:
        frame = leg_frame(joints[ankle], joints[foot], body, side)
        if frame is not None:
            frames[ankle] = frames[foot] = frame
    return frames


def _kinds() -> dict[Joint, int]:
    kinds: dict[Joint, int] = {}
    for _, wrist, hand, _ in ARM_JOINTS:
        kinds[wrist], kinds[hand] = EXTREMITIES.index("wrist"), EXTREMITIES.index("hand")
    for ankle, foot, _ in LEG_JOINTS:
        kinds[ankle], kinds[foot] = EXTREMITIES.index("ankle"), EXTREMITIES.index("foot")
    return kinds


KIND_OF: dict[Joint, int] = _kinds()
"""Each corrected joint's row in ``ExtremityOffsets.matrix``."""


def correct_extremities(joints: np.ndarray, offsets: ExtremityOffsets) -> np.ndarray:
    """joints : (20, 3) float, placed on a visual hull -> (20, 3) with the wrists, hands,
    ankles and feet moved by ``offsets`` in their limb frames (frames from the placed
    joints, all taken before any joint moves); a joint without a frame stays put."""
    table = offsets.matrix()
    out = joints.copy()
    for joint, frame in limb_frames(joints).items():
        if np.isfinite(out[joint]).all():
            out[joint] = joints[joint] + frame @ table[KIND_OF[joint]]
    return out


def extremity_residuals(placed: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reference minus placed joint in the placed joints' limb frames.

    placed, reference : (T, 20, 3) float (NaN where missing).  Returns (residuals (N, 3)
    float, kinds (N,) int: the row of ``EXTREMITIES``), one row per joint and frame with
    both positions and a frame.
    """
    rows, kinds = [], []
    for frame_joints, ref in zip(placed, reference, strict=True):
        for joint, frame in limb_frames(frame_joints).items():
            d = ref[joint] - frame_joints[joint]
            if np.isfinite(d).all():
                rows.append(frame.T @ d)
                kinds.append(KIND_OF[joint])
    return np.reshape(rows, (-1, 3)), np.asarray(kinds, dtype=np.int64)


def fit_extremity_offsets(placed: np.ndarray, reference: np.ndarray) -> ExtremityOffsets:
    """The offsets that move ``placed`` (T, 20, 3) hull joints onto ``reference``
    (T, 20, 3), the same frames' true-mesh joints: per kind, the median residual in the
    limb frame (a median, so that a frame whose ring slipped does not set everyone's
    offset).  Raises ``ValueError`` when a kind has no residual."""
    residuals, kinds = extremity_residuals(placed, reference)
    fitted = []
    for k, name in enumerate(EXTREMITIES):
        mine = residuals[kinds == k]
        if not len(mine):
            raise ValueError(f"no {name} found in both the placed and the reference joints")
        m = np.median(mine, axis=0)
        fitted.append((round(float(m[0]), 4), round(float(m[1]), 4), round(float(m[2]), 4)))
    return ExtremityOffsets(*fitted)


HULL_EXTREMITY_OFFSETS = ExtremityOffsets(
    wrist=(0.0139, 0.0007, -0.0006),
    hand=(0.0403, 0.0001, -0.0026),
    ankle=(0.0072, -0.0006, -0.0118),
    foot=(0.0374, -0.0036, -0.0036),
)
"""The offsets of our reconstructions' visual hulls: ``fit_extremity_offsets`` on the 24
training frames of ``benchmarks/bench_hull_extremities.py --fit`` (sim-50 at 1/4, the default
studio, the four ``BODY_SHAPES`` bodies in walk and squat), none of them the acceptance's
arm-stretch take or a sweep studio.  One set for every image scale: at 1/2 the hands' own fit
is ~1 cm shorter along the forearm, at 1/8 (coarser hulls) ~4 cm longer
(docs/appearance-hull-skeleton.md)."""
