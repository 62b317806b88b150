"""The service's long-lived parts and the typed dependencies routers use to reach them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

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


def get_settings_dep(state: StateDep) -> Settings:
    return state.settings


def get_store(state: StateDep) -> SequenceStore:
    return state.store


def get_rig_holder(state: StateDep) -> RigHolder:
    return state.rig


def get_rig(state: StateDep) -> Rig:
    return state.rig.rig


def get_bus(state: StateDep) -> EventBus:
    return state.bus


def get_captures(state: StateDep) -> CaptureController:
    return state.captures


def get_pipeline(state: StateDep) -> ProcessingPipeline:
    return state.pipeline


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
StoreDep = Annotated[SequenceStore, Depends(get_store)]
RigHolderDep = Annotated[RigHolder, Depends(get_rig_holder)]
RigDep = Annotated[Rig, Depends(get_rig)]
BusDep = Annotated[EventBus, Depends(get_bus)]
CapturesDep = Annotated[CaptureController, Depends(get_captures)]
PipelineDep = Annotated[ProcessingPipeline, Depends(get_pipeline)]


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
