"""Built-in procedural actions of the simulated person.

* ``arm-stretch`` (the action of the paper): the arms rise from the sides, sideways, to
  overhead, come down to shoulder height, out to the sides, and back down; about 2.8 s.
* ``walk``: four steps along +y through the middle of the volume, feet planted (two-bone
  inverse kinematics per leg), arms swinging; then the same walk backwards to the start, so
  the cycle loops; about 6 s.
* ``squat``: feet planted, hips down and back, trunk leaning forward, arms forward; about 3 s.

Three more (:data:`ARM_ACTIONS`, standing, feet planted; the skeleton protocol's arm poses,
``benchmarks/skeleton_protocol.py``, so that leaving one motion out still leaves every arm pose
in the training set):

* ``arms-forward``: both arms rise in front to shoulder height, hold, and come back; 3 s.
* ``arms-raised``: both arms rise in front all the way overhead and come back; 3 s.
* ``arms-crossed``: the arms fold across the front of the trunk (upper arms forward and in,
  elbows bent, the forearms crossing in front of the chest) and open again; 3 s.

All of them scale with the body (leg length, shoulder width), keep the feet on the floor, stay
inside x, y in [-1, 1] m and below 2.3 m for the shapes of ``BODY_SHAPES``, and loop
(the last frame equals the first).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from drivers.sim.body import BodyModel
from drivers.sim.motion import Motion, axis_angle, swing_rotation

ACTIONS: tuple[str, ...] = ("arm-stretch", "walk", "squat")
"""The actions the calibration and the acceptance tests use."""
ARM_ACTIONS: tuple[str, ...] = ("arms-forward", "arms-raised", "arms-crossed")
"""Standing arm poses that the skeleton protocol adds (not calibrated on)."""
SAMPLE_FPS = 60.0
"""Keyframe rate of the procedural actions (poses in between are interpolated)."""

_X = np.array([1.0, 0.0, 0.0])
_Y = np.array([0.0, 1.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])
_SIDES = (("L", -1.0), ("R", 1.0))
"""Bone suffix and the sign of x on that side (the subject's left is at -x)."""


def _smooth_keys(u: np.ndarray, keys: list[tuple[float, float]]) -> np.ndarray:
    """Piecewise smoothstep through (u, value) keys: C1, at rest at every key.

    u : (T,) in [keys[0][0], keys[-1][0]] -> (T,)
    """
    times = np.array([k[0] for k in keys])
    values = np.array([k[1] for k in keys])
    segment = np.clip(np.searchsorted(times, u, side="right") - 1, 0, len(keys) - 2)
    local = np.clip((u - times[segment]) / (times[segment + 1] - times[segment]), 0.0, 1.0)
    eased = local * local * (3.0 - 2.0 * local)
    return values[segment] + eased * (values[segment + 1] - values[segment])


def _minimum_jerk(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u * u)


class _PoseFrames:
    """Per-frame bone rotations, given as world (global) or local, turned into local ones."""

    def __init__(self, body: BodyModel, n_frames: int) -> None:
        self.body = body
        self.n_frames = n_frames
        self.root_translations = np.zeros((n_frames, 3))
        self._global: dict[int, np.ndarray] = {}
        self._local: dict[int, np.ndarray] = {}

    def set_global(self, bone: str, rotations: np.ndarray) -> None:
        self._global[self.body.bone_index(bone)] = np.broadcast_to(rotations, (self.n_frames, 3, 3))

    def set_local(self, bone: str, rotations: np.ndarray) -> None:
        self._local[self.body.bone_index(bone)] = np.broadcast_to(rotations, (self.n_frames, 3, 3))

    def local_rotations(self) -> np.ndarray:
        """(T, B, 3, 3): explicit globals win, then explicit locals; others follow the parent."""
        n_bones = self.body.n_bones
        local = np.broadcast_to(np.eye(3), (self.n_frames, n_bones, 3, 3)).copy()
        world = np.empty_like(local)
        for bone, parent in enumerate(self.body.parents):
            parent_world = world[:, parent] if parent >= 0 else np.eye(3)
            if bone in self._global:
                world[:, bone] = self._global[bone]
                local[:, bone] = np.swapaxes(parent_world, -1, -2) @ world[:, bone]
            else:
                if bone in self._local:
                    local[:, bone] = self._local[bone]
                world[:, bone] = parent_world @ local[:, bone]
        return local

    def motion(self, name: str, fps: float) -> Motion:
        return Motion.from_frames(
            name, fps, self.root_translations, self.local_rotations(), loop=True
        )


class _Limbs:
    """Rest geometry of the body that the actions need (joint-to-joint vectors)."""

    def __init__(self, body: BodyModel) -> None:
        self.body = body
        self.hip_mid = (self.head("upperleg01.L") + self.head("upperleg01.R")) / 2

    def head(self, bone: str) -> np.ndarray:
        return self.body.rest_heads[self.body.bone_index(bone)]

    def upper_arm(self, side: str) -> np.ndarray:
        return self.head(f"lowerarm01.{side}") - self.head(f"upperarm01.{side}")

    def forearm(self, side: str) -> np.ndarray:
        return self.head(f"wrist.{side}") - self.head(f"lowerarm01.{side}")

    def thigh(self, side: str) -> np.ndarray:
        return self.head(f"lowerleg01.{side}") - self.head(f"upperleg01.{side}")

    def shank(self, side: str) -> np.ndarray:
        return self.head(f"foot.{side}") - self.head(f"lowerleg01.{side}")


def _arm_rotations(
    frames: _PoseFrames,
    limbs: _Limbs,
    side: str,
    sign: float,
    abduction: np.ndarray,
    flexion: np.ndarray,
    elbow_bend_deg: float | np.ndarray,
) -> None:
    """Point one arm: ``abduction`` (rad, from hanging down, sideways in the coronal plane),
    then ``flexion`` (rad, forward about the world x axis); the elbow bent by ``elbow_bend_deg``
    (degrees, one for all frames or (T,)).
    """
    hanging = np.stack(
        [sign * np.sin(abduction), np.zeros_like(abduction), -np.cos(abduction)], axis=-1
    )
    direction = np.einsum("tij,tj->ti", axis_angle(_X, flexion), hanging)
    upper = swing_rotation(limbs.upper_arm(side), direction)
    upper_rest, fore_rest = limbs.upper_arm(side), limbs.forearm(side)
    rest_bend = math.acos(
        float(
            np.dot(upper_rest, fore_rest) / np.linalg.norm(upper_rest) / np.linalg.norm(fore_rest)
        )
    )
    hinge = np.cross(upper_rest, fore_rest)
    # unbend the elbow about its own hinge axis (in the upper arm's frame), then follow it
    elbow = axis_angle(hinge, np.radians(elbow_bend_deg) - rest_bend)
    for bone in ("upperarm01", "upperarm02"):
        frames.set_global(f"{bone}.{side}", upper)
    for bone in ("lowerarm01", "lowerarm02"):
        frames.set_global(f"{bone}.{side}", upper @ elbow)


def _leg_rotations(
    frames: _PoseFrames, limbs: _Limbs, side: str, hip: np.ndarray, ankle: np.ndarray
) -> None:
    """Two-bone IK: thigh and shank so that the ankle reaches ``ankle`` (T, 3) from the posed
    hip joint ``hip`` (T, 3), knee bending forward (+y); the foot stays flat."""
    thigh, shank = limbs.thigh(side), limbs.shank(side)
    l1, l2 = float(np.linalg.norm(thigh)), float(np.linalg.norm(shank))
    reach = ankle - hip
    distance = np.clip(np.linalg.norm(reach, axis=-1), abs(l1 - l2) + 1e-4, (l1 + l2) * 0.9995)
    along = reach / np.linalg.norm(reach, axis=-1, keepdims=True)
    forward = _Y - np.einsum("ti,i->t", along, _Y)[:, None] * along
    forward /= np.linalg.norm(forward, axis=-1, keepdims=True)
    cos_hip = np.clip((l1 * l1 + distance * distance - l2 * l2) / (2 * l1 * distance), -1.0, 1.0)
    hip_angle = np.arccos(cos_hip)
    knee = hip + l1 * (np.cos(hip_angle)[:, None] * along + np.sin(hip_angle)[:, None] * forward)
    ankle_reached = hip + distance[:, None] * along
    thigh_rotation = swing_rotation(thigh, knee - hip)
    shank_rotation = swing_rotation(shank, ankle_reached - knee)
    for bone in ("upperleg01", "upperleg02"):
        frames.set_global(f"{bone}.{side}", thigh_rotation)
    for bone in ("lowerleg01", "lowerleg02"):
        frames.set_global(f"{bone}.{side}", shank_rotation)
    frames.set_global(f"foot.{side}", np.eye(3))


def _place_hips(frames: _PoseFrames, limbs: _Limbs, hip_mid: np.ndarray) -> None:
    """Root translation that puts the hip midpoint at ``hip_mid`` (T, 3), pelvis upright."""
    frames.root_translations = hip_mid - limbs.hip_mid


def _posed_hip(limbs: _Limbs, hip_mid: np.ndarray, side: str) -> np.ndarray:
    return hip_mid + (limbs.head(f"upperleg01.{side}") - limbs.hip_mid)


def _arm_stretch(body: BodyModel, period_s: float) -> Motion:
    n = int(round(period_s * SAMPLE_FPS)) + 1
    u = np.linspace(0.0, 1.0, n)
    frames = _PoseFrames(body, n)
    limbs = _Limbs(body)
    degrees = [(0.0, 12.0), (0.35, 168.0), (0.5, 168.0), (0.7, 90.0), (0.82, 90.0), (1.0, 12.0)]
    abduction = np.radians(_smooth_keys(u, degrees))
    flexion = np.zeros(n)
    # the shoulder girdle lifts a little when the arms go overhead
    shrug = np.radians(12.0) * np.clip((abduction - math.pi / 2) / (math.pi / 2), 0.0, 1.0)
    for side, sign in _SIDES:
        frames.set_local(f"clavicle.{side}", axis_angle(_Y, -sign * shrug))
        _arm_rotations(frames, limbs, side, sign, abduction, flexion, elbow_bend_deg=8.0)
    return frames.motion("arm-stretch", SAMPLE_FPS)


def _walk(body: BodyModel, swing_s: float) -> Motion:
    limbs = _Limbs(body)
    leg = body.leg_length_m()
    step = 0.44 * leg
    """How far a swinging foot lands ahead of the standing one."""
    support_s = 0.25 * swing_s
    """Double support between two swings (both feet down)."""
    pause_s = 0.4 * swing_s
    # in units of ``step``: R to 1, L to 2, R to 3, L closes beside it; the hips travel 3 steps
    plan = [("R", 0.0, 1.0), ("L", 0.0, 2.0), ("R", 1.0, 3.0), ("L", 2.0, 3.0)]
    n = int(round((2 * pause_s + len(plan) * swing_s + (len(plan) - 1) * support_s) * SAMPLE_FPS))
    t = np.arange(n + 1) / SAMPLE_FPS
    foot = {"L": np.zeros(n + 1), "R": np.zeros(n + 1)}
    lift = {"L": np.zeros(n + 1), "R": np.zeros(n + 1)}
    for i, (side, start, end) in enumerate(plan):
        phase = np.clip((t - pause_s - i * (swing_s + support_s)) / swing_s, 0.0, 1.0)
        moving = (phase > 0.0) & (phase < 1.0)
        foot[side] = np.where(phase > 0.0, start + (end - start) * _minimum_jerk(phase), foot[side])
        lift[side] = np.where(moving, np.sin(math.pi * phase) ** 2, lift[side])
    start_y = -1.5 * step
    spread = np.abs(foot["L"] - foot["R"])
    hip_mid = np.tile(limbs.hip_mid, (n + 1, 1))
    hip_mid[:, 0] = 0.0
    hip_mid[:, 1] = start_y + step * (foot["L"] + foot["R"]) / 2
    # the pelvis dips when the feet are apart, so that both legs reach the floor
    hip_mid[:, 2] -= 0.035 * leg + 0.03 * leg * np.clip(spread, 0.0, 1.0)
    frames = _PoseFrames(body, n + 1)
    _place_hips(frames, limbs, hip_mid)
    for side, _sign in _SIDES:
        hip = _posed_hip(limbs, hip_mid, side)
        ankle_rest = limbs.head(f"foot.{side}")
        ankle = np.stack(
            [
                # feet a little closer together than in the rest pose, under the hips
                np.full(n + 1, 1.15 * limbs.head(f"upperleg01.{side}")[0]),
                ankle_rest[1] - limbs.hip_mid[1] + start_y + step * foot[side],
                ankle_rest[2] + 0.09 * leg * lift[side],
            ],
            axis=-1,
        )
        _leg_rotations(frames, limbs, side, hip, ankle)
    # the arms swing against the legs: the left arm forward when the right foot leads
    lead = np.clip(foot["R"] - foot["L"], -1.0, 1.0)
    for side, sign in _SIDES:
        swing = np.radians(20.0) * (lead if side == "L" else -lead)
        _arm_rotations(frames, limbs, side, sign, np.full(n + 1, np.radians(10.0)), swing, 20.0)
    rotations = frames.local_rotations()
    roots = frames.root_translations
    # then back along the same path (the walk played in reverse), so the cycle loops
    rotations = np.concatenate([rotations, rotations[-2::-1]])
    roots = np.concatenate([roots, roots[-2::-1]])
    return Motion.from_frames("walk", SAMPLE_FPS, roots, rotations, loop=True)


def _squat(body: BodyModel, period_s: float) -> Motion:
    n = int(round(period_s * SAMPLE_FPS)) + 1
    u = np.linspace(0.0, 1.0, n)
    limbs = _Limbs(body)
    leg = body.leg_length_m()
    depth = _smooth_keys(
        u, [(0.0, 0.0), (0.12, 0.0), (0.5, 1.0), (0.6, 1.0), (0.95, 0.0), (1.0, 0.0)]
    )
    frames = _PoseFrames(body, n)
    hip_mid = np.tile(limbs.hip_mid, (n, 1))
    hip_mid[:, 2] -= 0.36 * leg * depth
    hip_mid[:, 1] -= 0.2 * leg * depth
    _place_hips(frames, limbs, hip_mid)
    for side, _sign in _SIDES:
        ankle = np.tile(limbs.head(f"foot.{side}"), (n, 1))
        _leg_rotations(frames, limbs, side, _posed_hip(limbs, hip_mid, side), ankle)
    lean = np.radians(32.0) * depth
    for bone in ("spine05", "spine04", "spine03", "spine02"):
        frames.set_local(bone, axis_angle(-_X, lean / 4))
    for side, sign in _SIDES:
        _arm_rotations(
            frames,
            limbs,
            side,
            sign,
            np.radians(12.0) * (1 - depth),
            np.radians(80.0) * depth,
            15.0,
        )
    return frames.motion("squat", SAMPLE_FPS)


_ACROSS_THE_TRUNK = {"L": np.array([1.0, 0.7, 0.45]), "R": np.array([-1.0, 0.3, -0.2])}
"""Each crossing forearm's direction (towards the midline, forward, up): the left one above
and in front of the right, so that they cross without passing through each other."""


def _turn_forearm(frames: _PoseFrames, limbs: _Limbs, side: str, weight: np.ndarray) -> None:
    """Turn the posed forearm (T frames) by the smallest rotation towards the crossing direction,
    ``weight`` (T,) of the way (0: as the elbow's bend put it)."""
    bone = limbs.body.bone_index(f"lowerarm01.{side}")
    posed = np.array(frames._global[bone])
    now = np.einsum("tij,j->ti", posed, limbs.forearm(side))
    now /= np.linalg.norm(now, axis=-1, keepdims=True)
    target = _ACROSS_THE_TRUNK[side] / np.linalg.norm(_ACROSS_THE_TRUNK[side])
    wanted = (1.0 - weight)[:, None] * now + weight[:, None] * target
    turned = swing_rotation(now, wanted) @ posed
    for name in ("lowerarm01", "lowerarm02"):
        frames.set_global(f"{name}.{side}", turned)


def _standing_arms(
    body: BodyModel,
    period_s: float,
    name: str,
    abduction_deg: list[tuple[float, float]],
    flexion_deg: list[tuple[float, float]],
    elbow_deg: list[tuple[float, float]],
    across: list[tuple[float, float]] | None = None,
) -> Motion:
    """Feet planted, trunk upright; both arms (mirrored) follow the smoothstep keys (u in [0,
    1], degrees): ``abduction_deg`` sideways from hanging (negative: towards the midline),
    ``flexion_deg`` forward, ``elbow_deg`` the elbow's bend; ``across`` (weights in [0, 1]):
    how far each forearm turns from where the elbow's bend points it towards
    :data:`_ACROSS_THE_TRUNK` (the forearms crossing in front of the trunk)."""
    n = int(round(period_s * SAMPLE_FPS)) + 1
    u = np.linspace(0.0, 1.0, n)
    frames = _PoseFrames(body, n)
    limbs = _Limbs(body)
    abduction = np.radians(_smooth_keys(u, abduction_deg))
    flexion = np.radians(_smooth_keys(u, flexion_deg))
    elbow = _smooth_keys(u, elbow_deg)
    for side, sign in _SIDES:
        _arm_rotations(frames, limbs, side, sign, abduction, flexion, elbow)
        if across is not None:
            _turn_forearm(frames, limbs, side, _smooth_keys(u, across))
    return frames.motion(name, SAMPLE_FPS)


def _arms_forward(body: BodyModel, period_s: float) -> Motion:
    return _standing_arms(
        body,
        period_s,
        "arms-forward",
        [(0.0, 12.0), (0.3, 4.0), (0.7, 4.0), (1.0, 12.0)],
        [(0.0, 0.0), (0.3, 90.0), (0.5, 90.0), (0.6, 75.0), (0.7, 90.0), (1.0, 0.0)],
        [(0.0, 15.0), (0.3, 10.0), (0.7, 10.0), (1.0, 15.0)],
    )


def _arms_raised(body: BodyModel, period_s: float) -> Motion:
    return _standing_arms(
        body,
        period_s,
        "arms-raised",
        [(0.0, 12.0), (0.4, 8.0), (0.6, 8.0), (1.0, 12.0)],
        [(0.0, 0.0), (0.4, 165.0), (0.6, 165.0), (1.0, 0.0)],
        [(0.0, 15.0), (0.4, 8.0), (0.6, 8.0), (1.0, 15.0)],
    )


def _arms_crossed(body: BodyModel, period_s: float) -> Motion:
    return _standing_arms(
        body,
        period_s,
        "arms-crossed",
        [(0.0, 12.0), (0.35, -5.0), (0.65, -5.0), (1.0, 12.0)],
        [(0.0, 0.0), (0.35, 50.0), (0.65, 50.0), (1.0, 0.0)],
        [(0.0, 15.0), (0.35, 60.0), (0.65, 60.0), (1.0, 15.0)],
        [(0.0, 0.0), (0.35, 1.0), (0.65, 1.0), (1.0, 0.0)],
    )


_BUILDERS: dict[str, tuple[Callable[[BodyModel, float], Motion], float]] = {
    "arm-stretch": (_arm_stretch, 2.8),
    "walk": (_walk, 0.6),
    "squat": (_squat, 3.0),
    "arms-forward": (_arms_forward, 3.0),
    "arms-raised": (_arms_raised, 3.0),
    "arms-crossed": (_arms_crossed, 3.0),
}
"""Action -> (builder, its base period in seconds at speed 1)."""


def make_action(name: str, body: BodyModel, *, speed: float = 1.0) -> Motion:
    """A built-in action on ``body``; ``speed`` > 1 plays it faster (shorter duration)."""
    if name not in _BUILDERS:
        known = ", ".join(ACTIONS + ARM_ACTIONS)
        raise ValueError(f"unknown action {name!r}; choose one of {known}")
    if not 0.25 <= speed <= 4.0:
        raise ValueError(f"speed must be in [0.25, 4], got {speed}")
    builder, period_s = _BUILDERS[name]
    return builder(body, period_s / speed)
