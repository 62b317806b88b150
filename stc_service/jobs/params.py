"""Typed parameters of the per-frame and per-sequence tasks."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

from stc_service.reconstruction.pipeline import ReconstructionParams
from stc_service.skeleton.align import AlignParams
from stc_service.skeleton.initial import SURFACE_PARAMS, InitialParams
from stc_service.skeleton.temporal import AdjustParams

UpAxis = Literal["z", "y"]
LengthUnit = Literal["m", "dm", "cm", "mm"]

UNIT_TO_METRES: dict[str, float] = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001}


@dataclass(frozen=True)
class MeshReading:
    """How to read an imported mesh sequence (``docs/architecture.md``, "Mesh sequence").

    up : the file's up axis; ``y`` files are turned to the world's +z up.
    units : the file's length unit; coordinates are scaled to metres.
    """

    up: UpAxis = "z"
    units: LengthUnit = "m"

    def __post_init__(self) -> None:
        if self.up not in ("z", "y"):
            raise ValueError(f"up must be 'z' or 'y', got {self.up!r}")
        if self.units not in UNIT_TO_METRES:
            raise ValueError(f"units must be one of {tuple(UNIT_TO_METRES)}, got {self.units!r}")


@dataclass(frozen=True)
class PipelineParams:
    """Everything the tasks run with; picklable, so it travels to remote workers.

    reconstruction : the parameters of ``reconstruct_frame``, None for its defaults (the
        capture volume always comes from the capture's rig.yaml).
    skeleton : the parameters of ``initial_skeleton``, None for its defaults.
    align : left/right alignment of the sequence.
    temporal : the parameters of ``adjust_sequence`` (alignment's successor: outlier
        rejection, the L0 model, smoothing, bone lengths), None for its defaults.
    mesh_folder : where per-frame meshes are written, relative to the output directory
        (``"."`` = the output directory itself, as ``stc reconstruct -o MESH_DIR`` wants).
    keep_meshes : write the per-frame mesh (PLY); off only when nothing reads it back.
    extract_skeleton : run the initial skeleton per frame and the sequence task
        (``stc reconstruct`` turns it off: meshes only).
    mesh_reading : how ``mesh_task`` reads imported meshes.
    facing : the actor's expected forward direction (world, unit); None = the rig's
        ``actor.facing`` for captures and +y for imported meshes.
    """

    reconstruction: ReconstructionParams | None = None
    skeleton: InitialParams | None = None
    align: AlignParams = field(default_factory=AlignParams)
    temporal: AdjustParams | None = None
    mesh_folder: str = "meshes"
    keep_meshes: bool = True
    extract_skeleton: bool = True
    mesh_reading: MeshReading = field(default_factory=MeshReading)
    facing: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if not (self.keep_meshes or self.extract_skeleton):
            raise ValueError("nothing to do: keep_meshes and extract_skeleton are both off")
        if not self.mesh_folder or self.mesh_folder.startswith(("/", "..")):
            raise ValueError(
                f"mesh_folder must be a relative folder inside the output directory, "
                f"got {self.mesh_folder!r}"
            )

    def skeleton_for(self, source: Literal["hull", "surface"]) -> InitialParams | None:
        """The initial skeleton's settings for meshes from our reconstruction (``hull``) or
        imported surfaces (``surface``): ``skeleton`` where set, else that source's own."""
        if self.skeleton is not None:
            return self.skeleton
        return SURFACE_PARAMS if source == "surface" else None

    def with_strict_views(self, strict: bool) -> PipelineParams:
        """These parameters with an unusable view failing its frame (``strict``) or dropped
        like a missing view and recorded (the default)."""
        reconstruction = self.reconstruction or ReconstructionParams()
        policy: Literal["fail", "drop"] = "fail" if strict else "drop"
        return replace(self, reconstruction=replace(reconstruction, on_bad_view=policy))
