"""Meshing: surface points of known fields, Poisson, crop, manifold repair, watertightness."""

from __future__ import annotations

import numpy as np
import pytest

from stc_service.reconstruction.errors import ReconstructionError
from stc_service.reconstruction.hull import VolumeBox, VoxelField
from stc_service.reconstruction.mesh import (
    MeshParams,
    UnitBox,
    crop_to_support,
    drop_double_faces,
    is_watertight,
    make_manifold,
    mesh_volume,
    poisson_mesh,
    surface_points,
)


def _sphere_field(
    center: np.ndarray, radius: float, size: float, corner: np.ndarray, shape: tuple[int, int, int]
) -> VoxelField:
    idx = np.indices(shape).reshape(3, -1).T
    centres = corner + (idx + 0.5) * size
    values = (radius - np.linalg.norm(centres - center, axis=1)).reshape(shape)
    return VoxelField(
        corner=corner, voxel_size=size, values=values.astype(np.float32), exact=np.ones(shape, bool)
    )


@pytest.fixture(scope="module")
def sphere() -> VoxelField:
    return _sphere_field(
        np.array([0.02, -0.01, 0.5]), 0.2, 0.01, np.array([-0.25, -0.25, 0.25]), (50, 50, 50)
    )


def test_surface_points_lie_on_the_zero_level_with_outward_normals(sphere: VoxelField) -> None:
    points, normals = surface_points(sphere)
    radial = points - np.array([0.02, -0.01, 0.5])
    distance = np.linalg.norm(radial, axis=1)
    assert len(points) > 3000
    assert np.abs(distance - 0.2).max() < 3e-4  # linear interpolation of a curved field
    assert (np.einsum("ij,ij->i", normals, radial / distance[:, None]) > 0.99).all()


def test_floor_closes_the_surface_at_z_zero() -> None:
    # a hemisphere standing on the floor: the grid starts at z = 0 where it is inside
    field = _sphere_field(
        np.array([0.0, 0.0, 0.0]), 0.2, 0.01, np.array([-0.25, -0.25, 0.0]), (50, 50, 25)
    )
    points, normals = surface_points(field)
    cap = points[:, 2] < 1e-6
    assert cap.sum() > 300
    assert np.abs(points[cap, 2]).max() < 1e-9
    assert (normals[cap, 2] < -0.99).all()  # the sole faces down
    v, f = poisson_mesh(points, normals, UnitBox.from_volume(VolumeBox()))
    v, f, _ = crop_to_support(v, f, points)
    assert is_watertight(f)
    assert mesh_volume(v, f) == pytest.approx(2 / 3 * np.pi * 0.2**3, rel=0.03)


def test_poisson_sphere_is_closed_accurate_and_reproducible(sphere: VoxelField) -> None:
    points, normals = surface_points(sphere)
    box = UnitBox.from_volume(VolumeBox())
    v1, f1 = poisson_mesh(points, normals, box)
    v2, f2 = poisson_mesh(points, normals, box)
    assert np.array_equal(v1, v2) and np.array_equal(f1, f2)
    v, f, stats = crop_to_support(v1, f1, points)
    assert is_watertight(f)
    assert mesh_volume(v, f) == pytest.approx(4 / 3 * np.pi * 0.2**3, rel=0.02)
    radial = np.linalg.norm(v - np.array([0.02, -0.01, 0.5]), axis=1)
    assert np.abs(radial - 0.2).mean() < 0.002
    assert stats["mesh_max_support_distance_m"] < 0.01


def test_crop_keeps_the_body_and_drops_a_far_blob(sphere: VoxelField) -> None:
    points, normals = surface_points(sphere)
    blob = _sphere_field(
        np.array([0.6, 0.6, 1.5]), 0.05, 0.01, np.array([0.5, 0.5, 1.4]), (20, 20, 20)
    )
    blob_points, blob_normals = surface_points(blob)
    all_points = np.concatenate([points, blob_points])
    v, f = poisson_mesh(
        all_points, np.concatenate([normals, blob_normals]), UnitBox.from_volume(VolumeBox())
    )
    kept_v, kept_f, stats = crop_to_support(v, f, all_points)
    assert stats["mesh_components"] >= 2
    assert stats["mesh_dropped_area_m2"] == pytest.approx(4 * np.pi * 0.05**2, rel=0.25)
    assert np.linalg.norm(kept_v - [0.6, 0.6, 1.5], axis=1).min() > 0.3


def test_unit_box_round_trip() -> None:
    box = UnitBox.from_volume(VolumeBox((-1.0, -1.0, 0.0), (1.0, 1.0, 2.3)))
    assert box.center == (0.0, 0.0, 1.15) and box.scale == pytest.approx(2.3)
    points = np.random.default_rng(0).uniform(-1, 2, (100, 3))
    unit = box.to_unit(points)
    assert np.abs(unit).max() <= (3 + 1.15) / 2.3
    assert np.allclose(box.to_world(unit), points)


def _tetrahedron(offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) + offset
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return v, f


def test_pinch_along_an_edge_is_split_into_two_closed_sheets() -> None:
    # two closed tetrahedra sharing the edge (0, 1): that edge has four faces
    va, fa = _tetrahedron(np.zeros(3))
    vb = np.array([[0, 0, 0], [1, 0, 0], [0, -1, 0], [0, 0, -1]], float)
    fb = fa + 4  # the same tetrahedron turned 180 degrees about x
    vertices = np.concatenate([va, vb])
    faces = np.concatenate([fa, fb])
    faces = np.where(faces == 4, 0, np.where(faces == 5, 1, faces))  # weld the shared edge
    assert mesh_volume(vertices, faces) > 0
    assert not is_watertight(faces)
    fixed_v, fixed_f = make_manifold(vertices, faces)
    assert is_watertight(fixed_f)
    assert len(np.unique(fixed_f)) == len(np.unique(faces)) + 2
    assert mesh_volume(fixed_v, fixed_f) == pytest.approx(mesh_volume(vertices, faces))


def test_open_and_doubled_surfaces_are_detected() -> None:
    v, f = _tetrahedron(np.zeros(3))
    assert is_watertight(f)
    assert not is_watertight(f[:-1])
    doubled = np.concatenate([f, f[:1, ::-1]])
    assert not is_watertight(doubled)
    assert len(drop_double_faces(doubled)) == len(f) - 1


def test_too_few_points_is_a_meshing_error() -> None:
    with pytest.raises(ReconstructionError, match="meshing_failed"):
        poisson_mesh(np.zeros((10, 3)), np.ones((10, 3)), UnitBox((0, 0, 0), 1.0), MeshParams())
