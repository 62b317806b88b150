"""Unpacking and checking an uploaded archive in a separate process with limits.

A hostile archive can cost whatever its decompressor or a mesh reader asks for; doing that
work in the API server would make the server pay (memory it never gives back, CPU its
requests wait for). :func:`prepare_in_sandbox` runs :func:`prepare` in a fresh process
with an address-space limit (``RLIMIT_AS``) and a CPU-time limit, and kills it at a
wall-clock deadline. The server only moves the checked result into place.

The process is forked from a ``forkserver`` (started once, single-threaded, with the
readers already imported), so it holds none of the server's threads, sockets or memory,
and starts in milliseconds rather than the seconds a fresh interpreter needs.
"""

from __future__ import annotations

import multiprocessing
import resource
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.context import ForkServerContext
from pathlib import Path
from typing import Any, Literal

from stc_service.api.uploads import (
    ImportedCapture,
    NotAnArchiveError,
    Units,
    Up,
    UploadRejectedError,
    UploadTooLargeError,
    convert_meshes,
    recognise,
    unpack_archive,
)


@dataclass(frozen=True)
class ImportLimits:
    """seconds : wall-clock limit of one import; memory_bytes : its address-space limit."""

    seconds: float = 300.0
    memory_bytes: int = 4 * 2**30


@dataclass(frozen=True)
class PreparedImport:
    """A checked upload, ready to be moved into a sequence.

    kind : "capture" (``root`` is a capture directory) or "meshes" (``root`` holds
        ``<frame:06d>.ply`` in world metres, +z up)
    fps : the capture's rate (None for meshes: the request gives it)
    """

    kind: Literal["capture", "meshes"]
    root: Path
    fps: float | None
    n_frames: int
    action: str


def prepare(archive: Path, work: Path, up: Up, units: Units) -> PreparedImport:
    """Unpack ``archive`` into ``work/unpacked``, recognise and check the content; mesh
    sequences are converted into ``work/meshes``."""
    unpacked = work / "unpacked"
    unpacked.mkdir()
    unpack_archive(archive, unpacked)
    content = recognise(unpacked)
    if isinstance(content, ImportedCapture):
        return PreparedImport(
            "capture", content.root, content.fps, len(content.frame_indices), content.action
        )
    staging = work / "meshes"
    n_frames = convert_meshes(content, staging, up, units)
    return PreparedImport("meshes", staging, None, n_frames, "")


PRELOAD = ("stc_service.api.import_sandbox", "open3d", "PIL.PngImagePlugin")


def _context() -> ForkServerContext:
    context = multiprocessing.get_context("forkserver")
    assert isinstance(context, ForkServerContext)
    context.set_forkserver_preload(list(PRELOAD))
    return context


_ERRORS: dict[str, type[UploadRejectedError]] = {
    cls.__name__: cls for cls in (UploadRejectedError, NotAnArchiveError, UploadTooLargeError)
}


def _child(conn: Connection, limits: ImportLimits, args: tuple[Any, ...]) -> None:
    resource.setrlimit(resource.RLIMIT_AS, (limits.memory_bytes, limits.memory_bytes))
    cpu = max(1, int(limits.seconds))
    resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu + 5))
    try:
        reply: tuple[str, Any] = ("ok", prepare(*args))
    except UploadRejectedError as exc:
        reply = (type(exc).__name__, str(exc))
    except (MemoryError, ImportError):  # under RLIMIT_AS a library fails to map: memory
        reply = ("memory", "")
    except OSError as exc:
        reply = ("os", (exc.errno, exc.strerror, exc.filename))
    except Exception as exc:  # noqa: BLE001 - a reader choking on hostile input: a refusal
        reply = ("UploadRejectedError", f"the content cannot be read ({type(exc).__name__})")
    conn.send(reply)
    conn.close()


def prepare_in_sandbox(
    archive: Path, work: Path, up: Up, units: Units, limits: ImportLimits
) -> PreparedImport:
    """:func:`prepare` in a limited child process; raises :class:`UploadRejectedError` (or
    a subclass) for the content, ``OSError`` for the server's own storage."""
    context = _context()
    receiver, sender = context.Pipe(duplex=False)
    process = context.Process(
        target=_child,
        args=(sender, limits, (archive, work, up, units)),
        name="stc-import",
        daemon=True,
    )
    process.start()
    sender.close()
    try:
        if not receiver.poll(limits.seconds):
            raise UploadRejectedError(
                f"checking the archive took longer than {limits.seconds:.0f} s; it was stopped"
            )
        try:
            kind, payload = receiver.recv()
        except EOFError:
            raise UploadRejectedError(
                "checking the archive needed more memory or CPU time than an import may use "
                f"({limits.memory_bytes / 2**30:.1f} GiB, {limits.seconds:.0f} s); it was stopped"
            ) from None
    finally:
        receiver.close()
        if process.is_alive():
            process.kill()
        process.join(10)
    if kind == "ok":
        result: PreparedImport = payload
        return result
    if kind == "memory":
        raise UploadRejectedError(
            "the archive's content needs more memory than an import may use "
            f"({limits.memory_bytes / 2**30:.1f} GiB)"
        )
    if kind == "os":
        errno_, strerror, filename = payload
        raise OSError(errno_, strerror, filename)
    raise _ERRORS.get(kind, UploadRejectedError)(payload)
