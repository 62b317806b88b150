"""Binary PLY triangle meshes (world metres)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stc_service.fileio import atomic_write_bytes

VISUAL_HULL_COMMENT = "generator stc-capture visual hull"
"""The header comment of the meshes this product reconstructs: a visual hull thickens every
limb, and the skeleton core treats such a mesh as one (``jobs.meshes.is_visual_hull``)."""


def ply_bytes(vertices: np.ndarray, faces: np.ndarray, comment: str = "") -> bytes:
    """vertices : (V, 3) float, faces : (F, 3) int -> binary little-endian PLY, with a
    header ``comment`` line where given."""
    vertices = np.ascontiguousarray(vertices, dtype="<f4")
    faces = np.asarray(faces, dtype="<i4")
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        + (f"comment {comment}\n" if comment else "")
        + f"element vertex {len(vertices)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    face_rec = np.empty(len(faces), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    face_rec["n"] = 3
    face_rec["idx"] = faces
    return header + vertices.tobytes() + face_rec.tobytes()


def write_ply(path: Path, vertices: np.ndarray, faces: np.ndarray, comment: str = "") -> None:
    atomic_write_bytes(Path(path), ply_bytes(vertices, faces, comment))
