"""How far an estimated calibration is from a reference one (the sim's truth, an old one)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stc_service.calibration.camera_model import CameraModel, rotation_angle_deg
from stc_service.calibration.world import similarity_transform, transform_camera


@dataclass(frozen=True)
class CameraError:
    """centre_m : |C - C_ref|; rotation_deg : angle of R R_ref^T; focal_rel : max over fx, fy
    of |f / f_ref - 1|; principal_px : |(cx, cy) - ref|."""

    camera_id: str
    centre_m: float
    rotation_deg: float
    focal_rel: float
    principal_px: float


@dataclass(frozen=True)
class RigError:
    """Per camera errors, and the worst and median over the cameras compared."""

    cameras: tuple[CameraError, ...]

    def worst(self, field: str) -> float:
        return float(max(getattr(c, field) for c in self.cameras))

    def median(self, field: str) -> float:
        return float(np.median([getattr(c, field) for c in self.cameras]))

    def lines(self, title: str) -> list[str]:
        centre = (
            f"{1000 * self.median('centre_m'):.2f} / max {1000 * self.worst('centre_m'):.2f} mm"
        )
        rotation = f"{self.median('rotation_deg'):.3f} / max {self.worst('rotation_deg'):.3f} deg"
        focal = f"{100 * self.median('focal_rel'):.3f} / max {100 * self.worst('focal_rel'):.3f} %"
        return [
            f"{title}: {len(self.cameras)} cameras; centre median {centre}, rotation median "
            f"{rotation}, focal median {focal}, principal point max "
            f"{self.worst('principal_px'):.2f} px"
        ]


def compare_cameras(estimated: Sequence[CameraModel], reference: Sequence[CameraModel]) -> RigError:
    """Errors of every estimated camera against the reference camera of the same id."""
    by_id = {c.id: c for c in reference}
    rows = []
    for cam in estimated:
        ref = by_id[cam.id]
        focal = max(abs(cam.K[0, 0] / ref.K[0, 0] - 1.0), abs(cam.K[1, 1] / ref.K[1, 1] - 1.0))
        rows.append(
            CameraError(
                cam.id,
                float(np.linalg.norm(cam.center - ref.center)),
                rotation_angle_deg(cam.R, ref.R),
                float(focal),
                float(np.linalg.norm(cam.K[:2, 2] - ref.K[:2, 2])),
            )
        )
    return RigError(tuple(rows))


def aligned(
    estimated: Sequence[CameraModel], reference: Sequence[CameraModel], with_scale: bool = True
) -> list[CameraModel]:
    """The estimated cameras moved by the similarity that best maps their centres onto the
    reference's: separates the rig's internal error from the error of its world frame."""
    by_id = {c.id: c for c in reference}
    source = np.array([c.center for c in estimated])
    target = np.array([by_id[c.id].center for c in estimated])
    s, R, t = similarity_transform(source, target, with_scale)
    return [transform_camera(c, s, R, t) for c in estimated]
