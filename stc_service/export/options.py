"""What a skeleton export may be asked for, beyond the format: one typed options object.

``gaps`` says what to do with joints missing in a frame and frame indices missing from the
take (``gaps.py``); ``naming`` picks the bone names of BVH and glTF (``naming.py``);
``rest_pose`` the rest (bind) pose of BVH and glTF: ``t`` (arms out sideways) or ``a`` (arms
45 degrees down); ``rest_frame`` puts one frame in that rest pose before the take (BVH only,
for tools that characterise a rig from its first frame); ``filename`` is the name of the file
being written, for formats that record it (TRC's header).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict

GapPolicy = Literal["fill", "refuse", "split", "keep"]
GAP_POLICIES: tuple[GapPolicy, ...] = ("fill", "refuse", "split", "keep")
NamingPreset = Literal["stc", "mixamo", "humanik", "cmu"]
NAMING_PRESETS: tuple[NamingPreset, ...] = ("stc", "mixamo", "humanik", "cmu")
RestPose = Literal["t", "a"]
REST_POSES: tuple[RestPose, ...] = ("t", "a")


class ExportOptions(BaseModel):
    """The choices of one export; the defaults fill gaps and keep the joint-table names."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    gaps: GapPolicy = "fill"
    naming: NamingPreset = "stc"
    rest_pose: RestPose = "t"
    rest_frame: bool = False
    filename: str | None = None
