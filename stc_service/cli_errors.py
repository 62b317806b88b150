"""Helpers that turn what goes wrong around a CLI command into one line a user can act on.

The ``stc`` command (``cli.py``) calls these; they know nothing of argparse.
"""

from __future__ import annotations

import os
from pathlib import Path


class OutputPathError(ValueError):
    """An output path the command cannot write; the message says why."""


def check_output_file(path: Path, option: str = "-o") -> None:
    """Refuse, before any work, an output file that cannot be written: an existing folder, a
    parent that is a file, or a folder without write permission (the nearest existing one)."""
    path = Path(path)
    if path.is_dir():
        raise OutputPathError(f"{option} {path}: is a folder; give a file name")
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputPathError(f"{option} {path}: {ancestor} is a file, not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputPathError(f"{option} {path}: no permission to write in {ancestor}")
    if path.exists() and not os.access(path, os.W_OK):
        # atomic writes replace the file, but a read-only file says the user meant to keep it
        raise OutputPathError(f"{option} {path}: the file is read-only")


def describe_os_error(exc: OSError) -> str:
    """'out/x.bvh: Permission denied' from an OSError (its file name where it has one)."""
    reason = exc.strerror or str(exc)
    return f"{exc.filename}: {reason}" if exc.filename else reason
