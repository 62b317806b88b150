"""STC_LOG_LEVEL and STC_LOG_FORMAT=json, applied in a separate Python process (so the test
runner's own logging stays as it is), its stderr parsed line by line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from pydantic import ValidationError

from stc_service.logging_setup import LogSettings

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = """
import logging, logging.config
from stc_service.logging_setup import logging_config
logging.config.dictConfig(logging_config())
log = logging.getLogger("stc_service.api.test")
log.info("an info line")
log.warning("camera %s dropped %d frames", "cam07", 3)
try:
    1 / 0
except ZeroDivisionError:
    log.exception("processing failed")
logging.getLogger("uvicorn.error").error("uvicorn says")
"""


def _run(env: dict[str, str], tmp_path: Path) -> list[str]:
    clean = {k: v for k, v in os.environ.items() if not k.startswith("STC_LOG_")}
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        env={**clean, "PYTHONPATH": str(ROOT), **env},
        cwd=tmp_path,  # no .env from the checkout
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return done.stderr.splitlines()


def test_json_logs_at_the_chosen_level(tmp_path: Path) -> None:
    lines = _run({"STC_LOG_LEVEL": "warning", "STC_LOG_FORMAT": "json"}, tmp_path)
    records = [json.loads(line) for line in lines if line.startswith("{")]
    assert len(records) == 3 and len(lines) == 3  # no info line, one line per record
    warning, failure, uvicorn = records
    assert warning["level"] == "warning" and warning["logger"] == "stc_service.api.test"
    assert warning["message"] == "camera cam07 dropped 3 frames"
    assert warning["time"].endswith("+00:00")
    assert "ZeroDivisionError" in failure["exception"] and failure["level"] == "error"
    assert uvicorn["logger"] == "uvicorn.error"


def test_text_logs_by_default_and_a_bad_level_is_refused(tmp_path: Path) -> None:
    lines = _run({}, tmp_path)
    assert any(line.endswith("INFO stc_service.api.test: an info line") for line in lines)
    with pytest.raises(ValidationError, match="log_level"):
        LogSettings(log_level="loud")  # type: ignore[arg-type]
