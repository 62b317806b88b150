"""OpenSim beyond TRC: a model of the take with a marker per joint centre, and an IK setup.

``opensim_files`` writes, next to a TRC export (``trc.py``, same marker names):

* ``<stem>_model.osim``: a kinematic model sized to the take (no muscles, unit masses): one
  body per bone, each with its frame at the bone's proximal joint centre, in OpenSim's axes
  (X forward, Y up, Z to the subject's right) and the rest T-pose of ``joint_rotations``
  (bone lengths are the take's medians; the pelvis and shoulder girdle their median shape).
  The pelvis hangs from the ground by a free joint; knees are pin joints about Z
  (``knee_angle_l`` / ``knee_angle_r``, negative = flexion, as in gait2392); every other
  joint is a ball joint. Marker ``<joint>`` sits at that joint centre, on the body of the
  bone that ends there (hip_center on the pelvis).
* ``<stem>_ik_setup.xml``: an InverseKinematicsTool setup over the whole take, every marker
  weighted 1, writing ``<stem>_ik.mot``; ``opensim-cmd run-tool <stem>_ik_setup.xml`` (or
  ``opensim.InverseKinematicsTool(path).run()``) gives the joint angles. Paths are relative
  to the setup file.

A generic model (gait2392, Rajagopal) is not shipped with the OpenSim Python package, so the
model is built from the take itself; its marker names are the joint names, which a marker
set on a generic model can reuse.
"""

from __future__ import annotations

from dataclasses import dataclass
from xml.sax.saxutils import escape

import numpy as np

from stc_service.export.checks import ExportError
from stc_service.export.joint_rotations import solve_joint_rotations
from stc_service.export.trc import WORLD_TO_OPENSIM
from stc_service.skeleton.joints import JOINT_NAMES, Joint
from stc_service.skeleton.sequence import SkeletonSequence

OSIM_VERSION = "40000"


@dataclass(frozen=True)
class _Segment:
    """A body: its name, its parent body, the joint between them and the bone it carries."""

    body: str
    parent: str
    joint: str
    kind: str  # "free", "ball" or "pin"
    origin: Joint  # the joint centre at the body's frame origin
    ends: tuple[Joint, ...]  # the joint centres (markers) carried at the far end


def _limb(
    side: str, parent: str, bodies: tuple[str, ...], joints: tuple[str, ...]
) -> list[_Segment]:
    """One side's (``"l"`` or ``"r"``) arm or leg, hanging from ``parent``.

    bodies : the bones from the trunk out; joints : the joint centres from the trunk out
    (one more than ``bodies``), ``Joint`` names without the side. Each body hangs from the
    one before by the joint named after its proximal centre: a pin at the knee, else a ball.
    """
    upper = {"l": "LEFT", "r": "RIGHT"}[side]
    centres = [Joint[f"{name}_{upper}"] for name in joints]
    segments = []
    for k, body in enumerate(bodies):
        kind = "pin" if joints[k] == "KNEE" else "ball"
        name = f"{body}_{side}"
        segments.append(
            _Segment(
                name, parent, f"{joints[k].lower()}_{side}", kind, centres[k], (centres[k + 1],)
            )
        )
        parent = name
    return segments


_ARM = (("humerus", "radius", "hand"), ("SHOULDER", "ELBOW", "WRIST", "HAND"))
_LEG = (("femur", "tibia", "foot"), ("HIP", "KNEE", "ANKLE", "FOOT"))
_SEGMENTS = (
    _Segment("pelvis", "ground", "ground_pelvis", "free", Joint.HIP_CENTER, ()),
    _Segment("abdomen", "pelvis", "lumbar", "ball", Joint.HIP_CENTER, (Joint.SPINE,)),
    _Segment("thorax", "abdomen", "thoracic", "ball", Joint.SPINE, (Joint.SHOULDER_CENTER,)),
    _Segment("head", "thorax", "neck", "ball", Joint.SHOULDER_CENTER, (Joint.HEAD,)),
    *_limb("l", "thorax", *_ARM),
    *_limb("r", "thorax", *_ARM),
    *_limb("l", "pelvis", *_LEG),
    *_limb("r", "pelvis", *_LEG),
)
_PELVIS_MARKERS = (Joint.HIP_CENTER, Joint.HIP_LEFT, Joint.HIP_RIGHT)
_THORAX_EXTRA = (Joint.SHOULDER_LEFT, Joint.SHOULDER_RIGHT)
_KNEE_COORDINATES = {"knee_l": "knee_angle_l", "knee_r": "knee_angle_r"}


