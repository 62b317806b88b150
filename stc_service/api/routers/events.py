"""GET /events: server-sent events for the status page and pipelines.

The stream is written as bytes each event was encoded to once (``Event.wire``): with
50 clients, FastAPI's per-item SSE machinery (a task pair and a timeout scope per event
per client) cost the event loop more than the whole capture did.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator

from fastapi import APIRouter
from fastapi.responses import StreamingResponse
from fastapi.sse import KEEPALIVE_COMMENT, format_sse_event

from stc_service.api.errors import error_responses
from stc_service.api.events import json_data
from stc_service.api.state import ReadAuth, ServiceState, StateDep

router = APIRouter(tags=["events"])
KEEPALIVE_S = 10.0


@router.get(
    "/events",
    response_class=StreamingResponse,  # not EventSourceResponse: FastAPI's per-item SSE path
    response_model=None,
    dependencies=[ReadAuth],
    responses={
        200: {"description": "server-sent events", "content": {"text/event-stream": {}}},
        **error_responses(401, 403),
    },
    summary="Live events: capture, processing, camera, rig, sequence, queue",
)
async def events(state: StateDep) -> StreamingResponse:
    """``event:`` is the type; ``data:`` a JSON object. The first event, ``hello``, is a
    snapshot: whether a capture runs, and the queue counts."""
    return StreamingResponse(
        _stream(state),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )


async def _stream(state: ServiceState) -> AsyncIterator[bytes]:
    async with state.bus.subscribe() as queue:
        active = state.captures.active
        hello = {
            "capturing": state.captures.capturing,
            "active_sequence": active.sequence_id if active else None,
            "queue": state.pipeline.queue_snapshot().model_dump(),
        }
        yield format_sse_event(event="hello", data_str=json_data(hello), retry=2000)
        while True:
            try:
                async with asyncio.timeout(KEEPALIVE_S):  # no task per wait, unlike wait_for
                    event = await queue.get()
            except TimeoutError:
                yield KEEPALIVE_COMMENT
                continue
            if event is None:  # the server is stopping
                return
            yield event.wire
