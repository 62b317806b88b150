"""Keyframed motions of the MakeHuman rig, and the rotation helpers that build them.

A :class:`Motion` holds uniformly sampled poses (root translation + local bone rotations,
the convention of :class:`drivers.sim.body.Pose`) and interpolates between them: the root
linearly, rotations by quaternion slerp. Only bones that ever leave the rest pose are stored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from drivers.sim.body import Pose

_IDENTITY_TOLERANCE = 1e-9


def axis_angle(axis: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    """Rotation matrices about ``axis`` by ``angle`` (radians, right-handed).

    axis : (3,) or (..., 3) float (normalised here), angle : scalar or (...,) -> (..., 3, 3)
    """
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = np.asarray(angle, dtype=np.float64)
    shape = np.broadcast_shapes(axis.shape[:-1], angle.shape)
    vectors = np.broadcast_to(axis, (*shape, 3)) * np.broadcast_to(angle, shape)[..., None]
    return Rotation.from_rotvec(vectors.reshape(-1, 3)).as_matrix().reshape(*shape, 3, 3)


def swing_rotation(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The smallest rotation that turns direction ``source`` into direction ``target``.

    source, target : (..., 3) float, any length > 0 -> (..., 3, 3)
    Opposite directions turn by pi about an axis perpendicular to ``source``.
    """
    a = np.asarray(source, dtype=np.float64)
    b = np.asarray(target, dtype=np.float64)
    a, b = np.broadcast_arrays(a, b)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    cross = np.cross(a, b)
    sine = np.linalg.norm(cross, axis=-1)
    cosine = np.einsum("...i,...i->...", a, b)
    angle = np.arctan2(sine, cosine)
    # antiparallel: any axis perpendicular to a will do
    fallback = np.cross(a, np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    axis = np.where((sine > 1e-12)[..., None], cross, fallback)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    return axis_angle(axis, angle)


def matrices_to_quaternions(rotations: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (x, y, z, w)."""
    shape = rotations.shape[:-2]
    return Rotation.from_matrix(rotations.reshape(-1, 3, 3)).as_quat().reshape(*shape, 4)


def quaternions_to_matrices(quaternions: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w) -> (..., 3, 3) rotation matrices."""
    shape = quaternions.shape[:-1]
    return Rotation.from_quat(quaternions.reshape(-1, 4)).as_matrix().reshape(*shape, 3, 3)


def slerp(q0: np.ndarray, q1: np.ndarray, fraction: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions along the shorter arc.

    q0, q1 : (..., 4) float, fraction : scalar or (...,) in [0, 1] -> (..., 4)
    """
    fraction = np.asarray(fraction, dtype=np.float64)[..., None]
    dot = np.einsum("...i,...i->...", q0, q1)[..., None]
    q1 = np.where(dot < 0.0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sine = np.sin(theta)
    close = sine < 1e-6
    safe = np.where(close, 1.0, sine)
    w0 = np.where(close, 1.0 - fraction, np.sin((1.0 - fraction) * theta) / safe)
    w1 = np.where(close, fraction, np.sin(fraction * theta) / safe)
    out = w0 * q0 + w1 * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


@dataclass(frozen=True, eq=False)
class Motion:
    """Poses sampled at ``fps``, interpolated in between.

    root_translations : (T, 3) float, metres (``Pose.root_translation`` per frame)
    animated_bones : (A,) int, the bones that move; all others stay at rest
    quaternions : (T, A, 4) float, their local rotations (x, y, z, w)
    n_bones : bones of the rig
    loop : if True, time wraps around (the last frame equals the first); else it is held
        at the ends
    """

    name: str
    fps: float
    root_translations: np.ndarray
    animated_bones: np.ndarray
    quaternions: np.ndarray
    n_bones: int
    loop: bool = False

    def __post_init__(self) -> None:
        n_frames = len(self.root_translations)
        if n_frames < 1 or self.quaternions.shape[:2] != (n_frames, len(self.animated_bones)):
            raise ValueError(
                "motion needs root_translations (T, 3) and quaternions (T, A, 4) with T >= 1, "
                f"got {self.root_translations.shape} and {self.quaternions.shape}"
            )
        if not self.fps > 0:
            raise ValueError(f"fps must be positive, got {self.fps}")

    @classmethod
    def from_frames(
        cls,
        name: str,
        fps: float,
        root_translations: np.ndarray,
        rotations: np.ndarray,
        *,
        loop: bool = False,
    ) -> Motion:
        """Build from per-frame local rotations (T, B, 3, 3) and root translations (T, 3)."""
        rotations = np.asarray(rotations, dtype=np.float64)
        deviation = np.abs(rotations - np.eye(3)).max(axis=(0, 2, 3))
        animated = np.flatnonzero(deviation > _IDENTITY_TOLERANCE)
        return cls(
            name=name,
            fps=float(fps),
            root_translations=np.asarray(root_translations, dtype=np.float64),
            animated_bones=animated,
            quaternions=matrices_to_quaternions(rotations[:, animated]),
            n_bones=rotations.shape[1],
            loop=loop,
        )

    @property
    def n_frames(self) -> int:
        return len(self.root_translations)

    @property
    def duration_s(self) -> float:
        """Time from the first to the last frame."""
        return (self.n_frames - 1) / self.fps

    def _frame_positions(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        position = np.asarray(times, dtype=np.float64) * self.fps
        last = self.n_frames - 1
        if self.loop and last > 0:
            position = np.mod(position, last)
        position = np.clip(position, 0.0, last)
        lower = np.minimum(np.floor(position).astype(np.intp), max(last - 1, 0))
        upper = np.minimum(lower + 1, last)
        return lower, upper, position - lower

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Root translations (N, 3) and local rotations (N, B, 3, 3) at times (N,) seconds."""
        lower, upper, fraction = self._frame_positions(np.atleast_1d(times))
        roots = self.root_translations[lower] + fraction[:, None] * (
            self.root_translations[upper] - self.root_translations[lower]
        )
        rotations = np.broadcast_to(np.eye(3), (len(lower), self.n_bones, 3, 3)).copy()
        if len(self.animated_bones):
            quaternions = slerp(self.quaternions[lower], self.quaternions[upper], fraction[:, None])
            rotations[:, self.animated_bones] = quaternions_to_matrices(quaternions)
        return roots, rotations

    def pose_at(self, t: float) -> Pose:
        """The pose at time t seconds (clamped to the clip, or wrapped if it loops)."""
        if not math.isfinite(t):
            raise ValueError(f"motion time must be finite, got {t}")
        roots, rotations = self.sample(np.array([t]))
        return Pose(roots[0], rotations[0])

    def frame_times(self, fps: float | None = None) -> np.ndarray:
        """Times (N,) that cover the motion at ``fps`` (its own rate by default)."""
        rate = self.fps if fps is None else fps
        return np.arange(int(math.floor(self.duration_s * rate + 1e-9)) + 1) / rate
