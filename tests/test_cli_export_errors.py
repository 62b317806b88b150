"""The CLI around exports and skeleton files: format from the suffix, case-insensitive
``--format``, TRC headers, file modes from the umask, and one-line errors for bad input."""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from stc_service.cli import build_parser, main
from stc_service.export.skeleton_json import write_skeleton
from tests.test_export_helpers import synthetic_take

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def skeleton(tmp_path: Path) -> Path:
    path = tmp_path / "take.json"
    write_skeleton(path, synthetic_take("walk_arm_raise", 12, np.random.default_rng(81)))
    return path


@pytest.fixture
def umask() -> Iterator[None]:
    previous = os.umask(0o022)
    try:
        yield
    finally:
        os.umask(previous)


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_the_format_comes_from_the_suffix_and_a_mismatch_is_refused(
    skeleton: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    wrong = tmp_path / "x.bvh"
    assert main(["export", str(skeleton), "-o", str(wrong), "--format", "trc"]) == 2
    assert "'.bvh'" in _one_line_error(capsys) and not wrong.exists()
    assert main(["export", str(skeleton), "-o", str(tmp_path / "y.bvh")]) == 0
    assert (tmp_path / "y.bvh").read_bytes().startswith(b"HIERARCHY")
    assert main(["export", str(skeleton), "-o", str(tmp_path / "z.bvh"), "--format", "BVH"]) == 0
    assert main(["export", str(skeleton), "-o", str(tmp_path / "w.xyz")]) == 2
    assert "--format" in _one_line_error(capsys)


def test_the_trc_header_names_the_file_written(skeleton: Path, tmp_path: Path) -> None:
    out = tmp_path / "walk_take_03.trc"
    assert main(["export", str(skeleton), "-o", str(out)]) == 0
    first = out.read_text().splitlines()[0].split("\t")
    assert first == ["PathFileType", "4", "(X/Y/Z)", "walk_take_03.trc"]


@pytest.mark.usefixtures("umask")
def test_exported_files_get_the_umask_mode(skeleton: Path, tmp_path: Path) -> None:
    for suffix in (".bvh", ".json", ".c3d"):
        out = tmp_path / f"m{suffix}"
        assert main(["export", str(skeleton), "-o", str(out)]) == 0
        assert out.stat().st_mode & 0o777 == 0o644
    os.umask(0o077)
    private = tmp_path / "private.csv"
    assert main(["export", str(skeleton), "-o", str(private)]) == 0
    assert private.stat().st_mode & 0o777 == 0o600


def test_a_png_or_a_folder_where_json_is_expected_is_one_line(
    skeleton: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    png = tmp_path / "plot.png"
    png.write_bytes(PNG_MAGIC + bytes(64))
    for argv in (
        ["export", str(png), "-o", str(tmp_path / "a.bvh")],
        ["plot", str(png), "-o", str(tmp_path / "b.png")],
        ["eval", str(png), str(skeleton)],
    ):
        assert main(argv) == 2
        assert "is a PNG image, not a skeleton JSON" in _one_line_error(capsys)
    assert main(["eval", str(tmp_path), str(skeleton)]) == 2
    assert "is a folder" in _one_line_error(capsys)


def test_unwritable_or_folder_outputs_are_one_line(
    skeleton: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a_file = tmp_path / "not_a_folder"
    a_file.write_text("x")
    cases = [
        (["export", str(skeleton), "-o", str(tmp_path), "--format", "bvh"], "is a folder"),
        (["export", str(skeleton), "-o", str(a_file / "x.bvh")], "is a file, not a folder"),
        (["plot", str(skeleton), "-o", str(tmp_path)], "is a folder"),
        (["eval", str(skeleton), str(skeleton), "--json-out", str(a_file / "e.json")], "a file"),
    ]
    for argv, reason in cases:
        assert main(argv) == 2
        assert reason in _one_line_error(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["not_a_folder", "take.json"]


def test_rig_show_of_a_missing_file_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["rig", "show", str(tmp_path / "nope.yaml")]) == 2
    assert "nope.yaml: the file does not exist" in _one_line_error(capsys)


def test_eval_prints_a_table_or_with_json_only_json(
    skeleton: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["eval", str(skeleton), str(skeleton)]) == 0
    table = capsys.readouterr().out
    assert "MPJPE" in table and "{" not in table
    assert main(["eval", str(skeleton), str(skeleton), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["mpjpe"] == pytest.approx(0.0, abs=1e-9)


def test_every_option_of_every_command_has_help() -> None:
    missing = []

    def walk(parser: argparse.ArgumentParser, path: str) -> None:
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    walk(sub, f"{path} {name}")
            elif not isinstance(action, argparse._HelpAction) and not action.help:
                missing.append(f"{path} {'/'.join(action.option_strings) or action.dest}")

    walk(build_parser(), "stc")
    assert missing == []
