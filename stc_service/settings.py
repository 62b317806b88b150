"""Service settings: ``STC_*`` environment variables, or the same names in a ``.env`` file.

Nothing is read at import time; call :func:`get_settings` (cached) or build
``Settings(...)`` explicitly (tests, ``stc serve`` overrides).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

REPO_ROOT = Path(__file__).resolve().parents[1]
"""Where ``rig_config/`` lives in a source checkout (the parent of the ``stc_service`` package)."""

DEFAULT_RIG = Path("rig_config/sim-50.yaml")


class Settings(BaseSettings):
    """Everything the service reads from its environment."""

    model_config = SettingsConfigDict(
        env_prefix="STC_", env_file=".env", env_file_encoding="utf-8", extra="ignore"
    )

    data_dir: Path = Field(
        default=Path("stc-data"), description="Store root: database and sequences."
    )
    database_url: str = Field(
        default="", description="SQLAlchemy URL; empty = SQLite file stc.sqlite3 inside data_dir."
    )
    rig: Path = Field(
        default=DEFAULT_RIG,
        description="Rig YAML; a relative path that does not exist from the working "
        "directory is looked up in the source checkout.",
    )
    render_scale: float = Field(
        default=0.25, gt=0, le=4, description="Resolution scale of the rig."
    )
    api_token: SecretStr | None = Field(
        default=None,
        description="Bearer token required for POST and DELETE (and GETs if protect_reads).",
    )
    protect_reads: bool = Field(
        default=False, description="Require the token for GET requests too."
    )
    dask_scheduler: str = Field(
        default="", description="tcp://host:8786; empty = embedded cluster."
    )
    dask_dashboard: bool = Field(
        default=False,
        description="Start the embedded cluster's dashboard (on 127.0.0.1; it has no login).",
    )
    workers: int = Field(
        default=2, ge=1, le=256, description="Workers of the embedded cluster (one per core)."
    )
    max_upload_mb: float = Field(
        default=512.0, gt=0, description="Largest accepted archive upload."
    )
    import_timeout_s: float = Field(
        default=300.0, gt=0, description="Longest an archive may take to unpack and check."
    )
    import_memory_mb: float = Field(
        default=4096.0, ge=256, description="Address space of the process that checks it."
    )
    max_capture_frames: int = Field(default=36_000, gt=0, description="Longest capture accepted.")
    strict_views: bool = Field(
        default=False,
        description="An unusable camera image fails its frame (default: the view is dropped "
        "like a missing one and recorded in the frame's problems).",
    )
    reconstruction: Literal["reference", "fast"] = Field(
        default="reference",
        description="The per-frame reconstruction: 'reference' (the method's Poisson mesh and "
        "the refinement) or 'fast' (coarse-to-fine silhouettes, marching cubes, no "
        "refinement; docs/performance.md), the path for 0.5-scale and full-resolution rigs.",
    )
    capture_format: Literal["png", "npy"] = Field(
        default="png",
        description="Image files a take records: 'png' (lossless, compressed; encoding costs "
        "the host about 3 ms per 256x136 view and tens of ms at full resolution) or 'npy' "
        "(raw arrays: no encoding, ~10x faster to read back; docs/performance.md), for "
        "rigs whose rate the PNG encoder cannot keep.",
    )
    live_preview: bool = Field(
        default=True,
        description="While a take records, turn its newest frame set into a quick skeleton "
        "(a separate low-priority process; GET /rig/preview, the 'preview' event).",
    )
    preview_width: int = Field(
        default=512,
        ge=32,
        le=4096,
        description="Image width the live preview works at (512 separates arms held at the "
        "sides; 256 previews about three times as often, with arms fused to the trunk: "
        "docs/preview.md).",
    )
    preview_workers: int = Field(
        default=2,
        ge=1,
        le=16,
        description="Processes of the live preview, each previewing the newest frame set "
        "when it is free (two reach about twice one's rate where the capture leaves the "
        "CPU: docs/preview.md).",
    )
    preview_nice: int = Field(
        default=19,
        ge=0,
        le=19,
        description="Niceness of the live preview's process (19: it gets only the CPU the "
        "capture leaves; lower it where other jobs share the host).",
    )
    allow_open_bind: bool = Field(
        default=False,
        description="Serve on a non-loopback address without STC_API_TOKEN (refused otherwise).",
    )
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)

    @field_validator("api_token")
    @classmethod
    def _empty_token_is_none(cls, value: SecretStr | None) -> SecretStr | None:
        if value is not None and not value.get_secret_value():
            return None
        return value

    @model_validator(mode="after")
    def _resolve_paths(self) -> Settings:
        self.data_dir = self.data_dir.expanduser().resolve()
        rig = self.rig.expanduser()
        if not rig.is_absolute() and not rig.exists() and (REPO_ROOT / rig).exists():
            rig = REPO_ROOT / rig
        self.rig = rig.resolve()
        if not self.database_url:
            self.database_url = f"sqlite:///{self.data_dir / 'stc.sqlite3'}"
        return self

    @property
    def max_upload_bytes(self) -> int:
        return int(self.max_upload_mb * 1024 * 1024)


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process-wide settings, read once from the environment and ``.env``."""
    return Settings()
