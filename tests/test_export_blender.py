"""Blender imports our BVH and glTF files and poses them where the joints are.

Blender's Python module (``bpy`` on PyPI, 5.0.1 for Python 3.11) installs here but requires
numpy < 2, which the project's numpy 2 rules out in the same environment; so it runs in a
separate folder: ``pip install --target DIR bpy "numpy<2"``, then ``STC_BPY_PATH=DIR``. The
test starts Blender's importers there in a subprocess (tests/blender/import_take.py) and
compares every bone head, every frame, with the joints exported. Without ``STC_BPY_PATH`` it
is skipped (the same files are checked with the ``bvh`` and ``pygltflib`` readers in
test_export_naming.py).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stc_service.export.formats import export_files
from stc_service.export.naming import bone_names
from stc_service.export.options import ExportOptions
from tests.test_export_helpers import FPS, synthetic_take

BPY_PATH = os.environ.get("STC_BPY_PATH")
SCRIPT = Path(__file__).parent / "blender" / "import_take.py"
BLENDER_TO_WORLD = np.diag([-1.0, -1.0, 1.0])
"""Blender's axes after import (Z up, the subject facing -Y) -> ours (z up, facing +y)."""

pytestmark = pytest.mark.skipif(
    not BPY_PATH, reason="STC_BPY_PATH (a folder with bpy and numpy<2) is not set"
)


@pytest.mark.parametrize(("fmt", "suffix", "scale"), [("bvh", ".bvh", 0.01), ("gltf", ".glb", 1)])
def test_blender_imports_the_take_without_flipped_limbs(
    fmt: str, suffix: str, scale: float, tmp_path: Path
) -> None:
    take = synthetic_take("jumping_jacks", 24, np.random.default_rng(61))
    options = ExportOptions(naming="mixamo", rest_pose="a")
    path = tmp_path / f"take{suffix}"
    path.write_bytes(export_files(take, fmt, options).parts[0].data)
    names = list(bone_names("mixamo").joints)
    out = tmp_path / "posed.json"
    args = [str(path), json.dumps(names), str(take.n_frames), str(int(FPS)), str(out)]
    done = subprocess.run(
        [sys.executable, str(SCRIPT), *args],
        env={"PYTHONPATH": str(BPY_PATH), "PATH": os.environ.get("PATH", "")},
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(out.read_text())
    assert set(names) <= set(result["bones"])
    posed = np.array(result["frames"]) * scale @ BLENDER_TO_WORLD
    error = np.linalg.norm(posed - take.joints, axis=2)
    print(f"Blender {fmt} import: max {error.max() * 1e6:.2f} um over {error.size} joints")
    assert error.max() < 1e-4
