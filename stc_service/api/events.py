"""In-process event bus for ``GET /events``: one bounded asyncio queue per client.

``publish`` is safe from any thread (capture and processing threads): it hands the
event to the event loop with ``loop.call_soon_threadsafe``. A client that does not keep
up loses its oldest events rather than slowing anyone else down. Each event is encoded
for the wire once (:attr:`Event.wire`), however many clients it goes to.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import math
import threading
import time
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Literal

from fastapi.encoders import jsonable_encoder
from fastapi.sse import format_sse_event

EventType = Literal[
    "hello", "capture", "processing", "camera", "rig", "sequence", "queue", "preview"
]
"""``preview``: a live preview skeleton of the running take (``capture.preview``): id,
index, joints (20 points or null), captured_at, published_at, age_s, compute_s, skipped."""


@dataclass(frozen=True)
class Event:
    id: int
    type: EventType
    data: dict[str, Any]
    time: float

    @cached_property
    def wire(self) -> bytes:
        """The server-sent event as the stream carries it (``event:``, ``data:``, ``id:``)."""
        return format_sse_event(event=self.type, data_str=json_data(self.data), id=str(self.id))


def json_data(data: Any) -> str:
    """JSON for a ``data:`` field; NaN and infinities (no JSON for them) become null."""
    try:
        return json.dumps(jsonable_encoder(data), allow_nan=False)
    except ValueError:
        return json.dumps(_finite(jsonable_encoder(data)))


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


class EventBus:
    def __init__(self, queue_size: int = 256) -> None:
        self.queue_size = queue_size
        self._loop: asyncio.AbstractEventLoop | None = None
        self._clients: set[asyncio.Queue[Event | None]] = set()
        self._ids = itertools.count(1)
        self._id_lock = threading.Lock()
        self.published = 0
        self.dropped = 0

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        """Deliver events on ``loop`` (the server's loop, bound in the lifespan)."""
        self._loop = loop

    @property
    def n_clients(self) -> int:
        return len(self._clients)

    def publish(self, type: EventType, data: dict[str, Any]) -> None:
        """Send an event to every client; callable from any thread, never blocks."""
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        with self._id_lock:
            event = Event(next(self._ids), type, data, time.time())
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if running is loop:
            self._deliver(event)
        else:
            try:
                loop.call_soon_threadsafe(self._deliver, event)
            except RuntimeError:  # the loop closed between the check and the call
                return

    def _deliver(self, event: Event | None) -> None:
        if event is not None:
            self.published += 1
        for queue in list(self._clients):
            if queue.full():
                queue.get_nowait()
                self.dropped += 1
            queue.put_nowait(event)

    def subscribe(self) -> Subscription:
        """``async with bus.subscribe() as queue``: the events for one client; ``None`` in
        the queue means the server is stopping."""
        return Subscription(self)

    def _add(self) -> asyncio.Queue[Event | None]:
        queue: asyncio.Queue[Event | None] = asyncio.Queue(self.queue_size)
        self._clients.add(queue)
        return queue

    def _remove(self, queue: asyncio.Queue[Event | None]) -> None:
        self._clients.discard(queue)

    def close(self) -> None:
        """Tell every client to end its stream (called on the loop, at shutdown)."""
        self._deliver(None)


class Subscription:
    """One client's registration. A class rather than a generator-based context manager:
    at server shutdown the loop finalises every live async generator at once, and a
    generator-based one could be finalised before the stream that uses it."""

    def __init__(self, bus: EventBus) -> None:
        self._bus = bus
        self._queue: asyncio.Queue[Event | None] | None = None

    async def __aenter__(self) -> asyncio.Queue[Event | None]:
        self._queue = self._bus._add()
        return self._queue

    async def __aexit__(self, *exc: object) -> None:
        if self._queue is not None:
            self._bus._remove(self._queue)
            self._queue = None
