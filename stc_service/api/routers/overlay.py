"""GET /sequences/{id}/overlay.png: the skeleton drawn over one camera's image of one frame.

The status page's overlay; the projection and drawing are ``stc overlay``'s
(``export.overlay.overlay_rows``), for one camera and one frame.
"""

from __future__ import annotations

import json
from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query, Response, status
from fastapi.concurrency import run_in_threadpool

from stc_service.api.errors import png_responses
from stc_service.api.routers.sequences import SequenceId, with_files
from stc_service.api.state import ReadAuth, StoreDep
from stc_service.api.thumbnails import encode_png
from stc_service.export.overlay import OverlayError, overlay_rows
from stc_service.skeleton.sequence import SkeletonFormatError, SkeletonSequence
from stc_service.store import SequenceStore

router = APIRouter(prefix="/sequences", tags=["sequences"], dependencies=[ReadAuth])

Stage = Literal["initial", "aligned", "final", "truth"]


def _overlay_png(
    store: SequenceStore, sequence_id: str, camera: str, frame: int, stage: str
) -> bytes:
    record = with_files(store, sequence_id)
    capture_dir = store.files.capture_dir(sequence_id)
    if not (capture_dir / "rig.yaml").is_file():
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            f"sequence {sequence_id} has no camera images to draw on (not a capture)",
        )
    path = store.skeleton_file(sequence_id, stage)
    if path is None:
        available = ", ".join(record.skeleton_stages) or "none yet"
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            f"sequence {sequence_id} has no {stage} skeleton; stages available: {available}",
        )
    try:
        sequence = SkeletonSequence.from_dict(json.loads(path.read_bytes()))
    except (SkeletonFormatError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"the stored {stage} skeleton cannot be read: {exc}"
        ) from None
    try:
        (row,) = overlay_rows(capture_dir, sequence, [camera], [frame])
    except OverlayError as exc:  # unknown camera, frame, or an image that is not there
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from None
    return encode_png(row)


@router.get(
    "/{sequence_id}/overlay.png",
    response_class=Response,
    responses=png_responses(401, 403, 404, 409, 422),
    summary="The skeleton drawn over one camera's image of one frame (PNG), as `stc overlay`",
)
async def get_overlay(
    sequence_id: SequenceId,
    store: StoreDep,
    camera: Annotated[str, Query(pattern=r"^[A-Za-z0-9_-]{1,64}$", description="e.g. cam00")],
    frame: Annotated[int, Query(ge=0, le=10_000_000, description="frame (trigger) index")],
    stage: Stage = "final",
) -> Response:
    png = await run_in_threadpool(_overlay_png, store, sequence_id, camera, frame, stage)
    return Response(png, media_type="image/png", headers={"Cache-Control": "no-store"})
