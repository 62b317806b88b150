"""The simulated renderer: geometry through the lens distortion, silhouettes, texture,
shadows, noise and determinism, measured on small images and simple meshes."""

from __future__ import annotations

import cv2
import numpy as np
import open3d as o3d
import pytest

from drivers.config import CameraConfig
from drivers.sim.body import GT_JOINT_NAMES, BodyAssetError, BodyModel, load_body_asset
from drivers.sim.layout import look_at
from drivers.sim.render import Renderer, RenderError, SurfaceMesh
from drivers.sim.studio import Studio, StudioError
from drivers.sim.texture import Material

DIST = (-0.22, 0.06, 0.0008, -0.0006, 0.0)
"""A strong barrel distortion: several pixels at the image corners."""


def make_camera(
    camera_id: str,
    eye: tuple[float, float, float],
    target: tuple[float, float, float] = (0.0, 0.0, 1.0),
    *,
    width: int = 160,
    height: int = 120,
    focal: float = 150.0,
    dist: tuple[float, ...] = DIST,
) -> CameraConfig:
    R, t = look_at(eye, target)
    K = ((focal, 0.0, (width - 1) / 2 + 1.3), (0.0, focal, (height - 1) / 2 - 0.7), (0, 0, 1))
    return CameraConfig(
        id=camera_id,
        backend="sim",
        width=width,
        height=height,
        K=K,
        dist=dist,
        R=tuple(tuple(row) for row in R.tolist()),
        t=tuple(t.tolist()),
    )


def ring_cameras(count: int = 4, **kwargs: object) -> list[CameraConfig]:
    cams = []
    for k in range(count):
        angle = 2 * np.pi * k / count + 0.3
        eye = (2.6 * np.cos(angle), 2.6 * np.sin(angle), 1.0 + 0.8 * (k % 2))
        cams.append(make_camera(f"cam{k:02d}", eye, **kwargs))  # type: ignore[arg-type]
    return cams


def mesh_of(legacy: o3d.geometry.TriangleMesh, material: Material) -> SurfaceMesh:
    v = np.asarray(legacy.vertices)
    return SurfaceMesh(v, np.asarray(legacy.triangles), v.copy(), np.full(len(v), material))


def sphere(
    center: tuple[float, float, float], radius: float, material: Material = Material.SHIRT
) -> SurfaceMesh:
    legacy = o3d.geometry.TriangleMesh.create_sphere(radius, resolution=60)
    legacy.translate(center)
    return mesh_of(legacy, material)


def limb(a: tuple[float, float, float], b: tuple[float, float, float], r: float) -> SurfaceMesh:
    """A cylinder from a to b (trousers)."""
    start, end = np.asarray(a, float), np.asarray(b, float)
    length = float(np.linalg.norm(end - start))
    legacy = o3d.geometry.TriangleMesh.create_cylinder(r, length, resolution=20, split=4)
    axis = (end - start) / length
    side = np.cross(axis, (1.0, 0.0, 0.0))
    side /= np.linalg.norm(side)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([side, np.cross(axis, side), axis])
    pose[:3, 3] = (start + end) / 2
    legacy.transform(pose)
    return mesh_of(legacy, Material.TROUSERS)


def stick_person() -> SurfaceMesh:
    """Legs, a torso and a head standing at the origin, feet on the floor."""
    return SurfaceMesh.concatenate(
        [
            limb((-0.1, 0.0, 0.0), (-0.1, 0.0, 0.95), 0.07),
            limb((0.1, 0.0, 0.0), (0.1, 0.0, 0.95), 0.07),
            limb((0.0, 0.0, 0.95), (0.0, 0.0, 1.5), 0.17),
            sphere((0.0, 0.0, 1.65), 0.11, Material.SKIN),
        ]
    )


def project(cam: CameraConfig, points: np.ndarray) -> np.ndarray:
    """cv2.projectPoints with the camera's full calibration: (N, 3) -> (N, 2) pixels."""
    rvec, _ = cv2.Rodrigues(cam.R_array)
    uv, _ = cv2.projectPoints(
        np.asarray(points, np.float64), rvec, cam.t_array, cam.K_array, cam.dist_array
    )
    return uv.reshape(-1, 2)


def luminance(image: np.ndarray) -> np.ndarray:
    return image.astype(np.float64) @ np.array([0.299, 0.587, 0.114])


