"""Reading an imported mesh sequence: a folder of ``.ply`` / ``.obj`` files, one per frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stc_service.export.ply import VISUAL_HULL_COMMENT
from stc_service.jobs.errors import JobInputError
from stc_service.jobs.params import UNIT_TO_METRES, MeshReading

MESH_SUFFIXES = (".ply", ".obj")

# (x, y, z) of a y-up file -> world (x, -z, y): a rotation about +x, so handedness is kept.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


class MeshReadError(JobInputError):
    """A mesh file that cannot be read as a triangle mesh; the message says which and why."""


def list_mesh_files(mesh_dir: Path) -> list[Path]:
    """The ``.ply`` / ``.obj`` files of ``mesh_dir`` in name order (hidden files skipped).

    Raises :class:`MeshReadError` when the folder does not exist or holds no mesh.
    """
    mesh_dir = Path(mesh_dir)
    if not mesh_dir.is_dir():
        raise MeshReadError(f"{mesh_dir}: no such folder (expected a folder of .ply/.obj meshes)")
    files = sorted(
        p
        for p in mesh_dir.iterdir()
        if p.is_file() and p.suffix.lower() in MESH_SUFFIXES and not p.name.startswith(".")
    )
    if not files:
        raise MeshReadError(f"{mesh_dir}: no .ply or .obj files")
    return files


def is_visual_hull(path: Path) -> bool:
    """The mesh file is one this product reconstructed (its PLY header says so:
    ``VISUAL_HULL_COMMENT``), not a body's own surface."""
    try:
        with Path(path).open("rb") as file:
            head = file.read(1024)
    except OSError:
        return False
    header = head.split(b"end_header", 1)[0]
    return f"comment {VISUAL_HULL_COMMENT}\n".encode() in header


def to_world(vertices: np.ndarray, reading: MeshReading) -> np.ndarray:
    """vertices : (V, 3) float in the file's frame -> (V, 3) float, world metres, +z up."""
    out = np.asarray(vertices, dtype=np.float64) * UNIT_TO_METRES[reading.units]
    if reading.up == "y":
        out = out @ Y_UP_TO_Z_UP.T
    return out


def read_mesh(path: Path, reading: MeshReading) -> tuple[np.ndarray, np.ndarray]:
    """One mesh file -> (vertices (V, 3) float world metres, faces (F, 3) int64)."""
    import open3d as o3d

    path = Path(path)
    if not path.is_file():
        raise MeshReadError(f"{path}: no such file")
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        mesh = o3d.io.read_triangle_mesh(path)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.triangles, dtype=np.int64)
    if vertices.size == 0 or faces.size == 0:
        raise MeshReadError(
            f"{path.name}: no triangles could be read (is it a triangle mesh in PLY or OBJ?)"
        )
    return to_world(vertices, reading), faces
