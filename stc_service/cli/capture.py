"""``stc capture``: record a take on a rig into a capture directory."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from stc_service.cli.common import UserError, default_rig_path, out


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "capture",
        help="record an action into a capture directory",
        description="Record a take on a rig into a recorded capture directory "
        "(docs/architecture.md). On the simulated rig the action picks the motion; "
        "on a real rig it is a label.",
    )
    p.add_argument("--rig", type=Path, default=None, help="rig YAML (default: STC_RIG or sim-50)")
    p.add_argument("--action", default="arm-stretch", help="action (sim: arm-stretch|walk|squat)")
    length = p.add_mutually_exclusive_group()
    length.add_argument("--seconds", type=float, default=None, help="length of the take (s)")
    length.add_argument("--frames", type=int, default=None, help="length of the take (frames)")
    p.add_argument("--fps", type=float, default=None, help="trigger rate (default: the rig's)")
    p.add_argument("-o", "--out", type=Path, required=True, help="capture directory to write")
    p.add_argument("--notes", default="", help="free text kept in capture.json")
    p.add_argument("--scale", type=float, default=0.25, help="render scale of sim cameras")
    p.add_argument("--bvh", type=Path, default=None, help="sim: take the motion from a BVH file")
    p.add_argument("--start", type=float, default=0.0, help="sim: start time in the BVH (s)")
    p.add_argument("--body-shape", default="default", help="sim: body shape preset")
    p.add_argument("--seed", type=int, default=0, help="sim: seed of noise and faults")
    p.add_argument("--studio", default="default", help="sim: studio preset or seed")
    p.add_argument("--appearance", default="default", help="sim: clothing preset or seed")
    p.add_argument("--drop-rate", type=float, default=0.0, help="sim: fraction of lost frames")
    p.add_argument(
        "--disconnect",
        action="append",
        default=[],
        metavar="CAM@FRAME",
        help="sim: camera CAM disconnects at FRAME (repeatable)",
    )
    p.add_argument("--format", choices=("png", "npy"), default="png", help="image files")
    p.add_argument("--overwrite", action="store_true", help="replace an existing capture")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_capture)


def _parse_disconnects(items: Sequence[str]) -> dict[str, int]:
    out = {}
    for item in items:
        cam, sep, frame = item.partition("@")
        if not sep or not frame.isdigit():
            raise UserError(f"--disconnect {item!r}: expected CAM@FRAME, e.g. cam07@10")
        out[cam] = int(frame)
    return out


def _cmd_capture(args: argparse.Namespace) -> int:
    from drivers.config import RigConfigError, load_rig
    from drivers.registry import RigOptions
    from drivers.rig import Rig
    from drivers.sim.faults import FaultConfig
    from drivers.sim.scene import SimOptions
    from stc_service.capture.plan import UnknownActionError, check_action, frames_for
    from stc_service.capture.session import CaptureProgress, run_capture
    from stc_service.capture.writer import CaptureExistsError, CaptureWriter

    rig_path = args.rig or default_rig_path()
    try:
        rig_config = load_rig(rig_path, render_scale=args.scale)
    except RigConfigError as exc:
        raise UserError(str(exc)) from None
    fps = args.fps or rig_config.trigger.fps
    if fps <= 0:
        raise UserError("--fps must be > 0")
    try:
        n_frames = frames_for(fps, seconds=args.seconds, frames=args.frames)
    except ValueError:
        raise UserError("the take must have at least one frame (--seconds or --frames)") from None
    if args.bvh is not None and not args.bvh.is_file():
        raise UserError(f"--bvh {args.bvh}: no such file")
    rig_config = rig_config.model_copy(
        update={"trigger": rig_config.trigger.model_copy(update={"fps": fps})}
    )
    try:
        faults = FaultConfig(
            drop_rate=args.drop_rate, disconnect_at=_parse_disconnects(args.disconnect)
        )
        sim = SimOptions(
            action=args.action,
            bvh=args.bvh,
            bvh_start_s=args.start,
            body_shape=args.body_shape,
            seed=args.seed,
            faults=faults,
            studio=args.studio,
            appearance=args.appearance,
        )
    except ValueError as exc:
        raise UserError(f"bad simulation option: {exc}") from None
    simulated = sim.bvh is None and any(c.backend == "sim" for c in rig_config.cameras)
    try:
        check_action(sim.action, simulated=simulated)
    except UnknownActionError as exc:
        raise UserError(str(exc)) from None
    try:
        writer = CaptureWriter(
            args.out,
            rig_config,
            fps=fps,
            frames_planned=n_frames,
            action=args.action if args.bvh is None else f"bvh:{args.bvh.name}@{args.start}",
            notes=args.notes,
            source=",".join(sorted({c.backend for c in rig_config.cameras})),
            image_format=args.format,
            overwrite=args.overwrite,
        )
    except CaptureExistsError as exc:
        raise UserError(str(exc)) from None

    from tqdm import tqdm

    options = RigOptions(backend_options={"sim": sim})
    with (
        Rig.from_config(rig_config, options) as rig,
        tqdm(total=n_frames, unit="set", desc="capture", disable=args.no_progress) as bar,
    ):

        def progress(p: CaptureProgress) -> None:
            bar.update(1)
            if p.last_frame_set is not None and p.last_frame_set.missing:
                bar.set_postfix(missing=len(p.last_frame_set.missing))

        summary = run_capture(rig, writer, n_frames, fps, on_progress=progress)
    out(
        f"capture {summary.status}: {summary.frames_written}/{summary.frames_planned} frame sets "
        f"({summary.complete_frame_sets} complete) from {len(rig_config.cameras)} cameras "
        f"in {summary.elapsed_s:.1f} s ({summary.frame_sets_per_s:.2f} sets/s) -> {args.out}"
    )
    if summary.missing_views:
        views = ", ".join(f"{c}: {n}" for c, n in sorted(summary.missing_views.items()))
        out(f"missing views: {views}")
    if summary.flagged_frames:
        out(f"frame sets flagged by the sync check: {list(summary.flagged_frames)}")
    return 0
