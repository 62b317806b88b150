"""GenTL producers (.cti files): where they come from and one shared Harvester per producer.

The producer is a setting, ``STC_GENTL_CTI`` (one path, or several separated by ``:``),
or ``GenTLOptions.cti``.  Vendors install theirs with their SDK (Basler:
``/opt/pylon/lib/gentlproducer/gtl/ProducerGEV.cti``; Teledyne, Allied Vision, IDS,
Baumer ship their own); ``GENICAM_GENTL64_PATH`` lists the folders they live in.

:func:`bundled_simulator_cti` returns the ``viky.cti`` simulator that the ``genicam``
wheel ships: a producer with three free-running virtual cameras, for tests only.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic_settings import BaseSettings, SettingsConfigDict

from drivers.genicam.sdk import swig_import_guard
from drivers.registry import BackendUnavailableError


class GenTLSettings(BaseSettings):
    """``STC_GENTL_CTI``: the GenTL producer(s) the genicam backend loads, ``:``-separated."""

    model_config = SettingsConfigDict(env_prefix="STC_", env_file=".env", extra="ignore")

    gentl_cti: str = ""

    @property
    def producers(self) -> tuple[Path, ...]:
        return tuple(Path(p) for p in self.gentl_cti.split(":") if p)


class ProducerNotConfiguredError(BackendUnavailableError):
    """No GenTL producer was named, or the named file is not there."""


def bundled_simulator_cti() -> Path:
    """The GenTL simulator producer inside the ``genicam`` wheel (tests and demos only)."""
    try:
        with swig_import_guard():
            import genicam
    except ImportError as exc:
        raise BackendUnavailableError(
            f"the genicam backend needs the 'genicam' and 'harvesters' packages ({exc}); "
            "pip install genicam harvesters"
        ) from exc
    path = Path(genicam.__file__).resolve().parent / "viky.cti"
    if not path.is_file():
        raise ProducerNotConfiguredError(f"the genicam wheel at {path.parent} has no viky.cti")
    return path


def resolve_producers(cti: Path | tuple[Path, ...] | None) -> tuple[Path, ...]:
    """The producers to load: ``cti`` when given, else the ``STC_GENTL_CTI`` setting."""
    if isinstance(cti, Path):
        paths: tuple[Path, ...] = (cti,)
    elif cti:
        paths = tuple(cti)
    else:
        paths = GenTLSettings().producers
    if not paths:
        raise ProducerNotConfiguredError(
            "no GenTL producer configured: set STC_GENTL_CTI to your camera vendor's .cti "
            "file (e.g. /opt/pylon/lib/gentlproducer/gtl/ProducerGEV.cti), or give it on "
            "the command line: stc rig list --cti FILE"
        )
    for path in paths:
        if not path.is_file():
            raise ProducerNotConfiguredError(
                f"GenTL producer {path} does not exist; check STC_GENTL_CTI (install the "
                "vendor SDK that provides it)"
            )
    return paths


@dataclass
class _Entry:
    harvester: Any
    users: int


_LOCK = threading.Lock()
_HARVESTERS: dict[tuple[Path, ...], _Entry] = {}


def acquire_harvester(producers: tuple[Path, ...]) -> Any:
    """The process-wide ``harvesters.core.Harvester`` for these producers (refcounted).

    A producer library is loaded once per process; every camera on it shares the
    Harvester, and :func:`release_harvester` resets it when the last one closes.
    """
    key = tuple(p.resolve() for p in producers)
    with _LOCK:
        entry = _HARVESTERS.get(key)
        if entry is None:
            try:
                with swig_import_guard():
                    from harvesters.core import Harvester
            except ImportError as exc:
                raise BackendUnavailableError(
                    f"the genicam backend needs harvesters ({exc}); pip install harvesters"
                ) from exc
            harvester = Harvester()
            for path in key:
                harvester.add_file(str(path), check_existence=True, check_validity=True)
            harvester.update()
            entry = _Entry(harvester, 0)
            _HARVESTERS[key] = entry
        entry.users += 1
        return entry.harvester


def release_harvester(harvester: Any) -> None:
    with _LOCK:
        for key, entry in list(_HARVESTERS.items()):
            if entry.harvester is harvester:
                entry.users -= 1
                if entry.users <= 0:
                    del _HARVESTERS[key]
                    harvester.reset()
                return
