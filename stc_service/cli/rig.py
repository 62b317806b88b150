"""``stc rig list|show|convert``: devices and calibrations."""

from __future__ import annotations

import argparse
from pathlib import Path

from stc_service.cli.common import UserError, out, print_calibration_summary


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("rig", help="cameras and trigger devices")
    rig_sub = p.add_subparsers(dest="rig_command", required=True, metavar="RIG_COMMAND")
    ls = rig_sub.add_parser("list", help="enumerate the devices each backend sees")
    ls.add_argument(
        "--backend", action="append", default=None, help="only these backends (repeatable)"
    )
    ls.add_argument("--cti", type=Path, action="append", default=[], help="GenTL producer")
    ls.add_argument("--emulated", type=int, default=0, help="also list N emulated Basler cameras")
    ls.set_defaults(func=_cmd_rig_list)
    show = rig_sub.add_parser("show", help="summarise a calibration and draw the camera layout")
    show.add_argument("rig", type=Path, help="rig YAML, COLMAP folder, OpenCV file or TOML")
    show.add_argument("-o", "--out", type=Path, default=None, help="layout PNG")
    show.set_defaults(func=_cmd_rig_show)
    conv = rig_sub.add_parser("convert", help="convert a calibration between formats")
    conv.add_argument("source", type=Path, help="calibration to read (same kinds as rig show)")
    conv.add_argument("target", type=Path, help="folder = COLMAP, .toml, .yaml/.json, .rig.yaml")
    conv.add_argument("--template", type=Path, default=None, help="rig YAML for device fields")
    conv.add_argument("--overwrite", action="store_true", help="replace an existing target")
    conv.set_defaults(func=_cmd_rig_convert)


def _cmd_rig_show(args: argparse.Namespace) -> int:
    from stc_service.calibration.commands import rig_show_command

    if not args.rig.exists():
        raise UserError(f"{args.rig}: the file does not exist")
    return print_calibration_summary(lambda: rig_show_command(args.rig, args.out))


def _cmd_rig_convert(args: argparse.Namespace) -> int:
    from stc_service.calibration.commands import convert_command

    if not args.source.exists():
        raise UserError(f"{args.source}: the file does not exist")
    return print_calibration_summary(
        lambda: convert_command(args.source, args.target, args.template, args.overwrite)
    )


def _cmd_rig_list(args: argparse.Namespace) -> int:
    from drivers.discovery import BACKEND_NAMES, DiscoveryOptions, scan_backends

    backends = args.backend or list(BACKEND_NAMES)
    unknown = sorted(set(backends) - set(BACKEND_NAMES))
    if unknown:
        raise UserError(f"unknown backend {unknown[0]!r}; choose from {', '.join(BACKEND_NAMES)}")
    options = DiscoveryOptions(gentl_cti=tuple(args.cti), pylon_emulated_cameras=args.emulated)
    for scan in scan_backends(backends, options):
        if scan.error:
            out(f"{scan.backend}: unavailable: {scan.error}")
            continue
        out(f"{scan.backend}: {len(scan.devices)} device(s)")
        for d in scan.devices:
            note = "" if d.accessible else "  (visible but not accessible)"
            out(f"  {d.serial:<20} {d.model:<28} {d.transport:<10} {d.name}{note}")
    return 0