def test_pixel_rays_reproject_onto_their_pixels_through_distortion() -> None:
    cam = make_camera("cam00", (2.5, -0.4, 1.3), dist=DIST)
    renderer = Renderer([cam], noise_sigma=0.0)
    origin, dirs = renderer.pixel_rays("cam00")
    points = origin + 2.0 * dirs.reshape(-1, 3).astype(np.float64)
    rows, cols = np.mgrid[0 : cam.height, 0 : cam.width]
    error = np.linalg.norm(
        project(cam, points) - np.column_stack([cols.ravel(), rows.ravel()]), axis=1
    )
    assert error.max() < 0.01, f"worst reprojection error {error.max():.4f} px"
    # the distortion is really there: ignoring it misplaces the corner pixels by pixels
    undistorted = project(cam.model_copy(update={"dist": (0.0,) * 5}), points)
    shift = np.linalg.norm(undistorted - np.column_stack([cols.ravel(), rows.ravel()]), axis=1)
    assert shift.max() > 5.0


def test_projected_surface_points_land_inside_the_mask() -> None:
    cams = ring_cameras(4)
    center = np.array([0.25, -0.15, 1.1])
    ball = sphere(tuple(center), 0.3)
    renderer = Renderer(cams, noise_sigma=0.0)
    _, masks = renderer.render_with_masks(ball, 0)
    for cam in cams:
        to_camera = cam.center - ball.vertices
        normals = (ball.vertices - center) / 0.3
        cosine = np.sum(normals * to_camera, axis=1) / np.linalg.norm(to_camera, axis=1)
        front = ball.vertices[cosine > 0.35]  # clearly visible, not at the silhouette
        uv = np.rint(project(cam, front)).astype(int)
        inside = masks[cam.id][uv[:, 1], uv[:, 0]]
        assert len(front) > 500
        assert inside.mean() == 1.0, f"{cam.id}: {inside.mean():.4f} of the points in the mask"


def test_small_sphere_near_the_corner_is_where_project_points_puts_it() -> None:
    cam = make_camera("cam00", (0.0, -2.5, 1.0), (0.0, 0.0, 1.0), width=200, height=160)
    # a point that projects close to the top-left corner of the distorted image
    corner_pixel = np.array([[[14.0, 12.0]]])
    ray_cam = cv2.undistortPoints(corner_pixel, cam.K_array, cam.dist_array).reshape(2)
    depth = 2.4
    center = cam.R_array.T @ (np.array([*ray_cam, 1.0]) * depth - cam.t_array)
    renderer = Renderer([cam], noise_sigma=0.0)
    _, masks = renderer.render_with_masks(sphere(tuple(center), 0.05), 0)
    rows, cols = np.nonzero(masks["cam00"])
    centroid = np.array([cols.mean(), rows.mean()])
    expected = project(cam, center[None])[0]
    pinhole = project(cam.model_copy(update={"dist": (0.0,) * 5}), center[None])[0]
    assert len(rows) > 20
    assert np.linalg.norm(centroid - expected) < 0.6
    assert np.linalg.norm(centroid - pinhole) > 4.0


@pytest.mark.parametrize("k1", [0.0, -0.25])
def test_sphere_mask_area_matches_the_analytic_area(k1: float) -> None:
    # on the optical axis the silhouette is a disc of normalised radius r / sqrt(d^2 - r^2),
    # scaled radially by the distortion polynomial
    radius, distance, focal = 0.5, 2.5, 160.0
    cam = make_camera(
        "cam00", (0.0, -distance, 1.2), (0.0, 0.0, 1.2), focal=focal, dist=(k1, 0.0, 0, 0, 0)
    )
    cam = cam.model_copy(update={"K": ((focal, 0, 79.5), (0, focal, 59.5), (0, 0, 1))})
    renderer = Renderer([cam], noise_sigma=0.0)
    _, masks = renderer.render_with_masks(sphere((0.0, 0.0, 1.2), radius), 0)
    rho = radius / np.sqrt(distance**2 - radius**2)
    pinhole = np.pi * (focal * rho) ** 2
    expected = pinhole * (1 + k1 * rho**2) ** 2
    area = int(masks["cam00"].sum())
    assert abs(area - expected) / expected < 0.01, f"area {area} px vs {expected:.0f} px"
    if k1:
        assert abs(area - pinhole) / pinhole > 0.015, "the distortion shrinks the disc"


