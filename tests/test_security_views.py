"""One corrupt view out of 50 does not lose the frame: it is dropped like a missing view and
recorded, unless the operator asks for strict checking."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from stc_service.jobs.params import PipelineParams
from stc_service.jobs.tasks import frame_task
from stc_service.reconstruction.pipeline import ReconstructionParams
from tests.test_jobs_helpers import record_capture, small_rig

pytestmark = pytest.mark.security


def test_one_corrupt_view_of_fifty_is_dropped_and_recorded(tmp_path: Path) -> None:
    capture = tmp_path / "take"
    record_capture(capture, 1, small_rig(n_cameras=50, scale=0.125))
    image = capture / "frames" / "000000" / "cam07.png"
    image.write_bytes(image.read_bytes()[:300])  # a transfer cut short
    params = PipelineParams(reconstruction=ReconstructionParams(refine=None))
    outcome = frame_task(str(capture), 0, str(tmp_path / "out"), params)
    assert outcome.ok, outcome.error
    assert any(p.startswith("view cam07 dropped") for p in outcome.problems), outcome.problems
    assert np.isfinite(outcome.joints_array()).all()
    strict = replace(params, reconstruction=replace(params.reconstruction, on_bad_view="fail"))
    failed = frame_task(str(capture), 0, str(tmp_path / "strict"), strict)
    assert not failed.ok and "cam07" in failed.error


def test_strict_views_is_an_operator_setting(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`stc reconstruct --strict-views` and STC_STRICT_VIEWS fail a frame with a cut image;
    without them the frame is reconstructed from the other views."""
    from stc_service.cli import main
    from stc_service.jobs.processor import create_processor
    from stc_service.settings import Settings

    capture = tmp_path / "take"
    record_capture(capture, 1, small_rig(n_cameras=8, scale=0.125))
    image = capture / "frames" / "000000" / "cam12.png"
    image.write_bytes(image.read_bytes()[:300])
    common = ["reconstruct", str(capture), "--workers", "1", "--no-progress", "-o"]
    assert main([*common, str(tmp_path / "lenient")]) == 0
    assert (tmp_path / "lenient" / "000000.ply").is_file()
    capsys.readouterr()
    assert main([*common, str(tmp_path / "strict"), "--strict-views"]) == 1
    printed = capsys.readouterr().out
    assert "cam12" in printed and "failed: no frame was reconstructed (1 at read" in printed
    assert not (tmp_path / "strict" / "000000.ply").exists()
    for strict, policy in ((False, "drop"), (True, "fail")):
        processor = create_processor(Settings(data_dir=tmp_path / "d", strict_views=strict))
        assert processor.params.reconstruction is not None
        assert processor.params.reconstruction.on_bad_view == policy
