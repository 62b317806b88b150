"""Photo-consistency carving: a dent no silhouette can see, filmed by the real renderer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from drivers.config import load_rig
from drivers.sim.render import Renderer, SurfaceMesh
from drivers.sim.texture import Material
from stc_service.jobs.capture_io import camera_calibs
from stc_service.reconstruction.hull import HullParams, SilhouetteView, VolumeBox, visual_hull
from stc_service.reconstruction.mesh import surface_points
from stc_service.reconstruction.metrics import sample_surface
from stc_service.reconstruction.refine import (
    RefineParams,
    boundary_faces,
    carved_field,
    colour_spread,
    colour_views,
    space_carve,
)
from stc_service.reconstruction.silhouette import signed_distance, silhouette

SIM_50 = Path(__file__).resolve().parent.parent / "rig_config" / "sim-50.yaml"
CENTRE = np.array([0.0, 0.0, 0.6])
HALF = np.array([0.25, 0.25, 0.35])
DENT_RADIUS, DENT_DEPTH = 0.12, 0.06
_SPHERE_R = (DENT_RADIUS**2 + DENT_DEPTH**2) / (2 * DENT_DEPTH)
_SPHERE_C = CENTRE + [0.0, HALF[1] + _SPHERE_R - DENT_DEPTH, 0.0]


def _grid_faces(n: int, offset: int) -> np.ndarray:
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel() + offset
    return np.concatenate([np.stack([a, a + n, a + 1], 1), np.stack([a + 1, a + n, a + n + 1], 1)])


def dented_box(n: int = 80) -> tuple[np.ndarray, np.ndarray]:
    """A textured box with a spherical dent in its +y face: vertices (V, 3), faces (F, 3)."""
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    lo, hi = CENTRE - HALF, CENTRE + HALF
    vertices: list[np.ndarray] = []
    faces: list[np.ndarray] = []
    for axis in range(3):
        for value in (lo[axis], hi[axis]):
            a, b = [k for k in range(3) if k != axis]
            p = np.zeros((n * n, 3))
            p[:, axis] = value
            p[:, a] = lo[a] + u.ravel() * 2 * HALF[a]
            p[:, b] = lo[b] + v.ravel() * 2 * HALF[b]
            if axis == 1 and value == hi[1]:
                r = np.hypot(p[:, 0] - CENTRE[0], p[:, 2] - CENTRE[2])
                cap = np.sqrt(np.maximum(_SPHERE_R**2 - r**2, 0)) - (_SPHERE_R - DENT_DEPTH)
                p[:, 1] -= np.where(r < DENT_RADIUS, cap, 0.0)
            faces.append(_grid_faces(n, int(sum(len(x) for x in vertices))))
            vertices.append(p)
    return np.concatenate(vertices), np.concatenate(faces)


def inside_dented_box(points: np.ndarray) -> np.ndarray:
    in_box = np.all(np.abs(points - CENTRE) <= HALF, axis=1)
    return in_box & (np.linalg.norm(points - _SPHERE_C, axis=1) > _SPHERE_R)


def dent_error(points: np.ndarray) -> float:
    """Mean distance (m) of the surface points over the dent to the true dent surface."""
    over = (np.hypot(points[:, 0] - CENTRE[0], points[:, 2] - CENTRE[2]) < 0.8 * DENT_RADIUS) & (
        points[:, 1] > CENTRE[1] + HALF[1] - DENT_DEPTH - 0.02
    )
    return float(np.abs(np.linalg.norm(points[over] - _SPHERE_C, axis=1) - _SPHERE_R).mean())


@pytest.fixture(scope="module")
def dent_scene() -> dict[str, object]:
    rig = load_rig(SIM_50, render_scale=0.25)
    rig = rig.model_copy(update={"cameras": rig.cameras[::2]})
    vertices, faces = dented_box()
    mesh = SurfaceMesh(vertices, faces, vertices, np.full(len(vertices), Material.SHIRT))
    renderer = Renderer(rig.cameras, seed=3)
    images = renderer.render(mesh, 0)
    plates = {c.id: renderer.clean_plate(c.id) for c in rig.cameras}
    cameras = camera_calibs(rig)
    sdfs = {c.id: signed_distance(silhouette(images[c.id], plates[c.id])) for c in cameras}
    hull = visual_hull([SilhouetteView(c, sdfs[c.id]) for c in cameras], VolumeBox(), HullParams())
    return {"hull": hull, "views": colour_views(cameras, images, sdfs, 0.7)}


def test_carving_opens_the_dent_and_only_carves_empty_space(dent_scene: dict) -> None:
    hull = dent_scene["hull"]
    result = space_carve(hull, dent_scene["views"], RefineParams())
    carved = hull.corner + (np.argwhere(result.carved) + 0.5) * hull.voxel_size
    assert len(carved) > 200
    assert (~inside_dented_box(carved)).mean() > 0.98
    before = dent_error(surface_points(hull)[0])
    after = dent_error(surface_points(carved_field(hull, result))[0])
    assert before > 0.04  # the hull is blind to the 6 cm dent
    assert after < before - 0.003


def test_carving_costs_no_accuracy_elsewhere(dent_scene: dict) -> None:
    """Besides the dent it trims the hull's excess along the box's edges (empty space,
    by the first test); the carved surface is voxel-blocky, which may cost a fraction of a
    millimetre on average, no more."""
    hull = dent_scene["hull"]
    result = space_carve(hull, dent_scene["views"], RefineParams())
    vertices, faces = dented_box()
    reference = cKDTree(sample_surface(vertices, faces, 200000, np.random.default_rng(2)))
    before = reference.query(surface_points(hull)[0])[0].mean()
    after = reference.query(surface_points(carved_field(hull, result))[0])[0].mean()
    assert after < before + 0.0005
    assert result.stats["carve_rounds"] <= RefineParams().max_rounds


def test_colour_spread_ignores_one_outlier_and_flags_disagreement() -> None:
    rng = np.random.default_rng(0)
    base = np.array([120.0, 80.0, 60.0])
    consistent = base + rng.normal(0, 1.0, (8, 1, 3))
    outlier = consistent.copy()
    outlier[3, 0] = [20.0, 200.0, 90.0]
    disagree = rng.uniform(40, 200, (8, 1, 3))
    few = np.full((8, 1, 3), np.nan)
    few[:2, 0] = base
    colours = np.concatenate([consistent, outlier, disagree, few], axis=1).astype(np.float32)
    spread = colour_spread(colours)
    assert spread[0] < 1.5 and spread[1] < 1.5
    assert spread[2] > 20
    assert np.isnan(spread[3])


def test_boundary_faces_of_two_voxels() -> None:
    solid = np.zeros((3, 3, 3), bool)
    solid[1, 1, 1] = solid[2, 1, 1] = True
    vertices, triangles = boundary_faces(solid, np.zeros(3), 0.5)
    assert len(triangles) == 2 * 10
    assert vertices.min(axis=0).tolist() == [0.5, 0.5, 0.5]
    assert vertices.max(axis=0).tolist() == [1.5, 1.0, 1.0]


def test_sample_surface_is_area_uniform() -> None:
    vertices, faces = dented_box(n=20)
    points = sample_surface(vertices, faces, 20000, np.random.default_rng(1))
    top = points[:, 2] > CENTRE[2] + HALF[2] - 1e-9
    assert top.mean() == pytest.approx(0.25 / (0.25 + 4 * 0.35 + 0.25), abs=0.01)
