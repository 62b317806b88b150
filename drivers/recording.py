"""The recorded capture directory: its names, layout, index and completeness, in one place.

::

    rig.yaml                               the rig (calibration) the take was recorded with
    capture.jsonl                          the index while recording: one JSON line per record
    capture.json                           the whole index, written once when the take ends
    frames/<frame:06d>/<camera_id>.png     8-bit RGB or mono (.jpg/.jpeg and raw .npy also read)
    frames/.staging-<frame:06d>/           a frame set being written (never read)
    background/<camera_id>.png             clean plates
    ground_truth.json, meshes/             simulated captures only

A frame set is written into its hidden staging folder and renamed into place once every
image is on disk, so a folder named ``<frame:06d>`` is a complete frame set at any moment.
The index is appended to, a line per frame set (bytes written per frame set are constant,
however long the take); ``capture.json`` holds the same facts as one document and is
written once, at the end. Readers take ``capture.json`` where it exists (every finished
take, and every take recorded before ``capture.jsonl`` existed) and ``capture.jsonl``
otherwise (a take still recording, or one whose recorder died).

``capture.jsonl`` lines::

    {"record": "start", "format": ..., "fps": ..., "frames_planned": ..., "cameras": [...], ...}
    {"record": "frame", "index": k, "timestamps_ns": {...}, "frame_ids": {...}, "missing": [...],
     "spread_ns": ..., "frame_ids_agree": ..., "flags": [...]}
    {"record": "end", "status": ..., "finished_at": ..., "stopped_at": ..., "error": ...}

This module is a leaf: the replay backend, the capture writer, the worker queue, the store
and the upload check all use it, and it imports nothing of theirs.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

CAPTURE_FORMAT = "stc-capture/1"
RIG_FILE = "rig.yaml"
INDEX_FILE = "capture.jsonl"
SUMMARY_FILE = "capture.json"
FRAMES_DIR = "frames"
BACKGROUND_DIR = "background"
STAGING_PREFIX = ".staging-"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".npy")
FRAME_DIR_PATTERN = re.compile(r"^[0-9]{6}$")

CaptureStatus = Literal["capturing", "complete", "interrupted", "failed"]
ImageFormat = Literal["png", "npy"]


class CaptureFormatError(ValueError):
    """A directory, index or image that is not a readable recorded capture; the message
    names the file and what is wrong with it."""


def frame_dir_name(index: int) -> str:
    """The folder name of frame set ``index`` (``000042``)."""
    return f"{index:06d}"


def find_image(folder: Path, name: str) -> Path | None:
    """``folder/<name>.<suffix>`` for the first image suffix present, or None."""
    for suffix in IMAGE_SUFFIXES:
        path = folder / f"{name}{suffix}"
        if path.is_file():
            return path
    return None


@dataclass(frozen=True)
class CaptureLayout:
    """The paths of one capture directory (``root``)."""

    root: Path
    rig_path: Path = field(init=False)
    index_path: Path = field(init=False)
    summary_path: Path = field(init=False)
    frames_dir: Path = field(init=False)
    background_dir: Path = field(init=False)

    def __post_init__(self) -> None:
        root = Path(self.root)
        paths = {
            "root": root,
            "rig_path": root / RIG_FILE,
            "index_path": root / INDEX_FILE,
            "summary_path": root / SUMMARY_FILE,
            "frames_dir": root / FRAMES_DIR,
            "background_dir": root / BACKGROUND_DIR,
        }
        for name, path in paths.items():
            object.__setattr__(self, name, path)

    def frame_dir(self, index: int) -> Path:
        return self.frames_dir / frame_dir_name(index)

    def staging_dir(self, index: int) -> Path:
        return self.frames_dir / f"{STAGING_PREFIX}{frame_dir_name(index)}"

    def image_path(self, index: int, camera_id: str) -> Path | None:
        """The stored image of ``camera_id`` in frame set ``index``, or None."""
        return find_image(self.frame_dir(index), camera_id)

    def background_path(self, camera_id: str) -> Path | None:
        return find_image(self.background_dir, camera_id)

    @property
    def has_index(self) -> bool:
        return self.summary_path.is_file() or self.index_path.is_file()

    def index_mtime_ns(self) -> int:
        """Changes whenever the index does (-1 when there is none)."""
        for path in (self.summary_path, self.index_path):
            try:
                return path.stat().st_mtime_ns
            except OSError:
                continue
        return -1


def complete_frames(capture_dir: Path) -> list[int]:
    """Indices of the frame sets fully written so far, sorted (their folders are in place)."""
    frames = Path(capture_dir) / FRAMES_DIR
    if not frames.is_dir():
        return []
    return sorted(
        int(entry.name)
        for entry in frames.iterdir()
        if entry.is_dir() and FRAME_DIR_PATTERN.match(entry.name)
    )


# --- images ---------------------------------------------------------------------------
def read_image(path: Path) -> np.ndarray:
    """An image file (.png/.jpg/.npy) as RGB (H, W, 3) or mono (H, W) uint8.

    16-bit images keep their top byte, an alpha channel is dropped; raises
    :class:`CaptureFormatError` naming the file when it cannot be decoded.
    """
    import cv2

    path = Path(path)
    try:
        if path.suffix.lower() == ".npy":
            image = np.load(path, allow_pickle=False)
        else:
            data = np.fromfile(path, dtype=np.uint8)
            image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
            if image is not None and image.ndim == 3:
                code = cv2.COLOR_BGRA2RGB if image.shape[2] == 4 else cv2.COLOR_BGR2RGB
                image = cv2.cvtColor(image, code)
    except (OSError, ValueError) as exc:
        raise CaptureFormatError(f"{path}: cannot be read ({exc})") from None
    if image is None:
        raise CaptureFormatError(
            f"{path}: not a decodable image (truncated or damaged file); re-export it or "
            "delete it so the view counts as missing"
        )
    image = np.asarray(image)
    if image.dtype == np.uint16:  # 16-bit PNGs of some cameras: keep the top byte
        image = (image >> 8).astype(np.uint8)
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise CaptureFormatError(
            f"{path}: expected an 8-bit (H, W) or (H, W, 3) image, got {image.dtype} {image.shape}"
        )
    return image


def encode_image(image: np.ndarray, image_format: ImageFormat) -> bytes:
    """RGB (H, W, 3) or mono (H, W) uint8 -> file bytes (PNG at low compression, or raw .npy)."""
    if image_format == "npy":
        from io import BytesIO

        buf = BytesIO()
        np.save(buf, np.ascontiguousarray(image), allow_pickle=False)
        return buf.getvalue()
    import cv2

    bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
    # one row filter (Up) instead of libpng's try-all-five: as small on camera images, 1.5x
    # (noisy renders) to 3.8x (flat test patterns) faster
    params = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP]
    ok, data = cv2.imencode(".png", bgr, params)
    if not ok:
        raise ValueError("PNG encoding failed")
    return data.tobytes()


# --- the index --------------------------------------------------------------------------
@dataclass(frozen=True)
class FrameRecord:
    """What the index says of one frame set.

    timestamps_ns, frame_ids : camera id -> device timestamp / frame counter of its view
    missing : cameras that did not deliver; flags : sync flags of the set
    """

    index: int
    timestamps_ns: Mapping[str, int] = field(default_factory=dict)
    frame_ids: Mapping[str, int] = field(default_factory=dict)
    missing: tuple[str, ...] = ()
    flags: tuple[str, ...] = ()
    spread_ns: int = 0
    frame_ids_agree: bool = True

    def to_json(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "timestamps_ns": dict(self.timestamps_ns),
            "frame_ids": dict(self.frame_ids),
            "missing": list(self.missing),
            "spread_ns": self.spread_ns,
            "frame_ids_agree": self.frame_ids_agree,
            "flags": list(self.flags),
        }

    @classmethod
    def from_json(cls, entry: Any) -> FrameRecord:
        """Raises KeyError / TypeError / ValueError on a malformed entry."""
        if not isinstance(entry, dict):
            raise TypeError("a frame entry is an object")
        stamps = entry.get("timestamps_ns") or {}
        ids = entry.get("frame_ids") or {}
        return cls(
            index=int(entry["index"]),
            timestamps_ns={str(c): int(v) for c, v in stamps.items()},
            frame_ids={str(c): int(ids[c]) for c in stamps},
            missing=tuple(str(c) for c in entry.get("missing", ())),
            flags=tuple(str(f) for f in entry.get("flags", ())),
            spread_ns=int(entry.get("spread_ns", 0)),
            frame_ids_agree=bool(entry.get("frame_ids_agree", True)),
        )


@dataclass(frozen=True)
class CaptureIndex:
    """A capture directory's index, from ``capture.json`` or ``capture.jsonl``.

    meta : the header fields (fps, action, notes, cameras, started_at, ...) and, once the
        take ended, status, finished_at, stopped_at, error
    frames : one record per frame set in the index, in index order
    """

    root: Path
    meta: Mapping[str, Any]
    frames: tuple[FrameRecord, ...]

    @property
    def status(self) -> str:
        return str(self.meta.get("status", "complete"))

    @property
    def recording(self) -> bool:
        return self.status == "capturing"

    @property
    def fps(self) -> float:
        return float(self.meta["fps"])

    @property
    def action(self) -> str:
        return str(self.meta.get("action", ""))

    @property
    def frame_indices(self) -> tuple[int, ...]:
        return tuple(f.index for f in self.frames)

    def record(self, index: int) -> FrameRecord | None:
        return self._by_index.get(index)

    @property
    def _by_index(self) -> dict[int, FrameRecord]:
        return {f.index: f for f in self.frames}

    def views(self) -> dict[int, dict[str, tuple[int, int]]]:
        """frame -> camera -> (frame id, device timestamp ns), the views each set recorded."""
        return {
            f.index: {c: (f.frame_ids[c], t) for c, t in f.timestamps_ns.items()}
            for f in self.frames
        }


def _read_json_index(path: Path) -> tuple[dict[str, Any], list[Any]]:
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise CaptureFormatError(f"{path}: not readable ({exc})") from None
    except json.JSONDecodeError as exc:
        raise CaptureFormatError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise CaptureFormatError(f"{path}: expected a JSON object")
    frames = meta.pop("frames", [])
    if not isinstance(frames, list):
        raise CaptureFormatError(f"{path}: 'frames' must be a list")
    return meta, frames


def _read_lines_index(path: Path) -> tuple[dict[str, Any], list[Any]]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CaptureFormatError(f"{path}: not readable ({exc})") from None
    lines = text.split("\n")
    if not text.endswith("\n"):
        lines = lines[:-1]  # a line the recorder was writing when it stopped
    meta: dict[str, Any] = {}
    frames: list[Any] = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
        except json.JSONDecodeError as exc:
            raise CaptureFormatError(f"{path}:{number}: not valid JSON ({exc})") from None
        kind = entry.pop("record", None) if isinstance(entry, dict) else None
        if kind == "start":
            meta.update(entry)
            meta.setdefault("status", "capturing")
        elif kind == "frame":
            frames.append(entry)
        elif kind == "end":
            meta.update(entry)
        else:
            raise CaptureFormatError(f"{path}:{number}: not a start, frame or end record")
    if "fps" not in meta:
        raise CaptureFormatError(f"{path}: no start record")
    return meta, frames


def read_index(capture_dir: Path) -> CaptureIndex:
    """The index of a capture directory; raises :class:`CaptureFormatError` with the reason."""
    layout = CaptureLayout(Path(capture_dir))
    if layout.summary_path.is_file():
        path = layout.summary_path
        meta, entries = _read_json_index(path)
    elif layout.index_path.is_file():
        path = layout.index_path
        meta, entries = _read_lines_index(path)
    else:
        raise CaptureFormatError(
            f"{capture_dir} is not a recorded capture directory (no {SUMMARY_FILE} or "
            f"{INDEX_FILE}); record one with `stc capture -o DIR`"
        )
    try:
        fps = float(meta["fps"])
        frames = tuple(sorted((FrameRecord.from_json(e) for e in entries), key=lambda f: f.index))
    except (KeyError, TypeError, ValueError) as exc:
        raise CaptureFormatError(f"{path}: missing or malformed field ({exc})") from None
    if not fps > 0:
        raise CaptureFormatError(f"{path}: fps must be > 0, got {fps}")
    return CaptureIndex(Path(capture_dir), meta, frames)


def _now() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="milliseconds")


class IndexWriter:
    """Appends to ``capture.jsonl`` while a take records; :meth:`finish` ends it and gives
    the ``capture.json`` document. ``bytes_written`` counts what went to the index file."""

    def __init__(self, capture_dir: Path, header: Mapping[str, Any]) -> None:
        self.layout = CaptureLayout(Path(capture_dir))
        self.meta: dict[str, Any] = {
            "format": CAPTURE_FORMAT,
            "status": "capturing",
            **header,
            "started_at": _now(),
            "finished_at": None,
            "stopped_at": None,
            "error": None,
        }
        self.frame_count = 0
        """Frame sets appended so far (their records are in the file, not kept in memory:
        ~5 kB each with 50 cameras, 40+ MiB over a 10-minute take)."""
        self._last_index = -1
        self.bytes_written = 0
        self._file = self.layout.index_path.open("w", encoding="utf-8")
        try:
            self._append({"record": "start", **self.meta})
        except BaseException:  # a full disk: no index, and no open file left behind
            with contextlib.suppress(OSError):
                self._file.close()
            raise

    def _append(self, entry: Mapping[str, Any]) -> None:
        line = json.dumps(entry, separators=(",", ":")) + "\n"
        self._file.write(line)
        self._file.flush()
        self.bytes_written += len(line.encode("utf-8"))

    def append(self, record: FrameRecord) -> None:
        """One frame set, written after its folder is in place."""
        self.frame_count += 1
        self._last_index = max(self._last_index, record.index)
        self._append({"record": "frame", **record.to_json()})

    @property
    def frames(self) -> list[FrameRecord]:
        """The frame sets appended so far, read back from ``capture.jsonl``."""
        entries = _read_lines_index(self.layout.index_path)[1]
        return [FrameRecord.from_json(e) for e in entries]

    def summary(self) -> dict[str, Any]:
        """The whole index as ``capture.json`` holds it."""
        frames = sorted(self.frames, key=lambda f: f.index)
        missing: dict[str, int] = {}
        for f in frames:
            for cam in f.missing:
                missing[cam] = missing.get(cam, 0) + 1
        return {
            **self.meta,
            "frame_count": len(frames),
            "missing_views": missing,
            "flagged_frames": [f.index for f in frames if f.flags],
            "frames": [f.to_json() for f in frames],
        }

    def finish(self, status: CaptureStatus, error: str | None = None) -> dict[str, Any]:
        """End the take with an end record; returns the document the caller writes, once
        and atomically, to ``layout.summary_path`` (``capture.json``)."""
        self.meta["status"] = status
        self.meta["finished_at"] = _now()
        self.meta["error"] = error
        if status != "complete":
            self.meta["stopped_at"] = self._last_index + 1
        end = {k: self.meta[k] for k in ("status", "finished_at", "stopped_at", "error")}
        try:
            self._append({"record": "end", **end})
        except BaseException:  # a full disk fails the write: close the file all the same
            with contextlib.suppress(OSError):
                self._file.close()
            raise
        self._file.close()
        return self.summary()


def iter_frame_dirs(capture_dir: Path) -> Iterator[Path]:
    """Every entry of ``frames/`` that is not hidden (staging folders are), sorted by name."""
    frames = Path(capture_dir) / FRAMES_DIR
    if frames.is_dir():
        yield from sorted(p for p in frames.iterdir() if not p.name.startswith("."))
