"""The `stc` command as a package: the same commands, and `stc --version`."""

from __future__ import annotations

import argparse
from importlib import metadata

import pytest

from stc_service.cli import build_parser, main

COMMANDS = [
    "capture",
    "calibrate",
    "reconstruct",
    "process",
    "skeleton",
    "plot",
    "overlay",
    "eval",
    "export",
    "rig",
    "serve",
    "demo",
]


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"stc {metadata.version('stc-capture')}"


def test_every_command_is_registered_once() -> None:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert list(sub.choices) == COMMANDS
