"""POST /capture: record a sequence on the rig; POST /capture/stop ends it early."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, HTTPException, status

from stc_service.api.errors import error_responses
from stc_service.api.schemas import CaptureAccepted, CaptureRequest, CaptureStopped
from stc_service.api.state import CapturesDep, RigHolderDep, SettingsDep, StoreDep, WriteAuth
from stc_service.capture.controller import CaptureBusyError
from stc_service.capture.rig_holder import UnknownActionError

router = APIRouter(tags=["capture"])
STOP_TIMEOUT_S = 15.0


@router.post(
    "/capture",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=CaptureAccepted,
    dependencies=[WriteAuth],
    responses=error_responses(401, 403, 409, 422),
    summary="Start a capture (runs in the background; follow it on /events)",
)
def start_capture(
    body: Annotated[CaptureRequest, Body()],
    rig: RigHolderDep,
    captures: CapturesDep,
    settings: SettingsDep,
) -> CaptureAccepted:
    fps = body.fps or rig.config.trigger.fps
    n_frames = body.n_frames(fps)
    if n_frames > settings.max_capture_frames:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            f"{n_frames} frames is more than the limit of {settings.max_capture_frames} "
            "(STC_MAX_CAPTURE_FRAMES); record a shorter take",
        )
    try:
        rig.validate_action(body.action)
    except UnknownActionError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from None
    if not rig.is_open:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"the rig could not be opened ({rig.open_error}); fix the cameras or the rig "
            "config (STC_RIG) and restart the service",
        )
    try:
        record = captures.start(action=body.action, n_frames=n_frames, fps=fps, notes=body.notes)
    except CaptureBusyError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None
    return CaptureAccepted(
        sequence_id=record.id,
        status=record.status,
        action=record.action,
        frames=n_frames,
        fps=fps,
        sequence_url=f"/sequences/{record.id}",
        skeleton_url=f"/sequences/{record.id}/skeleton",
    )


@router.post(
    "/capture/stop",
    response_model=CaptureStopped,
    dependencies=[WriteAuth],
    responses=error_responses(401, 403, 409),
    summary="Stop the running capture; its complete frame sets are kept and processed",
)
def stop_capture(captures: CapturesDep, store: StoreDep) -> CaptureStopped:
    sequence_id = captures.stop_by_operator(timeout_s=STOP_TIMEOUT_S)
    if sequence_id is None:
        raise HTTPException(status.HTTP_409_CONFLICT, "no capture is running")
    if not captures.wait_idle(STOP_TIMEOUT_S):
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"sequence {sequence_id} is still finishing its last frame set; ask again",
        )
    record = store.get(sequence_id)
    return CaptureStopped(
        sequence_id=sequence_id,
        status=record.status,
        frames=record.frames_captured,
        frames_planned=record.frames_planned,
        message=record.message,
    )
