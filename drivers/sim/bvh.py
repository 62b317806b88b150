"""BVH motion capture: a small parser, and retargeting onto the MakeHuman rig.

The parser reads any BVH (HIERARCHY + MOTION, any channel order, position channels on any
joint). Euler channels compose in the order they are listed: ``Zrotation Xrotation Yrotation``
gives ``R = Rz @ Rx @ Ry``, and a joint's global rotation is ``parent_global @ R``.

Retargeting (:func:`retarget`) transfers global rotations. For each mapped MakeHuman bone b
driven by BVH joint j, a rest alignment ``A_b`` (the smallest rotation from b's rest direction
to j's rest bone direction, both in world axes) is computed once; then, per frame,
``G_b = T Q_j C'^T A_b``, where Q_j is j's global BVH rotation, C' maps the BVH rest pose into
the world facing +y, and T maps BVH axes to the world: Y-up to z-up, turned about z so that the
subject faces +y at the first frame. So every mapped bone points where its BVH bone points,
while bone lengths stay the body's own. Unmapped bones (fingers, face) stay at rest relative
to their parents. The pelvis follows the hip midpoint, scaled by the ratio of leg lengths, and
one vertical offset for the whole clip puts the soles on the floor.

Three CMU naming styles are known: 3ds Max (``LeftHip, LeftKnee, LeftAnkle, LeftToe,
LeftCollar, LeftShoulder = upper arm, LeftElbow, LeftWrist``, spine ``lowerback, Chest,
Chest2, lowerneck, Neck, Head``) and MotionBuilder (``LeftUpLeg, LeftLeg, LeftFoot,
LeftToeBase, LeftShoulder = clavicle, LeftArm, LeftForeArm, LeftHand``, spine ``LowerBack,
Spine, Spine1, Neck, Neck1, Head``) and Poser/Daz (``lButtock, lThigh, lShin, lFoot`` (the foot
ends in an End Site, no toe joint), ``lCollar, lShldr, lForeArm, lHand`` with finger joints,
spine ``hip, abdomen, chest, neck, head`` (the head ends in two eye joints)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from drivers.sim.body import BodyModel
from drivers.sim.motion import Motion, axis_angle, swing_rotation

CMU_UNIT_M = 0.056444
"""Metres per BVH unit of the CMU conversions (inches scaled by 1/0.45)."""

Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""BVH (x, y up, z) -> world (x, y, z up): +90 degrees about x; BVH +z turns into -y."""
BVH_REST_TO_WORLD = np.diag([-1.0, -1.0, 1.0]) @ Y_UP_TO_Z_UP
"""A BVH rest pose (facing +z, Y-up) into the world's rest facing (+y, z-up)."""

FLOOR_QUANTILE = 0.05
"""A BVH foot stands on the floor when its joint is as low as in this fraction of the frames."""


class BvhFormatError(ValueError):
    """The file is not a BVH this parser understands; the message says where it failed."""


class BvhRetargetError(ValueError):
    """The BVH skeleton does not match a known naming style; the message lists what is missing."""


