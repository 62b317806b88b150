"""Diagnostic pictures: the contact sheet of one frame set (every view, its silhouette tinted,
the hull's projection outlined), the picture ``stc reconstruct --debug`` writes."""

from __future__ import annotations

import tempfile
import threading
from pathlib import Path as FilePath

from fastapi import APIRouter, HTTPException, Response, status

from stc_service.api.errors import png_responses
from stc_service.api.routers.sequences import FrameIndex, SequenceId, with_files
from stc_service.api.state import ReadAuth, StoreDep
from stc_service.diagnostics import DiagnosticsError, write_debug_sheet

router = APIRouter(prefix="/sequences", tags=["sequences"])

_drawing = threading.BoundedSemaphore(1)
"""A sheet computes the silhouettes and the hull of a whole frame set: one at a time, so a
page that asks for many cannot take the server's CPU from the capture."""

VERDICT_HEADER = {"X-STC-Verdict": {"description": "the hull's one-line verdict"}}


@router.get(
    "/{sequence_id}/frames/{frame_index}/contact-sheet",
    dependencies=[ReadAuth],
    response_class=Response,
    responses=png_responses(401, 403, 404, 422, 429, headers=VERDICT_HEADER),
    summary="Contact sheet of one frame set: silhouettes and the hull's outline per view (PNG)",
)
def get_contact_sheet(
    sequence_id: SequenceId, frame_index: FrameIndex, store: StoreDep
) -> Response:
    with_files(store, sequence_id)
    capture_dir = store.files.capture_dir(sequence_id)
    if not capture_dir.is_dir():
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            f"sequence {sequence_id} has no camera images (a mesh import has no contact sheet)",
        )
    if not _drawing.acquire(blocking=False):
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS,
            "another contact sheet is being drawn; retry in a few seconds",
            headers={"Retry-After": "2"},
        )
    try:
        with tempfile.TemporaryDirectory(dir=store.files.tmp_root) as tmp:
            sheet = write_debug_sheet(capture_dir, FilePath(tmp), frame=frame_index)
            picture = sheet.path.read_bytes()
    except DiagnosticsError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, store.redact(str(exc))) from None
    finally:
        _drawing.release()
    return Response(picture, media_type="image/png", headers={"X-STC-Verdict": sheet.verdict[:500]})
