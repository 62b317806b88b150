"""The simulated studio: a posed MakeHuman body filmed by every sim camera of a rig.

One :class:`SimScene` is shared by all sim cameras of a rig, so each trigger poses the
body once and renders all cameras in one batch (the first grab of a trigger renders,
the other cameras' grabs read the result).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from drivers.base import GroundTruth
from drivers.config import RigConfig
from drivers.sim.faults import FaultConfig

if TYPE_CHECKING:
    from drivers.sim.appearance import StudioLook
    from drivers.sim.body import BodyModel, PosedBody
    from drivers.sim.motion import Motion
    from drivers.sim.render import Renderer


class SimOptions(BaseModel):
    """What the simulated rig films and how (the ``sim`` entry of ``RigOptions``).

    action : a built-in motion (``drivers.sim.actions.ACTIONS``), used when ``bvh`` is None
    bvh : a BVH motion-capture file retargeted onto the body; ``bvh_start_s`` skips into it
    body_shape : a preset of ``drivers.sim.body.BODY_SHAPES``
    noise_sigma : sensor noise, 8-bit grey levels (the default studio's; other studios
        draw a noise level per camera)
    studio : backdrop, lights and camera responses: a preset of
        ``drivers.sim.appearance.STUDIO_PRESETS`` or an integer seed (a random studio)
    appearance : the actor's clothing: a preset of ``CLOTHING_PRESETS`` or an integer seed
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    action: str = "arm-stretch"
    bvh: Path | None = None
    bvh_start_s: float = Field(0.0, ge=0.0)
    body_shape: str = "default"
    seed: int = 0
    noise_sigma: float = Field(2.0, ge=0.0)
    faults: FaultConfig = FaultConfig()
    studio: str = "default"
    appearance: str = "default"

    @field_validator("studio")
    @classmethod
    def _known_studio(cls, value: str) -> str:
        from drivers.sim.appearance import check_studio

        return check_studio(value)

    @field_validator("appearance")
    @classmethod
    def _known_clothing(cls, value: str) -> str:
        from drivers.sim.appearance import check_clothing

        return check_clothing(value)


class SimScene:
    """Poses the body per trigger and renders every sim camera of the rig."""

    def __init__(self, rig: RigConfig, options: SimOptions, cache_size: int = 3) -> None:
        self.rig = rig
        self.options = options
        self.cameras = tuple(c for c in rig.cameras if c.backend == "sim")
        self.camera_index = {c.id: i for i, c in enumerate(rig.cameras)}
        self._lock = threading.Lock()
        self._images: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()
        self._cache_size = cache_size
        self._fps = rig.trigger.fps

    # heavy parts are built on first use, so listing or opening a rig stays cheap
    @cached_property
    def body(self) -> BodyModel:
        from drivers.sim.body import BODY_SHAPES, BodyModel, load_body_asset

        if self.options.body_shape not in BODY_SHAPES:
            raise ValueError(
                f"unknown body shape {self.options.body_shape!r}; "
                f"choose one of {', '.join(BODY_SHAPES)}"
            )
        return BodyModel(load_body_asset(), BODY_SHAPES[self.options.body_shape])

    @cached_property
    def motion(self) -> Motion:
        if self.options.bvh is not None:
            from drivers.sim.bvh import bvh_motion

            return bvh_motion(self.options.bvh, self.body, start_s=self.options.bvh_start_s)
        from drivers.sim.actions import make_action

        return make_action(self.options.action, self.body)

    @cached_property
    def look(self) -> StudioLook:
        from drivers.sim.appearance import studio_look

        return studio_look(self.options.studio, len(self.cameras), seed=self.options.seed)

    @cached_property
    def renderer(self) -> Renderer:
        from drivers.sim.appearance import clothing_texture
        from drivers.sim.render import Renderer

        look = self.look
        return Renderer(
            self.cameras,
            look.studio,
            seed=self.options.seed,
            noise_sigma=self.options.noise_sigma,
            texture=clothing_texture(self.options.appearance, look),
            responses=look.responses,
        )

    @property
    def fps(self) -> float:
        """The scene's clock: trigger k shows the motion at k / fps (the rig's trigger rate)."""
        return self._fps

    @fps.setter
    def fps(self, value: float) -> None:
        with self._lock:
            if value != self._fps:
                self._fps = value
                self._images.clear()

    def time_of(self, trigger_index: int) -> float:
        """Motion time of a trigger, held at the motion's end for longer captures."""
        return min(trigger_index / self.fps, float(self.motion.duration_s))

    def posed(self, trigger_index: int) -> PosedBody:
        return self.body.pose(self.motion.pose_at(self.time_of(trigger_index)))

    def images(self, trigger_index: int) -> dict[str, np.ndarray]:
        """RGB uint8 (H, W, 3) image of every sim camera at one trigger."""
        with self._lock:
            if trigger_index in self._images:
                self._images.move_to_end(trigger_index)
                return self._images[trigger_index]
            from drivers.sim.render import SurfaceMesh

            body = self.posed(trigger_index)
            mesh = SurfaceMesh(body.vertices, body.faces, body.texcoords, body.material)
            shutter_open = None
            if self.look.motion_blur > 0:
                t_open = max(self.time_of(trigger_index) - self.look.motion_blur / self.fps, 0.0)
                earlier = self.body.pose(self.motion.pose_at(t_open))
                shutter_open = SurfaceMesh(
                    earlier.vertices, earlier.faces, earlier.texcoords, earlier.material
                )
            images = self.renderer.render(mesh, trigger_index, shutter_open=shutter_open)
            self._images[trigger_index] = images
            while len(self._images) > self._cache_size:
                self._images.popitem(last=False)
            return images

    def clean_plate(self, camera_id: str) -> np.ndarray:
        with self._lock:
            return self.renderer.clean_plate(camera_id)

    def ground_truth(self, trigger_index: int) -> GroundTruth:
        from drivers.sim.body import GT_JOINT_NAMES

        body = self.posed(trigger_index)
        return GroundTruth(
            joint_names=GT_JOINT_NAMES,
            joints=np.asarray(body.joints, dtype=np.float64),
            vertices=body.vertices,
            faces=body.faces,
            time_s=self.time_of(trigger_index),
        )
