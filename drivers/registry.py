"""Backend registry: backend name in the rig YAML -> camera factory.

Backends register themselves when their module is imported; :func:`create_camera`
imports the module named in ``_BACKEND_MODULES`` on first use, so a rig that uses only
``sim`` cameras never imports pypylon or harvesters.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from drivers.base import Camera

if TYPE_CHECKING:
    from drivers.config import CameraConfig, RigConfig


OptionsT = TypeVar("OptionsT")


@dataclass(frozen=True)
class RigOptions:
    """Backend options that are not part of the rig YAML.

    ``backend_options`` holds one typed options object per backend name (for example
    ``drivers.sim.scene.SimOptions`` under ``"sim"``); each backend documents its own.
    """

    replay_dir: Path | None = None
    backend_options: dict[str, Any] = field(default_factory=dict)

    def for_backend(self, backend: str, default: OptionsT) -> OptionsT:
        """The options given for ``backend``, else ``default``; TypeError (naming the class
        to import) when they are of another type than ``default``."""
        given = self.backend_options.get(backend, default)
        kind = type(default)
        if not isinstance(given, kind):
            raise TypeError(
                f"RigOptions.backend_options[{backend!r}] must be a "
                f"{kind.__module__}.{kind.__qualname__}, got {type(given).__name__}"
            )
        return given


CameraFactory = Callable[["CameraConfig", "RigConfig", RigOptions], Camera]
_FACTORIES: dict[str, CameraFactory] = {}
_BACKEND_MODULES = {
    "sim": "drivers.sim.camera",
    "replay": "drivers.replay.camera",
    "pylon": "drivers.pylon.camera",
    "genicam": "drivers.genicam.camera",
    "v4l2": "drivers.v4l2.camera",
}


class BackendUnavailableError(RuntimeError):
    """The backend's module or SDK cannot be loaded here."""


def register_backend(name: str, factory: CameraFactory) -> None:
    _FACTORIES[name] = factory


def create_camera(config: CameraConfig, rig: RigConfig, options: RigOptions) -> Camera:
    if config.backend not in _FACTORIES:
        module = _BACKEND_MODULES.get(config.backend)
        if module is None:
            raise BackendUnavailableError(f"camera {config.id}: unknown backend {config.backend!r}")
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise BackendUnavailableError(
                f"camera {config.id}: backend {config.backend!r} cannot be loaded ({exc}); "
                "install the project with its dependencies (pip install -e .)"
            ) from exc
    return _FACTORIES[config.backend](config, rig, options)
