"""``stc serve`` and ``stc demo``: the REST API and the end-to-end demonstration."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from stc_service.cli.common import UserError, given, out, read_skeleton_arg

if TYPE_CHECKING:
    from stc_service.settings import Settings


def register(sub: argparse._SubParsersAction) -> None:
    for name, helptext in (
        ("serve", "run the REST API and the status page"),
        ("demo", "the main job: serve, record an action through POST /capture, fetch the skeleton"),
    ):
        p = sub.add_parser(name, help=helptext)
        p.add_argument("--rig", type=Path, default=None, help="rig YAML (default: STC_RIG, sim-50)")
        p.add_argument("--host", default=None, help="listen address (default 127.0.0.1)")
        p.add_argument("--port", type=int, default=None, help="port (default 8000)")
        p.add_argument("--data-dir", type=Path, default=None, help="store root (STC_DATA_DIR)")
        p.add_argument("--workers", type=int, default=None, help="embedded Dask workers")
        p.add_argument(
            "--scale", type=float, default=None, help="render scale of a simulated rig (0.25)"
        )
        p.add_argument(
            "--reconstruction",
            choices=("reference", "fast"),
            default=None,
            help="per-frame path (STC_RECONSTRUCTION; default reference)",
        )
        p.set_defaults(func=_cmd_serve if name == "serve" else _cmd_demo)
    p.add_argument("--action", default="arm-stretch", help="sim action: arm-stretch|walk|squat")
    p.add_argument("--seconds", type=float, default=2.0, help="length of the take (s)")
    p.add_argument("--fps", type=float, default=15.0, help="trigger rate of the take")
    p.add_argument("-o", "--out", type=Path, default=Path("out/demo"), help="results folder")
    p.add_argument("--exit", action="store_true", help="stop the service when done")


def _service_settings(args: argparse.Namespace, **extra: object) -> Settings:
    from pydantic import ValidationError

    from stc_service.settings import Settings

    from_args = {
        "rig": args.rig,
        "host": args.host,
        "port": args.port,
        "data_dir": args.data_dir,
        "workers": args.workers,
        "render_scale": args.scale,
        "reconstruction": args.reconstruction,
    }
    overrides = given(**{**from_args, **extra})  # what the command sets wins
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        raise UserError(
            f"bad setting: {exc.errors()[0]['loc']}: {exc.errors()[0]['msg']}"
        ) from None
    if not Path(settings.rig).is_file():
        raise UserError(f"rig config {settings.rig} does not exist")
    return settings


def _cmd_serve(args: argparse.Namespace) -> int:
    from stc_service.api.app import serve

    serve(_service_settings(args))
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    import secrets

    from tqdm import tqdm

    from stc_service.demo import DemoError, DemoRequest, ServiceThread, run_demo

    data_dir = args.data_dir or args.out / "data"
    settings = _service_settings(args, data_dir=data_dir)
    if settings.api_token is None:
        settings = _service_settings(args, data_dir=data_dir, api_token=secrets.token_urlsafe(16))
    token = settings.api_token.get_secret_value() if settings.api_token else None
    service = ServiceThread(settings)
    out(f"starting the service on {service.url} (rig {settings.rig}, data in {data_dir})")
    bars: dict[str, tqdm] = {}

    def progress(stage: str, done: int, total: int) -> None:
        bar = bars.get(stage)
        if bar is not None and bar.n == done and bar.total == max(total, 1):
            return
        if bar is None:
            bar = bars[stage] = tqdm(
                total=total, desc=f"{stage:>14}", unit="frame", position=len(bars)
            )
        bar.total = max(total, 1)
        bar.n = done
        bar.refresh()

    request = DemoRequest(action=args.action, seconds=args.seconds, fps=args.fps, out_dir=args.out)
    try:
        service.start()
        try:
            result = run_demo(service.url, request, token, on_progress=progress)
        finally:
            for bar in bars.values():
                bar.close()
        out(
            f"sequence {result.sequence_id}: {result.status}, {result.frames} frames, "
            f"{result.elapsed_s:.0f} s from POST /capture to the final skeleton, "
            f"{result.after_take_s:.0f} s of it after the take ended"
        )
        out(f"  skeleton -> {result.skeleton_path}   plot -> {result.plot_path}")
        truth = args.out / "ground_truth.json"
        if truth.is_file() and result.skeleton_path is not None:
            from stc_service.skeleton.metrics import evaluate

            pred, gt = read_skeleton_arg(result.skeleton_path), read_skeleton_arg(truth)
            n = min(pred.n_frames, gt.n_frames)
            report = evaluate(pred.joints[:n], gt.joints[:n], fps=pred.fps)
            out(
                f"  against the simulator's ground truth: MPJPE {100 * report.mpjpe:.2f} cm, "
                f"PCK@5cm {100 * report.pck_5cm:.1f}%, completeness "
                f"{100 * report.completeness:.0f}%, swaps {report.swap_rate_arms:.0%}/"
                f"{report.swap_rate_legs:.0%} (arms/legs)"
            )
        out(f"status page: {service.url}/   (API token for POST/DELETE: {token})")
        if args.exit:
            return 0
        out("serving until Ctrl-C")
        while service.thread.is_alive():
            service.thread.join(timeout=1.0)
        return 0
    except DemoError as exc:
        raise UserError(str(exc)) from None
    finally:
        service.stop()
