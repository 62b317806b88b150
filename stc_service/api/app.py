"""The app factory: ``create_app(settings)`` and the lifespan that owns the rig and queue.

``stc serve`` calls :func:`serve`; ``uvicorn --factory stc_service.api.app:create_app_from_env``
builds the app from the ``STC_*`` environment.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from drivers.config import load_rig
from drivers.registry import RigOptions
from stc_service.api.error_handlers import install_error_handlers
from stc_service.api.events import EventBus
from stc_service.api.guard import RequestGuard
from stc_service.api.metrics import RequestCounter
from stc_service.api.pipeline import ProcessingPipeline
from stc_service.api.routers import (
    capture,
    diagnostics,
    events,
    health,
    overlay,
    page,
    rig,
    sequences,
    session,
)
from stc_service.api.startup import StartupError, check_startup
from stc_service.api.state import ServiceState
from stc_service.api.thumbnails import ThumbnailCache
from stc_service.capture.controller import CaptureController
from stc_service.capture.preview import LivePreview
from stc_service.capture.rig_holder import RigFactory, RigHolder
from stc_service.jobs.protocol import Processor
from stc_service.reconstruction.preview import PreviewParams
from stc_service.settings import Settings, get_settings
from stc_service.store import SequenceNotFoundError, SequenceStore
from stc_service.store.files import InvalidIdentifierError

log = logging.getLogger(__name__)
STATIC_DIR = Path(__file__).resolve().parent / "static"
CAMERA_POLL_S = 0.5
RIG_SNAPSHOT_S = 2.0


def _default_processor(settings: Settings) -> Processor:
    """The Dask worker queue (imported here: an app given its processor never loads Dask)."""
    from stc_service.jobs.processor import create_processor

    return create_processor(settings)


class _CountRequests:
    """ASGI middleware counting responses by method, route template and status."""

    def __init__(self, app: ASGIApp, counter: RequestCounter) -> None:
        self.app = app
        self.counter = counter

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def counting_send(message: Message) -> None:
            if message["type"] == "http.response.start":
                route = scope.get("route")
                template = getattr(route, "path", "unmatched")
                self.counter.add(scope["method"], template, int(message["status"]))
            await send(message)

        await self.app(scope, receive, counting_send)


async def _watch_cameras(state: ServiceState) -> None:
    """Publish camera state changes at once, and a rig snapshot every few seconds."""
    # start from the states at start-up, so a change before the first poll is not missed
    previous: dict[str, str] = (
        {cam.id: cam.state for cam in state.rig.rig.status()} if state.rig.is_open else {}
    )
    loop = asyncio.get_running_loop()
    last_snapshot = 0.0
    while True:
        await asyncio.sleep(CAMERA_POLL_S)
        if not state.rig.is_open:
            continue
        cameras = state.rig.rig.status()
        for cam in cameras:
            before = previous.get(cam.id)
            if before is not None and before != cam.state:
                state.bus.publish(
                    "camera",
                    {
                        "id": cam.id,
                        "state": cam.state,
                        "previous": before,
                        "last_error": cam.last_error,
                    },
                )
            previous[cam.id] = cam.state
        now = loop.time()
        if state.bus.n_clients and now - last_snapshot >= RIG_SNAPSHOT_S:
            last_snapshot = now
            state.bus.publish(
                "rig",
                {
                    "capturing": state.captures.capturing,
                    "cameras": [
                        {
                            "id": c.id,
                            "state": c.state,
                            "fps": c.fps,
                            "frames_grabbed": c.frames_grabbed,
                            "frames_dropped": c.frames_dropped,
                        }
                        for c in cameras
                    ],
                },
            )
            state.bus.publish("queue", state.pipeline.queue_snapshot().model_dump())


def create_app(
    settings: Settings,
    *,
    rig_options: RigOptions | None = None,
    processor: Processor | None = None,
    rig_factory: RigFactory | None = None,
) -> FastAPI:
    """The service. Nothing is opened until the lifespan starts.

    rig_options : backend options (e.g. ``SimOptions`` faults) for the rig
    processor : the worker queue; default: ``stc_service.jobs`` when it provides one
    """
    counter = RequestCounter()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        check_startup(settings)
        store = SequenceStore.open(settings.database_url, settings.data_dir)
        report = store.recover_after_restart()
        if report.interrupted:
            log.warning(
                "sequences interrupted by the last shutdown: %s", ", ".join(report.interrupted)
            )
        if settings.api_token is None:
            log.warning(
                "STC_API_TOKEN is not set: POST and DELETE are open to anyone who can reach %s:%s",
                settings.host,
                settings.port,
            )
        config = load_rig(settings.rig, settings.render_scale)
        holder = (
            RigHolder(config, rig_options, rig_factory)
            if rig_factory
            else RigHolder(config, rig_options)
        )
        bus = EventBus()
        bus.bind(asyncio.get_running_loop())
        queue = processor or _default_processor(settings)
        pipeline = ProcessingPipeline(store, queue, bus)
        thumbnails = ThumbnailCache()
        live_preview = (
            LivePreview(
                params=PreviewParams(width=settings.preview_width),
                nice=settings.preview_nice,
                workers=settings.preview_workers,
            )
            if settings.live_preview
            else None
        )
        state = ServiceState(
            settings=settings,
            store=store,
            rig=holder,
            bus=bus,
            pipeline=pipeline,
            captures=CaptureController(
                holder,
                store,
                bus.publish,
                pipeline,
                thumbnails,
                live_preview,
                image_format=settings.capture_format,
            ),
            thumbnails=thumbnails,
            requests=counter,
        )
        await asyncio.to_thread(holder.open)
        if live_preview is not None:
            live_preview.warm_up()
        pipeline.resume(report.to_process)
        app.state.service = state
        watcher = asyncio.create_task(_watch_cameras(state))
        try:
            yield
        finally:
            watcher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await watcher
            await asyncio.to_thread(state.captures.stop)
            if live_preview is not None:
                await asyncio.to_thread(live_preview.close)
            bus.close()
            queue.close()
            await asyncio.to_thread(holder.close)
            store.close()

    app = FastAPI(
        title="STC Capture",
        version="0.1.0",
        summary="Markerless 20-joint skeleton capture for multi-camera studios",
        lifespan=lifespan,
        # Swagger UI and ReDoc load their scripts from a CDN, which a studio network cannot
        # reach and the CSP forbids: /docs leads to the OpenAPI document itself instead
        docs_url=None,
        redoc_url=None,
    )
    app.add_middleware(
        RequestGuard,
        expected_token=lambda: (
            settings.api_token.get_secret_value() if settings.api_token else None
        ),
        upload_limit=lambda: settings.max_upload_bytes,
    )
    app.add_middleware(_CountRequests, counter=counter)
    for router in (
        capture.router,
        sequences.router,
        diagnostics.router,
        overlay.router,
        rig.router,
        events.router,
        health.router,
        session.router,
        page.router,
    ):
        app.include_router(router)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    install_error_handlers(app, settings.data_dir)

    @app.get("/docs", include_in_schema=False)
    def _docs() -> RedirectResponse:
        return RedirectResponse("/openapi.json")

    @app.exception_handler(SequenceNotFoundError)
    async def _not_found(_: Request, exc: SequenceNotFoundError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=404)

    @app.exception_handler(InvalidIdentifierError)
    async def _bad_id(_: Request, exc: InvalidIdentifierError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=404)

    return app


def create_app_from_env() -> FastAPI:
    """Factory for ``uvicorn --factory``: settings from ``STC_*`` and ``.env``."""
    return create_app(get_settings())


def serve(settings: Settings) -> None:
    """Run the service until Ctrl-C (used by ``stc serve``)."""
    import sys

    import uvicorn

    from stc_service.logging_setup import LogSettings, logging_config

    try:
        check_startup(settings)
    except StartupError as exc:
        sys.stderr.write(f"stc serve: error: {exc}\n")
        raise SystemExit(2) from None
    logs = LogSettings()
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        timeout_graceful_shutdown=3,
        log_level=logs.log_level,
        log_config=logging_config(logs),
    )