def _vec(v: np.ndarray) -> str:
    return " ".join(f"{float(x):.6f}" for x in v)


def rest_positions_opensim(sequence: SkeletonSequence) -> np.ndarray:
    """positions : (20, 3) float, the take's rest T-pose in OpenSim axes, hip_center at 0."""
    rest = solve_joint_rotations(sequence.joints, sequence.frame_indices).rest
    positions = rest.positions() - rest.positions()[0]
    return positions @ WORLD_TO_OPENSIM.T


def _coordinates(segment: _Segment) -> list[tuple[str, bool]]:
    """(name, is_rotation) of the joint's coordinates, in OpenSim's order for its type."""
    if segment.kind == "pin":
        return [(_KNEE_COORDINATES[segment.joint], True)]
    names = [(f"{segment.joint}_r{axis}", True) for axis in "xyz"]
    if segment.kind == "free":
        names += [(f"{segment.joint}_t{axis}", False) for axis in "xyz"]
    return names


def _coordinate_xml(name: str, rotation: bool, default: float) -> str:
    limit = "-3.14159 3.14159" if rotation else "-10 10"
    return (
        f'<Coordinate name="{name}"><default_value>{default:.6f}</default_value>'
        f"<range>{limit}</range><clamped>false</clamped><locked>false</locked></Coordinate>"
    )


def opensim_model_xml(sequence: SkeletonSequence, name: str = "stc_take") -> str:
    """The .osim model document of the take (module docstring)."""
    rest = rest_positions_opensim(sequence)
    origin_of = {s.body: rest[s.origin] for s in _SEGMENTS}
    origin_of["ground"] = np.zeros(3)
    first_root = sequence.joints[0, Joint.HIP_CENTER] @ WORLD_TO_OPENSIM.T
    joint_tags = {"free": "FreeJoint", "ball": "BallJoint", "pin": "PinJoint"}
    bodies, joints, markers = [], [], []
    for s in _SEGMENTS:
        bodies.append(
            f'<Body name="{s.body}"><mass>1</mass><mass_center>0 0 0</mass_center>'
            "<inertia>0.01 0.01 0.01 0 0 0</inertia></Body>"
        )
        parent_path = "/ground" if s.parent == "ground" else f"/bodyset/{s.parent}"
        location = rest[s.origin] - origin_of[s.parent]
        coordinates = []
        for k, (coordinate, rotation) in enumerate(_coordinates(s)):
            default = float(first_root[k - 3]) if s.kind == "free" and k >= 3 else 0.0
            coordinates.append(_coordinate_xml(coordinate, rotation, default))
        tag = joint_tags[s.kind]
        joints.append(
            f'<{tag} name="{s.joint}">'
            f"<socket_parent_frame>{s.parent}_offset</socket_parent_frame>"
            f"<socket_child_frame>{s.body}_offset</socket_child_frame>"
            f"<coordinates>{''.join(coordinates)}</coordinates><frames>"
            f'<PhysicalOffsetFrame name="{s.parent}_offset">'
            f"<socket_parent>{parent_path}</socket_parent>"
            f"<translation>{_vec(location)}</translation><orientation>0 0 0</orientation>"
            "</PhysicalOffsetFrame>"
            f'<PhysicalOffsetFrame name="{s.body}_offset">'
            f"<socket_parent>/bodyset/{s.body}</socket_parent>"
            "<translation>0 0 0</translation><orientation>0 0 0</orientation>"
            f"</PhysicalOffsetFrame></frames></{tag}>"
        )
        carried = list(s.ends)
        if s.body == "pelvis":
            carried = list(_PELVIS_MARKERS)
        if s.body == "thorax":
            carried += list(_THORAX_EXTRA)
        for joint in carried:
            markers.append(
                f'<Marker name="{JOINT_NAMES[joint]}">'
                f"<socket_parent_frame>/bodyset/{s.body}</socket_parent_frame>"
                f"<location>{_vec(rest[joint] - rest[s.origin])}</location>"
                "<fixed>false</fixed></Marker>"
            )
    return (
        '<?xml version="1.0" encoding="UTF-8" ?>\n'
        f'<OpenSimDocument Version="{OSIM_VERSION}">\n'
        f'<Model name="{escape(name)}">\n'
        "<credits>stc-capture: a kinematic model sized to one take</credits>\n"
        "<gravity>0 -9.80665 0</gravity>\n<length_units>meters</length_units>\n"
        "<force_units>N</force_units>\n"
        f'<BodySet name="bodyset"><objects>\n{chr(10).join(bodies)}\n</objects></BodySet>\n'
        f'<JointSet name="jointset"><objects>\n{chr(10).join(joints)}\n</objects></JointSet>\n'
        f'<MarkerSet name="markerset"><objects>\n{chr(10).join(markers)}\n'
        "</objects></MarkerSet>\n</Model>\n</OpenSimDocument>\n"
    )


