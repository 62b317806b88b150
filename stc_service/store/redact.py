"""Messages without the server's absolute paths.

What a sequence's messages and frame errors say reaches clients; the data directory's
location on the server is none of their business. A path inside a sequence is shown
relative to the sequence (``capture/frames/000003``), an upload's temporary folder is
dropped, and any other path under the data directory starts with ``<data dir>/``.
"""

from __future__ import annotations

import re
from pathlib import Path


class PathRedactor:
    """Takes ``data_dir`` out of messages (see the module docstring)."""

    def __init__(self, data_dir: Path) -> None:
        root = re.escape(str(Path(data_dir).resolve()))
        self._patterns = (
            (re.compile(root + r"/sequences/[^/\s'\"]+/?"), ""),
            (re.compile(root + r"/tmp/[^/\s'\"]+/(unpacked/)?"), ""),
            (re.compile(root + r"/?"), "<data dir>/"),
        )

    def __call__(self, text: str) -> str:
        for pattern, replacement in self._patterns:
            text = pattern.sub(replacement, text)
        return text