@dataclass(frozen=True, eq=False)
class BvhClip:
    """A parsed BVH file.

    parents : (J,) int, -1 for the root; parents come first
    offsets : (J, 3) float, BVH units, from the parent joint in the rest pose
    end_sites : (J, 3) float, offset of the joint's End Site, NaN where it has none
    local_rotations : (T, J, 3, 3) float, local_translations : (T, J, 3) float (offset plus
        any position channels)
    """

    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    end_sites: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    local_rotations: np.ndarray
    local_translations: np.ndarray
    frame_time_s: float

    @property
    def n_frames(self) -> int:
        return len(self.local_rotations)

    @property
    def fps(self) -> float:
        """Frames per second; snapped to a whole number when the file rounds its frame time."""
        fps = 1.0 / self.frame_time_s
        return float(round(fps)) if abs(fps - round(fps)) < 1e-3 else fps

    @property
    def duration_s(self) -> float:
        return (self.n_frames - 1) / self.fps

    @property
    def root_positions(self) -> np.ndarray:
        """(T, 3) float, BVH units."""
        return self.local_translations[:, 0]

    def joint_index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise KeyError(f"no joint {name!r} in the BVH skeleton") from None

    def children_of(self, joint: int) -> list[int]:
        return [int(j) for j in np.flatnonzero(self.parents == joint)]

    def rest_positions(self) -> np.ndarray:
        """Joint positions (J, 3) in the rest pose (all rotations zero), BVH units."""
        positions = np.zeros((len(self.joint_names), 3))
        for joint, parent in enumerate(self.parents):
            base = positions[parent] if parent >= 0 else np.zeros(3)
            positions[joint] = base + self.offsets[joint]
        return positions

    def global_transforms(
        self, frames: slice | np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Global rotations (N, J, 3, 3) and positions (N, J, 3) (BVH units) of the frames."""
        index = slice(None) if frames is None else frames
        local_rotations = self.local_rotations[index]
        local_translations = self.local_translations[index]
        rotations = np.empty_like(local_rotations)
        positions = np.empty(local_translations.shape)
        for joint, parent in enumerate(self.parents):
            if parent < 0:
                rotations[:, joint] = local_rotations[:, joint]
                positions[:, joint] = local_translations[:, joint]
                continue
            rotations[:, joint] = rotations[:, parent] @ local_rotations[:, joint]
            positions[:, joint] = positions[:, parent] + np.einsum(
                "nij,nj->ni", rotations[:, parent], local_translations[:, joint]
            )
        return rotations, positions


class _Tokens:
    def __init__(self, text: str, source: str) -> None:
        self._tokens = text.split()
        self._position = 0
        self.source = source

    def error(self, message: str) -> BvhFormatError:
        return BvhFormatError(f"{self.source}: {message} (near token {self._position})")

    def next(self) -> str:
        if self._position >= len(self._tokens):
            raise self.error("unexpected end of file")
        token = self._tokens[self._position]
        self._position += 1
        return token

    def peek(self) -> str:
        return self._tokens[self._position] if self._position < len(self._tokens) else ""

    def expect(self, word: str) -> None:
        token = self.next()
        if token != word:
            raise self.error(f"expected {word!r}, found {token!r}")

    def floats(self, count: int) -> list[float]:
        try:
            return [float(self.next()) for _ in range(count)]
        except ValueError as error:
            raise self.error(f"expected a number: {error}") from None

    def rest(self) -> list[str]:
        remaining = self._tokens[self._position :]
        self._position = len(self._tokens)
        return remaining


_CHANNEL_NAMES = {"Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"}


def parse_bvh(path: str | Path) -> BvhClip:
    """Read a BVH file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as error:
        raise BvhFormatError(f"cannot read BVH file {path}: {error}") from error
    return parse_bvh_text(text, source=str(path))


def parse_bvh_text(text: str, source: str = "<bvh>") -> BvhClip:
    """Parse BVH text (see :func:`parse_bvh`)."""
    tokens = _Tokens(text, source)
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    end_sites: list[list[float]] = []
    channels: list[tuple[str, ...]] = []

    def joint(parent: int) -> None:
        names.append(tokens.next())
        index = len(names) - 1
        parents.append(parent)
        end_sites.append([math.nan] * 3)
        tokens.expect("{")
        tokens.expect("OFFSET")
        offsets.append(tokens.floats(3))
        joint_channels: tuple[str, ...] = ()
        if tokens.peek() == "CHANNELS":
            tokens.next()
            try:
                count = int(tokens.next())
            except ValueError:
                raise tokens.error("CHANNELS must be followed by a count") from None
            joint_channels = tuple(tokens.next() for _ in range(count))
            unknown = set(joint_channels) - _CHANNEL_NAMES
            if unknown:
                raise tokens.error(f"unknown channels {sorted(unknown)} on joint {names[index]}")
        channels.append(joint_channels)
        while True:
            token = tokens.next()
            if token == "JOINT":
                joint(index)
            elif token == "End":
                tokens.expect("Site")
                tokens.expect("{")
                tokens.expect("OFFSET")
                end_sites[index] = tokens.floats(3)
                tokens.expect("}")
            elif token == "}":
                return
            else:
                raise tokens.error(f"unexpected {token!r} in joint {names[index]}")

    tokens.expect("HIERARCHY")
    tokens.expect("ROOT")
    joint(-1)
    while tokens.peek() == "ROOT":
        raise tokens.error("only one ROOT is supported")
    tokens.expect("MOTION")
    tokens.expect("Frames:")
    n_frames = int(tokens.floats(1)[0])
    tokens.expect("Frame")
    tokens.expect("Time:")
    frame_time = tokens.floats(1)[0]
    if frame_time <= 0:
        raise tokens.error(f"Frame Time must be positive, got {frame_time}")
    n_channels = sum(len(c) for c in channels)
    values = tokens.rest()
    if len(values) < n_frames * n_channels:
        raise BvhFormatError(
            f"{source}: header says {n_frames} frames of {n_channels} channels, "
            f"found {len(values)} values (file truncated?)"
        )
    try:
        motion = np.array(values[: n_frames * n_channels], dtype=np.float64)
    except ValueError as error:
        raise BvhFormatError(f"{source}: non-numeric motion data: {error}") from error
    motion = motion.reshape(n_frames, n_channels)
    rotations, translations = _channels_to_transforms(motion, channels, np.array(offsets))
    return BvhClip(
        joint_names=tuple(names),
        parents=np.array(parents, dtype=np.intp),
        offsets=np.array(offsets),
        end_sites=np.array(end_sites),
        channels=tuple(channels),
        local_rotations=rotations,
        local_translations=translations,
        frame_time_s=frame_time,
    )


def _channels_to_transforms(
    motion: np.ndarray, channels: list[tuple[str, ...]], offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    n_frames, n_joints = len(motion), len(channels)
    rotations = np.broadcast_to(np.eye(3), (n_frames, n_joints, 3, 3)).copy()
    translations = np.broadcast_to(offsets, (n_frames, n_joints, 3)).copy()
    column = 0
    for joint, joint_channels in enumerate(channels):
        axes = ""
        angle_columns: list[int] = []
        for name in joint_channels:
            if name.endswith("position"):
                translations[:, joint, "XYZ".index(name[0])] += motion[:, column]
            else:
                axes += name[0]
                angle_columns.append(column)
            column += 1
        if axes:
            # upper-case axes: intrinsic rotations, R = R_first @ R_second @ ...
            rotations[:, joint] = Rotation.from_euler(
                axes, motion[:, angle_columns], degrees=True
            ).as_matrix()
    return rotations, translations


@dataclass(frozen=True)
class Segment:
    """MakeHuman bones that turn together, driven by one BVH joint.

    bones : the MakeHuman bones (a chain, parent first); they share one global rotation
    end : the MakeHuman bone whose rest head ends the segment (its direction runs from the
        first bone's head to there); None: the last bone's tail
    driver : the BVH joint whose global rotation the segment follows
    target : the BVH joint the driver's bone points to; None: the driver's End Site;
        ``KEEP_REST``: no rest alignment (the BVH bone has no direction of its own, like a
        head that ends in two eyes)
    """

    bones: tuple[str, ...]
    end: str | None
    driver: str
    target: str | None
    keep_rest: bool = False


KEEP_REST = "="
"""Segment target meaning: the MakeHuman bone keeps its rest direction in the BVH rest pose."""


@dataclass(frozen=True)
class NamingStyle:
    """How a family of BVH files names its joints, and which MakeHuman bones they drive."""

    name: str
    hips: str
    leg: tuple[str, str, str]
    """Left hip, knee and ankle joints (leg length)."""
    leg_right: tuple[str, str, str]
    """The same on the right."""
    segments: tuple[Segment, ...]

    @property
    def hip_joints(self) -> tuple[str, str]:
        """(left, right) upper-leg joints: the hip joint centres."""
        return self.leg[0], self.leg_right[0]


def _segments(
    rows: list[tuple[str, str | None, str, str | None]],
) -> tuple[Segment, ...]:
    """Segments from rows ``("bone1 bone2", end, driver, target)``; a row with ``.X`` in the
    bones is repeated for both sides (``.X`` -> ``.L``/``.R``, ``{S}`` -> Left/Right, ``{s}`` ->
    L/R, ``{p}`` -> l/r)."""
    out: list[Segment] = []
    for bones, end, driver, target in rows:
        sides = (("Left", "L"), ("Right", "R")) if ".X" in bones else (("", ""),)
        for side, letter in sides:

            def named(text: str, side: str = side, letter: str = letter) -> str:
                return text.replace(".X", f".{letter}").format(S=side, s=letter, p=letter.lower())

            out.append(
                Segment(
                    bones=tuple(named(b) for b in bones.split()),
                    end=None if end is None else named(end),
                    driver=named(driver),
                    target=None if target in (None, KEEP_REST) else named(target),
                    keep_rest=target == KEEP_REST,
                )
            )
    return tuple(out)


_MAKEHUMAN_CHAINS = (
    # spine: MakeHuman bones, the bone that ends them, then (3ds Max, MotionBuilder, Poser)
    # drivers
    ("spine05 spine04", "spine03",
     ("lowerback", "Chest"), ("LowerBack", "Spine"), ("abdomen", "chest")),
    ("spine03 spine02", "spine01", ("Chest", "Chest2"), ("Spine", "Spine1"), ("chest", "neck")),
    # (the BVH neck base sits at zero offset from the chest top: aim at the next neck joint)
    ("spine01", "neck01", ("Chest2", "Neck"), ("Spine1", "Neck1"), ("chest", "neck")),
    ("neck01", "neck02", ("lowerneck", "Neck"), ("Neck", "Neck1"), ("neck", "head")),
    ("neck02 neck03", "head", ("Neck", "Head"), ("Neck1", "Head"), ("neck", "head")),
    ("head", None, ("Head", None), ("Head", None), ("head", KEEP_REST)),
    ("clavicle.X shoulder01.X", "upperarm01.X",
     ("{S}Collar", "{S}Shoulder"), ("{S}Shoulder", "{S}Arm"), ("{p}Collar", "{p}Shldr")),
    ("upperarm01.X upperarm02.X", "lowerarm01.X",
     ("{S}Shoulder", "{S}Elbow"), ("{S}Arm", "{S}ForeArm"), ("{p}Shldr", "{p}ForeArm")),
    ("lowerarm01.X lowerarm02.X", "wrist.X",
     ("{S}Elbow", "{S}Wrist"), ("{S}ForeArm", "{S}Hand"), ("{p}ForeArm", "{p}Hand")),
    ("wrist.X", "finger3-1.X",
     ("{S}Wrist", "{s}Fingers"), ("{S}Hand", "{s}Fingers"), ("{p}Hand", "{p}Mid1")),
    ("upperleg01.X upperleg02.X", "lowerleg01.X",
     ("{S}Hip", "{S}Knee"), ("{S}UpLeg", "{S}Leg"), ("{p}Thigh", "{p}Shin")),
    ("lowerleg01.X lowerleg02.X", "foot.X",
     ("{S}Knee", "{S}Ankle"), ("{S}Leg", "{S}Foot"), ("{p}Shin", "{p}Foot")),
    ("foot.X", "toe3-1.X", ("{S}Ankle", "{S}Toe"), ("{S}Foot", "{S}ToeBase"), ("{p}Foot", None)),
    *(
        (f"toe{i}-1.X", None, ("{S}Toe", None), ("{S}ToeBase", None), ("{p}Foot", None))
        for i in range(1, 6)
    ),
)  # fmt: skip

_LEG_BONES = ("upperleg01", "lowerleg01", "foot")
"""The MakeHuman bones whose drivers are a leg's hip, knee and ankle joints."""


def _naming_style(name: str, hips: str, column: int) -> NamingStyle:
    """The style whose joints drive the bones in ``column`` (0: 3ds Max, 1: MotionBuilder,
    2: Poser) of ``_MAKEHUMAN_CHAINS``."""
    segments = _segments(
        [(bones, end, *drivers[column]) for bones, end, *drivers in _MAKEHUMAN_CHAINS]
    )
    driver = {segment.bones[0]: segment.driver for segment in segments}

    def leg(side: str) -> tuple[str, str, str]:
        hip, knee, ankle = (driver[f"{bone}.{side}"] for bone in _LEG_BONES)
        return hip, knee, ankle

    return NamingStyle(name, hips, leg("L"), leg("R"), segments)


NAMING_STYLES: tuple[NamingStyle, ...] = (
    _naming_style("3ds Max (CMU 131_*)", "Hips", 0),
    _naming_style("MotionBuilder (CMU 01_01)", "Hips", 1),
    _naming_style("Poser (CMU 10_*, 11_01)", "hip", 2),
)


def _required_joints(style: NamingStyle) -> set[str]:
    needed = {style.hips, *style.hip_joints, *style.leg, *style.leg_right}
    for segment in style.segments:
        needed.add(segment.driver)
        if segment.target is not None:
            needed.add(segment.target)
    return needed


def naming_style_of(clip: BvhClip) -> NamingStyle:
    """The naming style whose joints the clip has; BvhRetargetError if none fits."""
    present = set(clip.joint_names)
    missing_by_style = {}
    for style in NAMING_STYLES:
        missing = _required_joints(style) - present
        if not missing:
            return style
        missing_by_style[style.name] = sorted(missing)
    detail = "; ".join(f"{name} lacks {', '.join(m)}" for name, m in missing_by_style.items())
    raise BvhRetargetError(f"BVH joints match no known naming style: {detail}")


def _facing_yaw(left: np.ndarray) -> np.ndarray:
    """Rotation about z that turns the subject whose left is ``left`` (world) to face +y."""
    forward = np.cross(left, [0.0, 0.0, 1.0])
    angle = math.atan2(forward[1], forward[0])
    return axis_angle(np.array([0.0, 0.0, 1.0]), math.pi / 2 - angle)


def _leg_length(clip: BvhClip, style: NamingStyle) -> float:
    """Hip-to-knee plus knee-to-ankle, metres, the mean of both legs."""
    total = 0.0
    for side_leg in (style.leg, style.leg_right):
        for joint in side_leg[1:]:
            total += float(np.linalg.norm(clip.offsets[clip.joint_index(joint)]))
    return total / 2 * CMU_UNIT_M


def retarget(clip: BvhClip, body: BodyModel, *, start_s: float = 0.0, name: str = "bvh") -> Motion:
    """Retarget a BVH clip onto the body's MakeHuman rig (see the module docstring).

    start_s : skip this much of the clip; the subject faces +y at the new first frame, with
        its hip midpoint above the origin
    """
    style = naming_style_of(clip)
    first = int(round(start_s * clip.fps))
    if not 0 <= first < clip.n_frames:
        raise ValueError(
            f"start_s={start_s} is outside the clip "
            f"({clip.duration_s:.2f} s, {clip.n_frames} frames)"
        )
    bvh_rotations, bvh_positions = clip.global_transforms(slice(first, None))
    n_frames = len(bvh_rotations)
    index = clip.joint_index
    left_hip, right_hip = (index(n) for n in style.hip_joints)

    start_left = Y_UP_TO_Z_UP @ (bvh_positions[0, left_hip] - bvh_positions[0, right_hip])
    to_world = _facing_yaw(start_left) @ Y_UP_TO_Z_UP

    rest = clip.rest_positions()
    global_rotations = np.empty((n_frames, body.n_bones, 3, 3))
    mapped = np.zeros(body.n_bones, dtype=bool)
    root = body.bone_index("root")
    hips = index(style.hips)
    global_rotations[:, root] = to_world @ bvh_rotations[:, hips] @ BVH_REST_TO_WORLD.T
    mapped[root] = True
    for segment in style.segments:
        driver = index(segment.driver)
        first = body.bone_index(segment.bones[0])
        if segment.end is None:
            end = body.rest_tails[body.bone_index(segment.bones[-1])]
        else:
            end = body.rest_heads[body.bone_index(segment.end)]
        if segment.keep_rest:
            bvh_direction = BVH_REST_TO_WORLD.T @ (end - body.rest_heads[first])
        elif segment.target is None:
            bvh_direction = clip.end_sites[driver]
        else:
            bvh_direction = rest[index(segment.target)] - rest[driver]
        if not np.all(np.isfinite(bvh_direction)) or np.linalg.norm(bvh_direction) < 1e-9:
            raise BvhRetargetError(
                f"BVH joint {segment.driver} has no usable rest direction for {segment.bones}"
            )
        alignment = swing_rotation(end - body.rest_heads[first], BVH_REST_TO_WORLD @ bvh_direction)
        rotation = to_world @ bvh_rotations[:, driver] @ BVH_REST_TO_WORLD.T @ alignment
        for bone_name in segment.bones:
            bone = body.bone_index(bone_name)
            global_rotations[:, bone] = rotation
            mapped[bone] = True

    local_rotations = np.empty_like(global_rotations)
    for bone, parent in enumerate(body.parents):
        if parent < 0:
            local_rotations[:, bone] = global_rotations[:, bone]
            continue
        if not mapped[bone]:
            global_rotations[:, bone] = global_rotations[:, parent]
            local_rotations[:, bone] = np.eye(3)
        else:
            local_rotations[:, bone] = (
                np.swapaxes(global_rotations[:, parent], -1, -2) @ global_rotations[:, bone]
            )

    # the body's hip midpoint follows the BVH hip midpoint, scaled by the leg-length ratio
    scale = body.leg_length_m() / _leg_length(clip, style) * CMU_UNIT_M
    bvh_hip_mid = (bvh_positions[:, left_hip] + bvh_positions[:, right_hip]) / 2
    target = scale * bvh_hip_mid @ to_world.T
    target[:, :2] -= target[0, :2]
    body_hip_mid = (
        body.rest_heads[body.bone_index("upperleg01.L")]
        + body.rest_heads[body.bone_index("upperleg01.R")]
    ) / 2
    root_head = body.rest_heads[root]
    root_translations = (
        target - np.einsum("nij,j->ni", global_rotations[:, root], body_hip_mid - root_head)
    ) - root_head
    root_translations[:, 2] += scale * _foot_clearance(clip, style, bvh_positions) - _sole_heights(
        body, local_rotations, root_translations
    )
    return Motion.from_frames(name, clip.fps, root_translations, local_rotations)


def _foot_clearance(clip: BvhClip, style: NamingStyle, positions: np.ndarray) -> np.ndarray:
    """How high the BVH subject's lower foot is above standing on the floor, per frame.

    positions : (N, J, 3) BVH units -> (N,) BVH units. A foot stands when its ankle or toe
    joint is as low as it gets in the clip (a low quantile, robust to glitches).
    """
    ankles = [clip.joint_index(style.leg[2]), clip.joint_index(style.leg_right[2])]
    ankle_height = positions[:, ankles, 1]
    toe_height = np.stack([_toe_positions(clip, a, positions)[:, 1] for a in ankles], axis=1)
    ankle_standing = np.quantile(ankle_height.min(axis=1), FLOOR_QUANTILE)
    toe_standing = np.quantile(toe_height.min(axis=1), FLOOR_QUANTILE)
    clearance = np.minimum(ankle_height - ankle_standing, toe_height - toe_standing).min(axis=1)
    return np.maximum(clearance, 0.0)


def _toe_positions(clip: BvhClip, ankle: int, positions: np.ndarray) -> np.ndarray:
    """The toe (N, 3), BVH units: the ankle's first child joint, or its End Site (Poser feet
    have no toe joint). positions : (N, J, 3) of the same frames as the clip's rotations."""
    children = clip.children_of(ankle)
    if children:
        return positions[:, children[0]]
    if not np.all(np.isfinite(clip.end_sites[ankle])):
        raise BvhRetargetError(f"BVH foot {clip.joint_names[ankle]} has no toe or End Site")
    # the End Site turns with the ankle; the clip's rotations are recomputed for these frames
    n = len(positions)
    rotations, _ = clip.global_transforms(slice(clip.n_frames - n, None))
    return positions[:, ankle] + rotations[:, ankle] @ clip.end_sites[ankle]


def _sole_heights(
    body: BodyModel, rotations: np.ndarray, root_translations: np.ndarray, chunk: int = 256
) -> np.ndarray:
    """Height (N,) of the lowest sole point of the posed body in every frame."""
    soles = body.sole_vertex_indices()[::4]
    lowest = []
    for start in range(0, len(rotations), chunk):
        frames = slice(start, start + chunk)
        global_rotations, heads = body.forward_kinematics(
            rotations[frames], root_translations[frames]
        )
        lowest.append(body.skin_points(global_rotations, heads, soles)[..., 2].min(axis=-1))
    return np.concatenate(lowest)


def bvh_motion(path: str | Path, body: BodyModel, start_s: float = 0.0) -> Motion:
    """Parse a BVH file and retarget it onto ``body`` (see :func:`retarget`)."""
    path = Path(path)
    return retarget(parse_bvh(path), body, start_s=start_s, name=path.stem)
