"""The README's main job (``stc demo``) end to end on a small simulated rig."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from drivers.config import dump_rig
from stc_service.cli import main
from stc_service.export.skeleton_json import read_skeleton
from tests.rigs import small_sim_rig
from tests.test_api_helpers import free_port


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_demo_records_processes_and_reports(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rig = tmp_path / "rig.yaml"
    dump_rig(small_sim_rig(n_cameras=12, scale=0.5), rig)  # the service renders it at 0.25
    out = tmp_path / "demo"
    argv = [
        "demo",
        "--rig",
        str(rig),
        "--port",
        str(free_port()),
        "--seconds",
        "0.2",
        "--fps",
        "15",
        "--workers",
        "1",
        "--reconstruction",
        "fast",  # as scripts/demo.sh runs it
        "-o",
        str(out),
        "--exit",
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "done, 3 frames" in printed and "status page: http://127.0.0.1:" in printed
    assert re.search(r"s of it after the take ended", printed)
    skeleton = read_skeleton(out / "skeleton.json")
    assert skeleton.stage == "final" and skeleton.n_frames == 3
    assert np.isfinite(skeleton.joints).all()
    assert (out / "skeleton.png").stat().st_size > 10_000
    match = re.search(r"MPJPE ([0-9.]+) cm", printed)
    assert match is not None and float(match.group(1)) < 15.0
