"""Start-up errors are one line naming the path and the fix, exit status 2, no traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from stc_service.api.app import serve
from stc_service.settings import Settings
from tests.test_api_helpers import free_port, write_small_rig

pytestmark = pytest.mark.security


def test_start_up_errors_are_one_clear_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rig = write_small_rig(tmp_path)
    file_dir = tmp_path / "data-is-a-file"
    file_dir.write_text("not a folder")
    tmp_is_file = tmp_path / "tmp-is-a-file"
    tmp_is_file.mkdir()
    (tmp_is_file / "tmp").write_text("not a folder")
    corrupt = tmp_path / "corrupt-db"
    corrupt.mkdir()
    (corrupt / "stc.sqlite3").write_bytes(b"this is not an SQLite database" * 100)
    bad_rig = tmp_path / "bad-rig.yaml"
    bad_rig.write_text("cameras: [1, 2\n")
    cases = {
        "data dir is a file": (file_dir, rig, [str(file_dir), "STC_DATA_DIR"]),
        "tmp is a file": (tmp_is_file, rig, [str(tmp_is_file / "tmp"), "STC_DATA_DIR"]),
        "corrupt database": (corrupt, rig, [str(corrupt / "stc.sqlite3"), "move the file"]),
        "bad rig yaml": (tmp_path / "ok-data", bad_rig, [str(bad_rig), "STC_RIG"]),
    }
    for name, (data_dir, rig_path, needed) in cases.items():
        settings = Settings(data_dir=data_dir, rig=rig_path, render_scale=1.0, port=free_port())
        with pytest.raises(SystemExit) as exited:
            serve(settings)  # what `stc serve` runs (the CLI test is in test_security_http)
        assert exited.value.code == 2, name
        stderr = capsys.readouterr().err
        lines = stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("stc serve: error: "), (name, stderr)
        for word in needed:
            assert word in lines[0], (name, word, lines[0])
