"""Sequences: list, detail, delete, (re)process, skeleton, per-frame images and meshes, import."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from typing import Annotated, Literal

import cv2
import numpy as np
from fastapi import APIRouter, HTTPException, Path, Query, Request, Response, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from starlette.requests import ClientDisconnect

from stc_service.api.errors import error_responses
from stc_service.api.import_sandbox import ImportLimits, prepare_in_sandbox
from stc_service.api.pipeline import NotProcessableError
from stc_service.api.schemas import (
    MIN_FPS,
    ImportAccepted,
    ProblemFrameSet,
    ProblemFrameSetPage,
    ProcessAccepted,
    SequenceDetail,
    SequencePage,
    SequenceSummary,
    SkeletonPending,
    StageProgress,
)
from stc_service.api.state import (
    PipelineDep,
    ReadAuth,
    SettingsDep,
    StoreDep,
    WriteAuth,
)
from stc_service.api.thumbnails import encode_png
from stc_service.api.uploads import (
    NotAnArchiveError,
    Units,
    Up,
    UploadRejectedError,
    UploadTooLargeError,
    receive_upload,
    remove_tree,
)
from stc_service.export.checks import ExportError
from stc_service.export.formats import FORMATS, get_format
from stc_service.export.options import ExportOptions
from stc_service.export.provenance import read_provenance
from stc_service.skeleton.sequence import SkeletonFormatError, SkeletonSequence
from stc_service.store import (
    SequenceKind,
    SequenceNotFoundError,
    SequenceRecord,
    SequenceStatus,
    SequenceStore,
    SkeletonDocument,
)

router = APIRouter(prefix="/sequences", tags=["sequences"])

SequenceId = Annotated[str, Path(max_length=64, description="e.g. 20260101T120000-a1b2c3")]
FrameIndex = Annotated[int, Path(ge=0, le=10_000_000)]
CameraId = Annotated[str, Path(pattern=r"^[A-Za-z0-9_-]{1,64}$")]
Offset = Annotated[int, Query(ge=0, le=10_000_000)]
Limit = Annotated[int, Query(ge=1, le=500)]
MAX_IMAGE_VALUES = 20000 * 20000 * 3
"""The largest image a rig camera makes (drivers.config: at most 20000 x 20000)."""
PENDING = (
    SequenceStatus.CAPTURING,
    SequenceStatus.CAPTURED,
    SequenceStatus.INTERRUPTED,
    SequenceStatus.PROCESSING,
)


def _existing(store: SequenceStore, sequence_id: str) -> SequenceRecord:
    try:
        record = store.get(sequence_id)
    except SequenceNotFoundError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from None
    return record


def with_files(store: SequenceStore, sequence_id: str) -> SequenceRecord:
    record = _existing(store, sequence_id)
    if record.status is SequenceStatus.DELETED:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"sequence {sequence_id} was deleted")
    return record


@router.get(
    "",
    response_model=SequencePage,
    dependencies=[ReadAuth],
    responses=error_responses(401, 403, 422),
    summary="List sequences, newest first",
)
def list_sequences(
    store: StoreDep,
    status_filter: Annotated[SequenceStatus | None, Query(alias="status")] = None,
    offset: Offset = 0,
    limit: Limit = 50,
) -> SequencePage:
    records, total = store.list(status=status_filter, offset=offset, limit=limit)
    items = [SequenceSummary.model_validate(r, from_attributes=True) for r in records]
    return SequencePage(items=items, total=total, offset=offset, limit=limit)


@router.get(
    "/{sequence_id}",
    response_model=SequenceDetail,
    dependencies=[ReadAuth],
    responses=error_responses(401, 403, 404, 422),
    summary="Status, per-stage progress, frames, missing views, errors, timings",
)
def get_sequence(sequence_id: SequenceId, store: StoreDep) -> SequenceDetail:
    return SequenceDetail.model_validate(_existing(store, sequence_id), from_attributes=True)


@router.get(
    "/{sequence_id}/frame-sets",
    response_model=ProblemFrameSetPage,
    dependencies=[ReadAuth],
    responses=error_responses(401, 403, 404, 422),
    summary="The recorded frame sets with missing views or sync flags, by frame index",
)
def list_problem_frame_sets(
    sequence_id: SequenceId, store: StoreDep, offset: Offset = 0, limit: Limit = 100
) -> ProblemFrameSetPage:
    _existing(store, sequence_id)
    page, total = store.problem_frame_sets(sequence_id, offset=offset, limit=limit)
    items = [ProblemFrameSet.model_validate(p, from_attributes=True) for p in page]
    return ProblemFrameSetPage(items=items, total=total, offset=offset, limit=limit)


@router.delete(
    "/{sequence_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    response_class=Response,
    dependencies=[WriteAuth],
    responses=error_responses(401, 403, 404, 409, 422),
    summary="Delete a sequence's files (its row stays, as 'deleted')",
)
def delete_sequence(sequence_id: SequenceId, store: StoreDep) -> Response:
    record = with_files(store, sequence_id)
    if record.status in (SequenceStatus.CAPTURING, SequenceStatus.PROCESSING):
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"sequence {sequence_id} is {record.status.value}; delete it once it has finished",
        )
    store.delete(sequence_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post(
    "/{sequence_id}/process",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=ProcessAccepted,
    dependencies=[WriteAuth],
    responses=error_responses(401, 403, 404, 409, 422),
    summary="Queue a sequence for processing (e.g. an interrupted capture)",
)
def process_sequence(
    sequence_id: SequenceId, store: StoreDep, pipeline: PipelineDep
) -> ProcessAccepted:
    record = with_files(store, sequence_id)
    if record.status is SequenceStatus.PROCESSING:
        raise HTTPException(status.HTTP_409_CONFLICT, f"sequence {sequence_id} is processing")
    if not pipeline.available:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            "no worker queue is available to process sequences; the sequence stays "
            f"{record.status.value}",
        )
    try:
        pipeline.submit(sequence_id)
    except NotProcessableError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None
    return ProcessAccepted(sequence_id=sequence_id, status=store.get(sequence_id).status)


@router.get(
    "/{sequence_id}/skeleton",
    dependencies=[ReadAuth],
    response_model=SkeletonDocument,
    responses={
        200: {
            "content": {
                media: {"schema": {"type": "string"}}
                for media in sorted({f.media_type for f in FORMATS.values()} - {"application/json"})
            },
            "description": "The skeleton JSON, or the format asked for (csv, bvh, trc, c3d, "
            "gltf: see `stc export`).",
        },
        202: {"model": SkeletonPending, "description": "Not ready yet: progress so far."},
        **error_responses(401, 403, 404, 409, 422),
    },
    summary="The 20-joint skeleton of a sequence (202 with progress while processing)",
)
def get_skeleton(
    sequence_id: SequenceId,
    store: StoreDep,
    stage: Literal["initial", "aligned", "final", "truth"] = "final",
    format: Literal["json", "csv", "bvh", "trc", "c3d", "gltf"] = "json",
) -> Response:
    record = with_files(store, sequence_id)
    path = store.skeleton_file(sequence_id, stage)
    if path is None:
        if record.status in PENDING:
            pending = SkeletonPending(
                sequence_id=sequence_id,
                status=record.status,
                stage=stage,
                progress={k: StageProgress(**v) for k, v in record.progress.items()},
                message=record.message or f"the {stage} skeleton is not ready yet",
            )
            return JSONResponse(pending.model_dump(mode="json"), status.HTTP_202_ACCEPTED)
        if record.status is SequenceStatus.FAILED:
            raise HTTPException(status.HTTP_409_CONFLICT, f"processing failed: {record.message}")
        available = ", ".join(record.skeleton_stages) or "none"
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            f"sequence {sequence_id} has no {stage} skeleton; stages available: {available}",
        )
    data = path.read_bytes()
    if format == "json":
        # the file was validated when stored, so it is served as it is (fast for long takes)
        return Response(data, media_type="application/json")
    exporter = get_format(format)
    filename = f"{sequence_id}-{stage}{exporter.suffix}"
    try:
        doc = json.loads(data)
        content = exporter.export(
            SkeletonSequence.from_dict(doc),
            ExportOptions(filename=filename),
            read_provenance(doc),
        )
    except (ExportError, SkeletonFormatError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"the {stage} skeleton cannot be written as {format}: {exc}"
        ) from None
    return Response(
        content,
        media_type=exporter.media_type,
        headers={"Content-Disposition": f'attachment; filename="{filename}"'},
    )


@router.get(
    "/{sequence_id}/frames/{frame_index}/mesh",
    dependencies=[ReadAuth],
    response_class=Response,
    responses={
        200: {
            "content": {
                "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}
            },
            "description": "Binary PLY, world metres, +z up.",
        },
        **error_responses(401, 403, 404, 422),
    },
    summary="The mesh of one frame (PLY)",
)
def get_frame_mesh(sequence_id: SequenceId, frame_index: FrameIndex, store: StoreDep) -> Response:
    with_files(store, sequence_id)
    path = store.files.frame_mesh(sequence_id, frame_index)
    if path is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            f"no mesh for frame {frame_index} of {sequence_id} "
            "(not processed yet, or no such frame)",
        )
    return Response(
        path.read_bytes(),
        media_type="application/octet-stream",
        headers={"Content-Disposition": f'inline; filename="{frame_index:06d}.ply"'},
    )


def _png_of(path: os.PathLike[str]) -> bytes:
    path_str = os.fspath(path)
    if path_str.endswith(".png"):
        with open(path_str, "rb") as fh:
            return fh.read()
    if path_str.endswith(".npy"):
        try:  # memory-mapped: a header that lies about the shape costs nothing
            image = np.load(path_str, mmap_mode="r", allow_pickle=False)
        except (ValueError, OSError, EOFError):
            raise HTTPException(
                status.HTTP_409_CONFLICT, "the stored image cannot be read"
            ) from None
        if image.dtype != np.uint8 or image.ndim not in (2, 3) or image.size > MAX_IMAGE_VALUES:
            raise HTTPException(
                status.HTTP_409_CONFLICT, "the stored image is not a uint8 (H, W[, 3]) image"
            )
    else:
        bgr = cv2.imread(path_str, cv2.IMREAD_UNCHANGED)
        if bgr is None:
            raise HTTPException(status.HTTP_404_NOT_FOUND, "the stored image cannot be read")
        image = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) if bgr.ndim == 3 else bgr
    return encode_png(np.ascontiguousarray(image, dtype=np.uint8))


@router.get(
    "/{sequence_id}/frames/{frame_index}/images/{camera_id}",
    dependencies=[ReadAuth],
    response_class=Response,
    responses={
        200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}}},
        **error_responses(401, 403, 404, 422),
    },
    summary="One camera's image of one frame set (PNG)",
)
def get_frame_image(
    sequence_id: SequenceId, frame_index: FrameIndex, camera_id: CameraId, store: StoreDep
) -> Response:
    with_files(store, sequence_id)
    path = store.files.frame_image(sequence_id, frame_index, camera_id)
    if path is None:
        reason = (
            "was missing in that frame set"
            if camera_id in store.missing_cameras(sequence_id, frame_index)
            else "has no image there (no such frame or camera)"
        )
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            f"camera {camera_id} {reason} in frame {frame_index} of {sequence_id}",
        )
    return Response(_png_of(path), media_type="image/png")


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=ImportAccepted,
    dependencies=[WriteAuth],
    openapi_extra={
        "requestBody": {
            "required": True,
            "description": "A tar (optionally gz/bz2/xz) or zip archive of a recorded capture "
            "directory, or of a mesh sequence (.ply/.obj per frame, in name order).",
            "content": {
                "application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
            },
        }
    },
    responses=error_responses(401, 403, 413, 415, 422),
    summary="Import a capture directory or a mesh sequence uploaded as an archive",
)
async def import_sequence(
    request: Request,
    store: StoreDep,
    pipeline: PipelineDep,
    settings: SettingsDep,
    fps: Annotated[
        float, Query(ge=MIN_FPS, le=1000, allow_inf_nan=False, description="Mesh sequences only.")
    ] = 30.0,
    up: Annotated[Up, Query(description="Mesh sequences: the up axis of the files.")] = "z",
    units: Annotated[Units, Query(description="Mesh sequences: the files' units.")] = "m",
    action: Annotated[str, Query(max_length=64, pattern=r"^[A-Za-z0-9_.-]*$")] = "",
) -> ImportAccepted:
    limit = settings.max_upload_bytes
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise HTTPException(
            status.HTTP_413_CONTENT_TOO_LARGE,
            f"the upload is larger than the limit of {limit / 2**20:.0f} MiB",
        )
    work = store.files.new_tmp_dir("import-")
    try:
        archive = work / "upload"
        try:
            await receive_upload(request.stream(), archive, limit)
        except UploadTooLargeError as exc:
            raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE, str(exc)) from None
        except UploadRejectedError as exc:
            raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from None
        except ClientDisconnect:
            raise HTTPException(
                status.HTTP_422_UNPROCESSABLE_CONTENT, "the upload was cut off; send it again"
            ) from None
        try:
            limits = ImportLimits(
                seconds=settings.import_timeout_s,
                memory_bytes=int(settings.import_memory_mb * 2**20),
            )
            record = await run_in_threadpool(
                _import_archive, archive, work, store, limits, fps, up, units, action
            )
        except NotAnArchiveError as exc:
            raise HTTPException(status.HTTP_415_UNSUPPORTED_MEDIA_TYPE, str(exc)) from None
        except UploadRejectedError as exc:
            raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from None
    finally:
        remove_tree(work)
    await run_in_threadpool(pipeline.submit, record.id)
    record = store.get(record.id)
    return ImportAccepted(
        sequence_id=record.id,
        kind=record.kind,
        status=record.status,
        frames=record.frames_captured,
        fps=record.fps,
    )


@contextlib.contextmanager
def _discard_on_failure(store: SequenceStore, sequence_id: str) -> Iterator[None]:
    """An import that fails after its row was made leaves no row (or files) behind."""
    try:
        yield
    except BaseException:
        store.discard(sequence_id)
        raise


def _import_archive(
    archive: os.PathLike[str],
    work: os.PathLike[str],
    store: SequenceStore,
    limits: ImportLimits,
    fps: float,
    up: Up,
    units: Units,
    action: str,
) -> SequenceRecord:
    from pathlib import Path as FsPath

    prepared = prepare_in_sandbox(FsPath(archive), FsPath(work), up, units, limits)
    if prepared.kind == "capture":
        record = store.create(
            kind=SequenceKind.IMPORTED_CAPTURE,
            status=SequenceStatus.CAPTURED,
            fps=prepared.fps or fps,
            frames_planned=prepared.n_frames,
            action=action or prepared.action,
            notes="imported capture",
        )
        target = store.files.capture_dir(record.id)
    else:
        record = store.create(
            kind=SequenceKind.IMPORTED_MESHES,
            status=SequenceStatus.CAPTURED,
            fps=fps,
            frames_planned=prepared.n_frames,
            action=action,
            notes="imported mesh sequence",
        )
        target = store.files.mesh_dir(record.id)
    with _discard_on_failure(store, record.id):
        os.replace(prepared.root, target)
        store.set_frames_captured(record.id, prepared.n_frames)
    return store.get(record.id)
