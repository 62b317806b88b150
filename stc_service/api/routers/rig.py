"""GET /rig and the camera thumbnails."""

from __future__ import annotations

import contextlib
import time
from datetime import datetime, timezone

from fastapi import APIRouter, HTTPException, Response, status
from fastapi.concurrency import run_in_threadpool

from drivers.base import CameraError
from stc_service.api.errors import error_responses, png_responses
from stc_service.api.schemas import CameraOut, PreviewOut, RigOut
from stc_service.api.state import CapturesDep, ReadAuth, RigHolderDep, StateDep
from stc_service.capture.controller import CaptureBusyError
from stc_service.capture.rig_holder import simulated_actions
from stc_service.store.files import CAMERA_ID_PATTERN

router = APIRouter(prefix="/rig", tags=["rig"], dependencies=[ReadAuth])


@router.get(
    "",
    response_model=RigOut,
    responses=error_responses(401, 403),
    summary="Every camera of the rig: state, model, serial, fps, drops, last frame",
)
def get_rig(state: StateDep) -> RigOut:
    holder, captures = state.rig, state.captures
    cameras: list[CameraOut] = []
    if holder.is_open:
        for cam in holder.rig.status():
            seen = captures.last_frame_at.get(cam.id)
            at = datetime.fromtimestamp(seen, timezone.utc) if seen else None
            out = CameraOut.model_validate(cam, from_attributes=True)
            cameras.append(out.model_copy(update={"last_frame_at": at}))
    active = captures.active
    return RigOut(
        name=holder.config.name,
        simulated=holder.simulated,
        trigger_source=holder.config.trigger.source,
        fps=holder.config.trigger.fps,
        capturing=captures.capturing,
        active_sequence=active.sequence_id if active else None,
        actions=list(simulated_actions() or []) if holder.simulated else None,
        cameras=cameras,
    )


@router.get(
    "/preview",
    response_model=PreviewOut,
    responses=error_responses(401, 403, 404),
    summary="The newest live preview skeleton of the running (or last) take",
)
def get_preview(state: StateDep) -> PreviewOut:
    captures = state.captures
    if captures.live_preview is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, "the live preview is off (STC_LIVE_PREVIEW=false)"
        )
    latest = captures.latest_preview
    if latest is None:
        why = (
            "no preview skeleton yet for the running take"
            if captures.capturing
            else "no take has been previewed since the service started; start a capture"
        )
        if captures.live_preview.last_error:
            why += f" ({captures.live_preview.last_error})"
        raise HTTPException(status.HTTP_404_NOT_FOUND, why)
    payload = latest.payload()
    payload["age_s"] = round(time.time() - latest.captured_at, 3)
    active = captures.active
    payload["capturing"] = active is not None and active.sequence_id == latest.sequence_id
    return PreviewOut(**payload)


@router.get(
    "/cameras/{camera_id}/thumbnail",
    response_class=Response,
    responses=png_responses(401, 403, 404),
    summary="A small PNG of the camera's latest image",
)
async def camera_thumbnail(
    camera_id: str, rig: RigHolderDep, captures: CapturesDep, state: StateDep
) -> Response:
    if not CAMERA_ID_PATTERN.match(camera_id) or camera_id not in rig.config.camera_ids:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no camera {camera_id!r} in the rig")
    thumbnails = state.thumbnails
    png = thumbnails.get(camera_id)
    if png is None and rig.is_open and not captures.busy:
        # one snapshot of the whole rig serves every tile of the page; the others wait here
        async with thumbnails.snapshot_lock:
            png = thumbnails.get(camera_id)
            if png is None and not captures.busy:
                with contextlib.suppress(CaptureBusyError, CameraError):
                    await run_in_threadpool(captures.snapshot)
                png = thumbnails.get(camera_id)
    if png is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            f"camera {camera_id} has delivered no image yet; check its state in GET /rig",
        )
    return Response(png, media_type="image/png", headers={"Cache-Control": "no-store"})
