"""GET /events: server-sent events for the status page and pipelines."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator

from fastapi import APIRouter
from fastapi.sse import EventSourceResponse, ServerSentEvent

from stc_service.api.errors import error_responses
from stc_service.api.state import ReadAuth, StateDep

router = APIRouter(tags=["events"])
KEEPALIVE_S = 10.0


@router.get(
    "/events",
    response_class=EventSourceResponse,
    dependencies=[ReadAuth],
    responses=error_responses(401, 403),
    summary="Live events: capture, processing, camera, rig, sequence, queue",
)
async def events(state: StateDep) -> AsyncIterator[ServerSentEvent]:
    """``event:`` is the type; ``data:`` a JSON object. The first event, ``hello``, is a
    snapshot: whether a capture runs, and the queue counts."""
    bus = state.bus
    async with bus.subscribe() as queue:
        active = state.captures.active
        yield ServerSentEvent(
            event="hello",
            data={
                "capturing": state.captures.capturing,
                "active_sequence": active.sequence_id if active else None,
                "queue": state.pipeline.queue_snapshot().model_dump(),
            },
            retry=2000,
        )
        while True:
            try:
                event = await asyncio.wait_for(queue.get(), KEEPALIVE_S)
            except TimeoutError:
                yield ServerSentEvent(comment="keep-alive")
                continue
            if event is None:  # the server is stopping
                return
            yield ServerSentEvent(event=event.type, data=event.data, id=str(event.id))