def test_same_seed_gives_identical_bytes_and_other_seeds_or_frames_differ() -> None:
    cams = ring_cameras(2)
    person = stick_person()
    first = Renderer(cams, seed=3).render(person, 5)
    again = Renderer(cams, seed=3).render(person, 5)
    other_seed = Renderer(cams, seed=4).render(person, 5)
    other_frame = Renderer(cams, seed=3).render(person, 6)
    for cam in cams:
        assert first[cam.id].dtype == np.uint8
        assert first[cam.id].shape == (cam.height, cam.width, 3)
        assert first[cam.id].tobytes() == again[cam.id].tobytes()
        assert not np.array_equal(first[cam.id], other_seed[cam.id])
        # a new noise draw: the difference of two frames has sqrt(2) times the noise sigma
        diff = first[cam.id].astype(float) - other_frame[cam.id].astype(float)
        assert 2.0 * np.sqrt(2) * 0.9 < diff.std() < 2.0 * np.sqrt(2) * 1.1
    # the cameras' noise draws are independent too, and do not depend on which are rendered
    assert not np.array_equal(first["cam00"], first["cam01"])
    alone = Renderer(cams, seed=3).render(person, 5, camera_ids=["cam01"])
    assert list(alone) == ["cam01"]
    assert alone["cam01"].tobytes() == first["cam01"].tobytes()


def test_clean_plate_equals_the_person_free_render_up_to_noise() -> None:
    cams = ring_cameras(2)
    renderer = Renderer(cams, seed=1, noise_sigma=2.0)
    empty = renderer.render(SurfaceMesh.empty(), 0)
    for cam in cams:
        plate = renderer.clean_plate(cam.id)
        diff = plate.astype(float) - empty[cam.id].astype(float)
        assert abs(diff.mean()) < 0.05
        assert 2.0 * np.sqrt(2) * 0.9 < diff.std() < 2.0 * np.sqrt(2) * 1.1
        assert not np.array_equal(plate, renderer.clean_plate(cam.id, index=1))
    noiseless = Renderer(cams, noise_sigma=0.0)
    person = stick_person()
    images, masks = noiseless.render_with_masks(person, 0)
    for cam in cams:
        plate = noiseless.clean_plate(cam.id).astype(int)
        outside = ~masks[cam.id]
        change = images[cam.id].astype(int)[outside] - plate[outside]
        assert change.max() <= 0, "the person only darkens the studio (shadows)"
        assert np.mean(change.min(axis=1) < 0) < 0.1, "shadowed pixels are a small part"
        assert masks[cam.id].mean() > 0.01


