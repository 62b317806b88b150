"""Per-view and per-chunk work of one frame on a few threads.

OpenCV's and numpy's kernels release the GIL, so the views of a frame (or the chunks of a
hull's points) can run side by side on the cores of one machine: ``threads`` > 1 (the
reconstruction's ``ReconstructionParams.threads``) cuts one frame's latency. A Dask worker
that already runs one frame per core keeps 1: two frames in flight use both cores. The
results are those of one thread, in the same order.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

Item = TypeVar("Item")
Result = TypeVar("Result")


def map_ordered(
    function: Callable[[Item], Result], items: Sequence[Item], threads: int = 1
) -> list[Result]:
    """``[function(item) for item in items]`` on up to ``threads`` threads.

    An exception of ``function`` is raised here, the first in the order of ``items``.
    """
    return list(iter_ordered(function, items, threads))


def iter_ordered(
    function: Callable[[Item], Result], items: Sequence[Item], threads: int = 1
) -> Iterator[Result]:
    """``function(item)`` of each item in order, as they are done, on up to ``threads``
    threads (a result is let go once the caller has taken it: one view's votes at a time
    on one thread)."""
    if threads <= 1 or len(items) <= 1:
        yield from (function(item) for item in items)
        return
    with ThreadPoolExecutor(max_workers=min(threads, len(items))) as pool:
        yield from pool.map(function, items)


def chunk_bounds(count: int, chunk: int, threads: int = 1) -> list[tuple[int, int]]:
    """(start, stop) of consecutive chunks of at most ``chunk`` of ``count`` items, at
    least ``threads`` of them when there are that many items (so every thread has one)."""
    if count <= 0:
        return []
    size = min(chunk, -(-count // max(threads, 1)))
    return [(start, min(start + size, count)) for start in range(0, count, size)]
