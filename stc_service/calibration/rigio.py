"""Between rig configs (``drivers.config``) and the calibration modules' camera models."""

from __future__ import annotations

from collections.abc import Sequence

from drivers.config import CameraConfig, RigConfig, RigConfigError, parse_rig
from stc_service.calibration.camera_model import CameraModel
from stc_service.calibration.errors import CalibrationError


def model_from_config(cam: CameraConfig) -> CameraModel:
    """A rig camera as a :class:`CameraModel` (5 distortion coefficients; more are cut)."""
    return CameraModel(
        cam.id, cam.width, cam.height, cam.K_array, cam.dist_array[:5], cam.R_array, cam.t_array
    )


def models_from_rig(rig: RigConfig) -> list[CameraModel]:
    return [model_from_config(c) for c in rig.cameras]


def rig_with_cameras(template: RigConfig, cameras: Sequence[CameraModel]) -> RigConfig:
    """The template rig with these cameras' calibrations (by id; the template's backend,
    serial and model kept). Template cameras without a calibration are left out."""
    by_id = {c.id: c for c in cameras}
    entries = []
    for cam in template.cameras:
        model = by_id.get(cam.id)
        if model is None:
            continue
        entry = cam.model_dump(mode="json", exclude_none=True)
        entry.update(
            width=model.width,
            height=model.height,
            K=[[float(v) for v in row] for row in model.K],
            dist=[float(v) for v in model.dist],
            R=[[float(v) for v in row] for row in model.R],
            t=[float(v) for v in model.t],
        )
        entries.append(entry)
    raw = template.to_yaml_dict()
    raw["cameras"] = entries
    try:
        return parse_rig(raw, f"calibrated {template.name}")
    except RigConfigError as exc:
        raise CalibrationError(f"the calibration is not a valid rig config: {exc}") from None
