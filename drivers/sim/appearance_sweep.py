"""The appearance sweep: studio x clothing x body combinations, rendered with true masks.

Tests take a few cases at a small render scale and a few cameras; the benchmark
(``benchmarks/bench_appearance.py``) renders all of them on the 50-camera rig.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from drivers.config import RigConfig
from drivers.sim.appearance import clothing_texture, studio_look


@dataclass(frozen=True)
class SweepCase:
    """One studio, clothing and body shape."""

    studio: str
    clothing: str
    body_shape: str = "default"

    @property
    def label(self) -> str:
        return f"{self.studio}/{self.clothing}/{self.body_shape}"


SWEEP: tuple[SweepCase, ...] = (
    SweepCase("default", "default"),
    SweepCase("grey", "mottled"),  # the take: blue-grey and tan patches, grey studio
    SweepCase("grey", "backdrop", "broad"),
    SweepCase("grey", "mottled-fine", "short-slim"),
    SweepCase("textured", "mottled-coarse"),
    SweepCase("textured", "backdrop", "tall-male"),
    SweepCase("green-screen", "saturated", "broad"),
    SweepCase("green-screen", "backdrop"),
    SweepCase("dark", "light", "short-slim"),
    SweepCase("dark", "two-piece"),
    SweepCase("hard-light", "dark", "tall-male"),
    SweepCase("hard-light", "mottled", "broad"),
    SweepCase("1", "1", "short-slim"),
    SweepCase("2", "2"),
)
"""At least 12 combinations, clothing of the backdrop's colour in three studios, four bodies."""


@dataclass(frozen=True)
class RenderedFrame:
    """One frame of a case.

    images, plates : camera id -> (H, W, 3) uint8
    masks : camera id -> (H, W) bool, the true silhouettes
    vertices : (V, 3) float, faces : (F, 3) int, the true posed mesh
    joints : (J, 3) float, the simulator's true joints (``GT_JOINT_NAMES`` order)
    """

    images: dict[str, np.ndarray]
    plates: dict[str, np.ndarray]
    masks: dict[str, np.ndarray]
    vertices: np.ndarray
    faces: np.ndarray
    joints: np.ndarray


def render_case(
    case: SweepCase,
    rig: RigConfig,
    times_s: Sequence[float],
    action: str = "arm-stretch",
    camera_ids: Sequence[str] | None = None,
    seed: int = 0,
    fps: float = 5.0,
) -> list[RenderedFrame]:
    """Render a case at the given motion times, with the clean plates and true masks."""
    from drivers.sim.actions import make_action
    from drivers.sim.body import BODY_SHAPES, BodyModel, load_body_asset
    from drivers.sim.render import Renderer, SurfaceMesh

    cameras = [c for c in rig.cameras if camera_ids is None or c.id in camera_ids]
    look = studio_look(case.studio, len(cameras), seed=seed)
    renderer = Renderer(
        cameras,
        look.studio,
        seed=seed,
        texture=clothing_texture(case.clothing, look),
        responses=look.responses,
    )
    body = BodyModel(load_body_asset(), BODY_SHAPES[case.body_shape])
    motion = make_action(action, body)
    plates = {c.id: renderer.clean_plate(c.id) for c in cameras}
    frames = []
    for k, t in enumerate(times_s):
        posed = body.pose(motion.pose_at(t))
        mesh = SurfaceMesh(posed.vertices, posed.faces, posed.texcoords, posed.material)
        shutter_open = None
        if look.motion_blur > 0:
            earlier = body.pose(motion.pose_at(max(t - look.motion_blur / fps, 0.0)))
            shutter_open = SurfaceMesh(
                earlier.vertices, earlier.faces, earlier.texcoords, earlier.material
            )
        images, masks = renderer.render_with_masks(mesh, k, shutter_open=shutter_open)
        frames.append(
            RenderedFrame(
                images,
                plates,
                masks,
                np.asarray(posed.vertices),
                np.asarray(posed.faces),
                np.asarray(posed.joints),
            )
        )
    return frames
