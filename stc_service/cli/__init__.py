"""The ``stc`` command: one module per command group, each calling one function of the
package; a failure the user can fix prints one line on stderr and exits with status 2.

capture: ``stc capture`` · pipeline: ``reconstruct``, ``process``, ``skeleton`` ·
skeleton_files: ``plot``, ``overlay``, ``eval``, ``export`` · calibrate: ``calibrate`` ·
rig: ``rig list|show|convert`` · service: ``serve``, ``demo``
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from importlib import metadata

from stc_service.cli import calibrate, capture, pipeline, rig, service, skeleton_files
from stc_service.cli.common import REPO_ROOT, UserError, default_rig_path

__all__ = ["REPO_ROOT", "UserError", "build_parser", "default_rig_path", "main"]

COMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    capture.register,
    calibrate.register,
    pipeline.register,
    skeleton_files.register_plot,
    skeleton_files.register_overlay,
    skeleton_files.register_eval,
    skeleton_files.register_export,
    rig.register,
    service.register,
)


def version() -> str:
    """The installed package's version (this checkout's when it is not installed)."""
    try:
        return metadata.version("stc-capture")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stc", description="STC Capture: markerless 20-joint skeletons from a camera rig"
    )
    parser.add_argument("--version", action="version", version=f"stc {version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except UserError as exc:
        sys.stderr.write(f"stc {args.command}: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write(f"stc {args.command}: interrupted\n")
        return 130
    except BrokenPipeError:  # the reader (e.g. `| head`) went away
        return 0
    except OSError as exc:  # an unwritable output, a full disk: the file and the reason
        from stc_service.cli_errors import describe_os_error

        sys.stderr.write(f"stc {args.command}: error: {describe_os_error(exc)}\n")
        return 2
