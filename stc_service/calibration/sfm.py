"""The structure-from-motion route (the paper's): pycolmap on frame sets of a textured scene.

SIFT features, exhaustive matching and incremental mapping give every camera its
intrinsics (COLMAP's ``OPENCV`` model = ours with k3 = 0) and a pose, in an arbitrary
frame and scale. The board lying on the floor, detected in the same images and
triangulated with the SfM cameras, then gives the similarity to the world frame (metres,
+z up); a known distance between two camera centres can fix the scale instead.

pycolmap works on files: the images are copied into a scratch folder as
``<camera>/<frame>.png`` so that one COLMAP camera (one set of intrinsics) serves every
frame of a physical camera. The scene must be static across the frame sets.
"""

from __future__ import annotations

import logging
import math
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from stc_service.calibration.board import BoardSpec
from stc_service.calibration.camera_model import CameraModel
from stc_service.calibration.detect import Sighting
from stc_service.calibration.errors import CalibrationError
from stc_service.calibration.world import (
    FloorPlacement,
    similarity_transform,
    transform_camera,
    world_from_floor_board,
)

_COLMAP_HALF_PIXEL = 0.5
_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class KnownDistance:
    """The distance in metres between two cameras' centres (a tape measure), for scale."""

    camera_a: str
    camera_b: str
    metres: float


@dataclass(frozen=True)
class SfmOptions:
    """max_features : SIFT features per image; refine_principal_point : free the principal
    points in one last global bundle adjustment (COLMAP holds them at the image centre;
    on the simulated rig freeing them made focal lengths worse, 0.6 % -> 4 %)."""

    max_features: int = 8192
    refine_principal_point: bool = False
    seed: int = 0
    threads: int = -1
    floor: FloorPlacement = field(default_factory=FloorPlacement)
    known_distance: KnownDistance | None = None


@dataclass(frozen=True, eq=False)
class SfmModel:
    """What mapping gave, in its own frame: cameras (averaged over their registered
    images), per camera reprojection RMS (px) and 3D points seen; cameras not registered;
    the scene points (N, 3)."""

    cameras: dict[str, CameraModel]
    rms_px: dict[str, float]
    points_seen: dict[str, int]
    images: dict[str, int]
    unregistered: tuple[str, ...]
    points: np.ndarray


@dataclass(frozen=True, eq=False)
class WorldAlignment:
    """X_world = scale R X_sfm + t; the floor-board corners' fit residual RMS (m), their
    count and centroid in the SfM frame (3,)."""

    scale: float
    R: np.ndarray
    t: np.ndarray
    residual_m: float
    corners: int
    sfm_centroid: np.ndarray


def _cam_from_world(image: object) -> tuple[np.ndarray, np.ndarray]:
    pose = image.cam_from_world  # type: ignore[attr-defined]
    rigid = pose() if callable(pose) else pose
    return np.asarray(rigid.rotation.matrix(), dtype=np.float64), np.asarray(
        rigid.translation, dtype=np.float64
    )


def _opencv_intrinsics(camera: object) -> tuple[np.ndarray, np.ndarray]:
    """A COLMAP OPENCV camera as our K, dist (OpenCV pixel centres)."""
    fx, fy, cx, cy, k1, k2, p1, p2 = (float(v) for v in camera.params)  # type: ignore[attr-defined]
    K = np.array(
        [[fx, 0.0, cx - _COLMAP_HALF_PIXEL], [0.0, fy, cy - _COLMAP_HALF_PIXEL], [0, 0, 1.0]]
    )
    return K, np.array([k1, k2, p1, p2, 0.0])


def _colmap_params(camera: CameraModel) -> list[float]:
    K, d = camera.K, camera.dist
    return [K[0, 0], K[1, 1], K[0, 2] + _COLMAP_HALF_PIXEL, K[1, 2] + _COLMAP_HALF_PIXEL, *d[:4]]


