"""The service's long-lived parts and the typed dependencies routers use to reach them."""

from __future__ import annotations

import operator
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from drivers.rig import Rig
from stc_service.api.events import EventBus
from stc_service.api.metrics import RequestCounter
from stc_service.api.pipeline import ProcessingPipeline
from stc_service.api.security import check_token, read_token
from stc_service.api.thumbnails import ThumbnailCache
from stc_service.capture.controller import CaptureController
from stc_service.capture.rig_holder import RigHolder
from stc_service.settings import Settings
from stc_service.store import SequenceStore


@dataclass
class ServiceState:
    settings: Settings
    store: SequenceStore
    rig: RigHolder
    bus: EventBus
    pipeline: ProcessingPipeline
    captures: CaptureController
    thumbnails: ThumbnailCache
    requests: RequestCounter


def get_state(request: Request) -> ServiceState:
    state: ServiceState = request.app.state.service
    return state


StateDep = Annotated[ServiceState, Depends(get_state)]


def _part_of_state(path: str) -> Any:
    """A dependency that hands a route the part of the service state at ``path``
    (``"rig.rig"``: the open rig, looked up per request as the holder may reopen it)."""
    get = operator.attrgetter(path)

    def part(state: StateDep) -> Any:
        return get(state)

    return Depends(part)


SettingsDep = Annotated[Settings, _part_of_state("settings")]
StoreDep = Annotated[SequenceStore, _part_of_state("store")]
RigHolderDep = Annotated[RigHolder, _part_of_state("rig")]
RigDep = Annotated[Rig, _part_of_state("rig.rig")]
BusDep = Annotated[EventBus, _part_of_state("bus")]
CapturesDep = Annotated[CaptureController, _part_of_state("captures")]
PipelineDep = Annotated[ProcessingPipeline, _part_of_state("pipeline")]


def _expected_token(settings: Settings) -> str | None:
    return settings.api_token.get_secret_value() if settings.api_token else None


BEARER = HTTPBearer(auto_error=False, description="STC_API_TOKEN, for POST and DELETE")


def require_write_token(
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(BEARER)],
) -> None:
    """POST and DELETE: the Bearer token (when one is configured)."""
    presented = credentials.credentials.strip() if credentials else None
    check_token(_expected_token(settings), presented or None)


def require_read_token(request: Request, settings: SettingsDep) -> None:
    """GET: the token (header or cookie) when ``protect_reads`` is on."""
    if settings.protect_reads:
        check_token(_expected_token(settings), read_token(request))


WriteAuth = Depends(require_write_token)
ReadAuth = Depends(require_read_token)
