"""Logging of the service: ``STC_LOG_LEVEL`` and, optionally, structured (JSON) lines.

``STC_LOG_LEVEL`` = debug | info (default) | warning | error | critical;
``STC_LOG_FORMAT`` = text (default) | json. With json every record is one line, a JSON
object with ``time`` (UTC, ISO 8601), ``level``, ``logger``, ``message`` and, where there is
one, ``exception`` (the formatted traceback) — what log collectors ingest without a parser.
``logging_config`` is a ``logging.config.dictConfig`` document for the service's and
uvicorn's loggers (``uvicorn.run(log_config=...)``).
"""

from __future__ import annotations

import json
import logging
from datetime import datetime, timezone
from typing import Any, Literal

from pydantic_settings import BaseSettings, SettingsConfigDict

LogLevel = Literal["debug", "info", "warning", "error", "critical"]
LogFormat = Literal["text", "json"]
TEXT_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


class LogSettings(BaseSettings):
    """STC_LOG_LEVEL and STC_LOG_FORMAT (environment or .env)."""

    model_config = SettingsConfigDict(
        env_prefix="STC_", env_file=".env", env_file_encoding="utf-8", extra="ignore"
    )

    log_level: LogLevel = "info"
    log_format: LogFormat = "text"


class JsonFormatter(logging.Formatter):
    """One JSON object per record (module docstring)."""

    def format(self, record: logging.LogRecord) -> str:
        doc: dict[str, Any] = {
            "time": datetime.fromtimestamp(record.created, tz=timezone.utc).isoformat(),
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        if record.exc_info:
            doc["exception"] = self.formatException(record.exc_info)
        return json.dumps(doc, ensure_ascii=False)


def logging_config(settings: LogSettings | None = None) -> dict[str, Any]:
    """The dictConfig document: one stderr handler, the chosen format, the chosen level for
    the root, ``stc_service``, ``drivers`` and uvicorn's loggers."""
    settings = settings or LogSettings()
    level = settings.log_level.upper()
    formatter: dict[str, Any] = (
        {"()": JsonFormatter} if settings.log_format == "json" else {"format": TEXT_FORMAT}
    )
    loggers = ("stc_service", "drivers", "uvicorn", "uvicorn.error", "uvicorn.access")
    return {
        "version": 1,
        "disable_existing_loggers": False,
        "formatters": {"default": formatter},
        "handlers": {
            "stderr": {
                "class": "logging.StreamHandler",
                "formatter": "default",
                "stream": "ext://sys.stderr",
            }
        },
        "root": {"level": level, "handlers": ["stderr"]},
        "loggers": {
            name: {"level": level, "handlers": ["stderr"], "propagate": False} for name in loggers
        },
    }
