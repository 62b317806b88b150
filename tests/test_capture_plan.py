"""The take's frame count: one rule for `stc capture` and `POST /capture`."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from stc_service.api.schemas import CaptureSeconds
from stc_service.capture.plan import DEFAULT_SECONDS, frames_for
from tests.test_api_helpers import AUTH, make_app


@pytest.mark.parametrize(
    ("seconds", "fps", "frames"),
    [(1.01, 30.0, 31), (1.0, 30.0, 30), (0.1, 30.0, 3), (0.01, 15.0, 1), (2.5, 15.0, 38)],
)
def test_seconds_are_covered_by_whole_frame_sets(seconds: float, fps: float, frames: int) -> None:
    assert frames_for(fps, seconds=seconds) == frames
    # the API's request model asks the same function
    assert CaptureSeconds(seconds=seconds).n_frames(fps) == frames


def test_frames_win_and_the_default_and_the_errors() -> None:
    assert frames_for(30.0, frames=7) == 7
    assert frames_for(15.0) == round(DEFAULT_SECONDS * 15)
    with pytest.raises(ValueError, match="fps"):
        frames_for(0.0, seconds=1.0)
    with pytest.raises(ValueError, match="at least one frame"):
        frames_for(30.0, frames=0)
    with pytest.raises(ValueError, match="at least one frame"):
        frames_for(30.0, seconds=0.0)
    assert frames_for(2.4e-86, seconds=1680.9) == 1  # a positive length is one set at least


def test_the_cli_and_the_api_plan_the_same_take(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from drivers.config import dump_rig
    from stc_service.cli import main
    from tests.rigs import small_sim_rig

    rig_path = tmp_path / "rig.yaml"
    dump_rig(small_sim_rig(2, 0.0625, fps=30.0), rig_path)
    out = tmp_path / "cli"
    args = ["capture", "--rig", str(rig_path), "--seconds", "0.1", "--scale", "1", "-o", str(out)]
    assert main([*args, "--no-progress"]) == 0
    assert "capture complete: 3/3 frame sets" in capsys.readouterr().out
    app = make_app(tmp_path / "api", rig=rig_path)
    with TestClient(app) as client:
        response = client.post("/capture", json={"seconds": 0.1}, headers=AUTH)
        assert response.status_code == 202, response.text
        sid = response.json()["sequence_id"]
        planned = client.get(f"/sequences/{sid}").json()
    assert planned["frames_planned"] == 3