def test_texture_moves_with_the_surface() -> None:
    cam = make_camera("cam00", (0.3, -2.2, 1.3), (0.0, 0.0, 1.0), focal=420.0)
    renderer = Renderer([cam], noise_sigma=0.0)
    center = np.array([0.0, 0.0, 1.0])
    ball = sphere(tuple(center), 0.13)
    shift = np.array([0.07, -0.04, 0.03])
    moved = SurfaceMesh(ball.vertices + shift, ball.faces, ball.texcoords, ball.material)
    image_a, masks_a = renderer.render_with_masks(ball, 0)
    image_b, masks_b = renderer.render_with_masks(moved, 0)
    to_camera = cam.center - (center + shift / 2)
    normals = (ball.vertices - center) / 0.13
    front = np.sum(normals * to_camera / np.linalg.norm(to_camera), axis=1) > 0.6
    uv_a = project(cam, ball.vertices[front]).astype(np.float32)
    uv_b = project(cam, moved.vertices[front]).astype(np.float32)

    def sample(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
        return cv2.remap(
            image.astype(np.float32), uv[:, 0:1], uv[:, 1:2], cv2.INTER_LINEAR
        ).reshape(-1, 3)

    colour_a = sample(image_a["cam00"], uv_a)
    matched = np.abs(colour_a - sample(image_b["cam00"], uv_b)).mean()
    world_fixed = np.abs(colour_a - sample(image_b["cam00"], uv_a)).mean()
    assert front.sum() > 300
    for mask, uv in ((masks_a, uv_a), (masks_b, uv_b)):
        pixel = np.rint(uv).astype(int)
        assert mask["cam00"][pixel[:, 1], pixel[:, 0]].all()
    assert colour_a.std(axis=0).mean() > 10, "the texture has contrast"
    assert matched < 0.1 * world_fixed, f"matched {matched:.1f} vs world-fixed {world_fixed:.1f}"
    assert matched < 2.0, "the same surface point has the same colour (8-bit levels)"


def test_shadow_darkens_the_floor_near_the_feet_mildly() -> None:
    cam = make_camera("cam00", (0.4, -2.4, 2.8), (0.0, 0.0, 0.2), width=200, height=150)
    renderer = Renderer([cam], noise_sigma=0.0)
    images, masks = renderer.render_with_masks(stick_person(), 0)
    plate = luminance(renderer.clean_plate("cam00"))
    image = luminance(images["cam00"])
    # floor points within 0.7 m of the feet, seen by the camera and not hidden by the person
    grid = np.stack(np.meshgrid(np.linspace(-0.7, 0.7, 57), np.linspace(-0.7, 0.7, 57)), -1)
    floor = np.column_stack([grid.reshape(-1, 2), np.zeros(57 * 57)])
    floor = floor[np.linalg.norm(floor[:, :2], axis=1) < 0.7]
    uv = np.rint(project(cam, floor)).astype(int)
    seen = (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
    uv = uv[seen]
    uv = uv[~masks["cam00"][uv[:, 1], uv[:, 0]]]
    lit, shaded = plate[uv[:, 1], uv[:, 0]], image[uv[:, 1], uv[:, 0]]
    darkening = 1.0 - shaded.mean() / lit.mean()
    assert len(uv) > 500
    assert 0.01 < darkening < 0.25, f"floor near the feet darker by {darkening:.1%}"
    assert (shaded <= lit + 1e-9).all()
    assert (shaded / lit).min() > 0.6, "even the core of the shadow keeps most of the light"


def test_vignetting_darkens_the_corners() -> None:
    cam = make_camera("cam00", (0.0, -2.5, 1.2), (0.0, 0.0, 1.2))
    flat = Renderer([cam], noise_sigma=0.0).clean_plate("cam00").astype(float)
    dim = Renderer([cam], noise_sigma=0.0, vignetting=0.3).clean_plate("cam00").astype(float)
    ratio = (dim.sum(axis=2) + 1e-9) / (flat.sum(axis=2) + 1e-9)
    assert ratio[55:65, 75:85].mean() > 0.99
    assert 0.66 < ratio[:3, :3].mean() < 0.74


def test_renders_the_makehuman_body() -> None:
    try:
        asset = load_body_asset()
    except BodyAssetError as exc:
        pytest.skip(f"packaged body asset not built: {exc}")
    model = BodyModel(asset)
    body = model.pose(model.identity_pose())
    mesh = SurfaceMesh(body.vertices, body.faces, body.texcoords, body.material)
    cams = ring_cameras(3, width=120, height=160, focal=170.0)
    renderer = Renderer(cams, noise_sigma=0.0)
    images, masks = renderer.render_with_masks(mesh, 0)
    head = body.joints[GT_JOINT_NAMES.index("head")]
    for cam in cams:
        mask = masks[cam.id]
        u, v = np.rint(project(cam, head[None])[0]).astype(int)
        assert mask[v, u], f"{cam.id}: the head joint projects outside the silhouette"
        assert 0.02 < mask.mean() < 0.5
        # every material is lit and textured, none renders black or saturated
        person = images[cam.id][mask].astype(float)
        assert 20 < person.mean() < 230
        assert person.std() > 10


def test_bad_inputs_raise_clear_errors() -> None:
    cams = ring_cameras(1)
    renderer = Renderer(cams)
    with pytest.raises(RenderError, match="unknown camera"):
        renderer.render(SurfaceMesh.empty(), 0, camera_ids=["nope"])
    with pytest.raises(RenderError, match="texcoords"):
        SurfaceMesh(np.zeros((3, 3)), np.array([[0, 1, 2]]), np.zeros((2, 3)), np.zeros(3))
    with pytest.raises(RenderError, match="faces index"):
        SurfaceMesh(np.zeros((3, 3)), np.array([[0, 1, 3]]), np.zeros((3, 3)), np.zeros(3))
    with pytest.raises(RenderError, match="material code"):
        ball = sphere((0, 0, 1), 0.2)
        renderer.render(
            SurfaceMesh(ball.vertices, ball.faces, ball.texcoords, ball.material + 9), 0
        )
    with pytest.raises(StudioError, match="outside the studio"):
        Renderer([make_camera("far", (9.0, 0.0, 1.0))], Studio(wall_radius=6.0))