def ik_setup_xml(sequence: SkeletonSequence, model_file: str, trc_file: str, mot_file: str) -> str:
    """The InverseKinematicsTool setup document over the whole take."""
    t0 = float(sequence.frame_indices[0]) / sequence.fps
    t1 = float(sequence.frame_indices[-1]) / sequence.fps
    tasks = "\n".join(
        f'<IKMarkerTask name="{name}"><apply>true</apply><weight>1</weight></IKMarkerTask>'
        for name in JOINT_NAMES
    )
    return (
        '<?xml version="1.0" encoding="UTF-8" ?>\n'
        f'<OpenSimDocument Version="{OSIM_VERSION}">\n'
        '<InverseKinematicsTool name="stc_ik">\n'
        f"<model_file>{escape(model_file)}</model_file>\n"
        "<constraint_weight>Inf</constraint_weight>\n<accuracy>1e-06</accuracy>\n"
        f"<IKTaskSet><objects>\n{tasks}\n</objects></IKTaskSet>\n"
        f"<marker_file>{escape(trc_file)}</marker_file>\n"
        f"<time_range>{t0:.6f} {t1:.6f}</time_range>\n"
        f"<output_motion_file>{escape(mot_file)}</output_motion_file>\n"
        "<report_errors>true</report_errors>\n<report_marker_locations>false"
        "</report_marker_locations>\n</InverseKinematicsTool>\n</OpenSimDocument>\n"
    )


def opensim_files(sequence: SkeletonSequence, trc_file: str) -> dict[str, bytes]:
    """{file name: content} of the model and the IK setup that go with ``trc_file``.

    sequence : complete (every joint of every frame), as the gap policy 'fill' leaves it.
    """
    if not np.isfinite(sequence.joints).all():
        raise ExportError(
            "the OpenSim model is sized from every joint of every frame, but the take has "
            "gaps; export with --gaps fill or --gaps split"
        )
    stem = trc_file.removesuffix(".trc")
    model, setup, motion = f"{stem}_model.osim", f"{stem}_ik_setup.xml", f"{stem}_ik.mot"
    return {
        model: opensim_model_xml(sequence, stem).encode("utf-8"),
        setup: ik_setup_xml(sequence, model, trc_file, motion).encode("utf-8"),
    }