def _mean_pose(poses: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Mean rotation (chordal) and mean centre of several poses of one camera."""
    R_mean = Rotation.from_matrix(np.stack([R for R, _ in poses])).mean().as_matrix()
    centre = np.mean([-R.T @ t for R, t in poses], axis=0)
    return R_mean, -R_mean @ centre


def reconstruct(
    image_files: Mapping[str, Sequence[Path]],
    sizes: Mapping[str, tuple[int, int]],
    work_dir: Path,
    options: SfmOptions | None = None,
    initial: Mapping[str, CameraModel] | None = None,
) -> SfmModel:
    """Run feature extraction, matching and incremental mapping.

    image_files : camera id -> its images, one per frame set (same order for every camera)
    sizes : camera id -> (width, height)
    initial : intrinsics to hold (``--refine``: e.g. a ChArUco calibration's); None =
        COLMAP estimates them from its own guess
    """
    import pycolmap

    options = options or SfmOptions()
    pycolmap.logging.minloglevel = 2  # COLMAP logs every registration at INFO; keep errors
    work_dir = Path(work_dir)
    images_dir = work_dir / "images"
    if images_dir.exists():
        shutil.rmtree(images_dir)
    names: list[str] = []
    for camera_id, files in image_files.items():
        for k, src in enumerate(files):
            dst = images_dir / camera_id / f"{k:06d}{Path(src).suffix}"
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
            names.append(f"{camera_id}/{dst.name}")
    if len(image_files) < 3:
        raise CalibrationError("SfM needs the images of at least 3 cameras")
    database = work_dir / "database.db"
    database.unlink(missing_ok=True)

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "OPENCV"
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.sift.max_num_features = options.max_features
    extraction.num_threads = options.threads
    extraction.use_gpu = False
    pycolmap.extract_features(
        database,
        images_dir,
        image_names=names,
        camera_mode=pycolmap.CameraMode.PER_FOLDER,
        reader_options=reader,
        extraction_options=extraction,
        device=pycolmap.Device.cpu,
    )
    if initial:
        _set_initial_intrinsics(database, initial)
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = options.threads
    matching.use_gpu = False
    pycolmap.match_exhaustive(database, matching_options=matching, device=pycolmap.Device.cpu)

    pipeline = pycolmap.IncrementalPipelineOptions()
    if initial:  # refine mode: keep the given lenses, let SfM place the cameras
        pipeline.ba_refine_focal_length = False
        pipeline.ba_refine_extra_params = False
        pipeline.ba_refine_principal_point = False
    pipeline.random_seed = options.seed
    pipeline.num_threads = options.threads
    pipeline.multiple_models = False
    (work_dir / "sparse").mkdir(parents=True, exist_ok=True)
    models = pycolmap.incremental_mapping(database, images_dir, work_dir / "sparse", pipeline)
    if not models:
        raise CalibrationError(
            "SfM registered no images: the scene has too little texture seen by several "
            "cameras, or the frame sets differ (the scene must be static)"
        )
    model = max(models.values(), key=lambda m: m.num_reg_images())
    if options.refine_principal_point:
        _refine_with_principal_point(model)
    return _read_model(model, image_files, sizes)


def _refine_with_principal_point(model: Any) -> None:
    """One last global bundle adjustment that also frees the principal points (COLMAP
    holds them at the image centre while mapping); two cameras fix the gauge."""
    import pycolmap

    config = pycolmap.BundleAdjustmentConfig()
    for image_id in model.reg_image_ids():
        config.add_image(image_id)
    config.fix_gauge(pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD)
    options = pycolmap.BundleAdjustmentOptions()
    options.refine_principal_point = True
    options.print_summary = False
    pycolmap.create_default_bundle_adjuster(options, config, model).solve()


def _set_initial_intrinsics(database: Path, initial: Mapping[str, CameraModel]) -> None:
    import pycolmap

    db = pycolmap.Database.open(database)
    try:
        for image in db.read_all_images():
            camera_id = image.name.split("/")[0]
            if camera_id not in initial:
                continue
            camera = db.read_camera(image.camera_id)
            camera.params = _colmap_params(initial[camera_id])
            camera.has_prior_focal_length = True
            db.update_camera(camera)
    finally:
        db.close()


def _read_model(
    model: object,
    image_files: Mapping[str, Sequence[Path]],
    sizes: Mapping[str, tuple[int, int]],
) -> SfmModel:
    poses: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    intrinsics: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    squared: dict[str, list[float]] = {}
    seen: dict[str, int] = {}
    points3d = model.points3D  # type: ignore[attr-defined]
    for image in model.images.values():  # type: ignore[attr-defined]
        if not image.has_pose:
            continue
        camera_id = image.name.split("/")[0]
        R, t = _cam_from_world(image)
        poses.setdefault(camera_id, []).append((R, t))
        intrinsics[camera_id] = _opencv_intrinsics(image.camera)
        for p2d in image.points2D:
            if p2d.has_point3D():
                point = points3d[p2d.point3D_id]
                squared.setdefault(camera_id, []).append(float(point.error) ** 2)
                seen[camera_id] = seen.get(camera_id, 0) + 1
    cameras, rms = {}, {}
    for camera_id, camera_poses in poses.items():
        width, height = sizes[camera_id]
        K, dist = intrinsics[camera_id]
        R, t = _mean_pose(camera_poses)
        cameras[camera_id] = CameraModel(camera_id, width, height, K, dist, R, t)
        errors = squared.get(camera_id, [])
        rms[camera_id] = math.sqrt(float(np.mean(errors))) if errors else math.nan
    points = np.array([p.xyz for p in points3d.values()], dtype=np.float64).reshape(-1, 3)
    return SfmModel(
        cameras=cameras,
        rms_px=rms,
        points_seen=seen,
        images={c: len(p) for c, p in poses.items()},
        unregistered=tuple(sorted(c for c in image_files if c not in cameras)),
        points=points,
    )


def triangulate(
    observations: Sequence[tuple[CameraModel, np.ndarray]],
) -> np.ndarray:
    """One point from its pixels in several cameras (linear, on undistorted rays).

    observations : (camera, pixel (2,)) pairs, at least two
    """
    rows = []
    for camera, pixel in observations:
        normalized = cv2.undistortPoints(
            np.asarray(pixel, dtype=np.float64).reshape(1, 1, 2), camera.K, camera.dist
        ).reshape(2)
        P = np.hstack([camera.R, camera.t[:, None]])
        rows.append(normalized[0] * P[2] - P[0])
        rows.append(normalized[1] * P[2] - P[1])
    _, _, Vt = np.linalg.svd(np.asarray(rows))
    X = Vt[-1]
    return X[:3] / X[3]


def align_to_floor_board(
    cameras: Mapping[str, CameraModel],
    floor_sightings: Sequence[Sighting],
    spec: BoardSpec,
    placement: FloorPlacement,
    min_views: int = 2,
) -> WorldAlignment:
    """The similarity that puts the triangulated floor-board corners where the board lies."""
    by_corner: dict[int, list[tuple[CameraModel, np.ndarray]]] = {}
    for sighting in floor_sightings:
        camera = cameras.get(sighting.camera_id)
        if camera is None:
            continue
        for corner_id, pixel in zip(sighting.corner_ids, sighting.corners, strict=True):
            by_corner.setdefault(int(corner_id), []).append((camera, pixel))
    usable = {k: v for k, v in by_corner.items() if len(v) >= min_views}
    if len(usable) < 4:
        seen_by = len({s.camera_id for s in floor_sightings if s.camera_id in cameras})
        raise CalibrationError(
            f"only {len(usable)} floor-board corners were seen by {min_views}+ of the "
            f"{len(cameras)} cameras SfM registered (the board was found by {seen_by} of "
            "them); SfM needs the board lying on the floor in view of several registered "
            "cameras to set the world frame and scale"
        )
    ids = sorted(usable)
    sfm_points = np.array([triangulate(usable[k]) for k in ids])
    R_wb, t_wb = world_from_floor_board(spec, placement)
    world_points = spec.corner_points()[ids] @ R_wb.T + t_wb
    s, R, t = similarity_transform(sfm_points, world_points)
    residual = s * sfm_points @ R.T + t - world_points
    rms = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
    return WorldAlignment(s, R, t, rms, len(ids), sfm_points.mean(axis=0))


def align_to_cameras(
    cameras: Mapping[str, CameraModel], reference: Mapping[str, CameraModel]
) -> WorldAlignment:
    """The similarity that puts the SfM camera centres onto a reference calibration's
    (refine mode keeps the reference's world frame)."""
    ids = sorted(set(cameras) & set(reference))
    if len(ids) < 3:
        raise CalibrationError("refining needs at least 3 cameras registered by SfM")
    source = np.array([cameras[c].center for c in ids])
    target = np.array([reference[c].center for c in ids])
    s, R, t = similarity_transform(source, target)
    residual = s * source @ R.T + t - target
    rms = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
    return WorldAlignment(s, R, t, rms, len(ids), source.mean(axis=0))


def to_world(
    cameras: Mapping[str, CameraModel],
    alignment: WorldAlignment,
    known_distance: KnownDistance | None = None,
) -> dict[str, CameraModel]:
    """Cameras in the world frame; ``known_distance`` overrides the board's scale (the
    board's centre stays where the board put it)."""
    scale, t = alignment.scale, alignment.t
    if known_distance is not None:
        a = cameras.get(known_distance.camera_a)
        b = cameras.get(known_distance.camera_b)
        if a is None or b is None:
            raise CalibrationError(
                f"known distance: cameras {known_distance.camera_a} and "
                f"{known_distance.camera_b} must both be registered"
            )
        scale = known_distance.metres / float(np.linalg.norm(a.center - b.center))
        t = alignment.t + (alignment.scale - scale) * alignment.R @ alignment.sfm_centroid
    return {cid: transform_camera(c, scale, alignment.R, t) for cid, c in cameras.items()}
