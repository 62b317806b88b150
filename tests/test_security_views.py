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
