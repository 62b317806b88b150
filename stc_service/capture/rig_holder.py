"""The service's rig: opened in the lifespan, prepared for each take.

On the simulated rig ``action`` picks the motion the body performs; on a real rig it is
only a label. Either way a take calls ``Rig.prepare_take(action)``: the rig stays open.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from drivers.base import CameraError
from drivers.config import RigConfig
from drivers.registry import BackendUnavailableError, RigOptions
from drivers.rig import Rig
from stc_service.capture.plan import UnknownActionError, check_action, simulated_actions

RigFactory = Callable[[RigConfig, RigOptions], Rig]
__all__ = ["RigFactory", "RigHolder", "UnknownActionError", "simulated_actions"]
log = logging.getLogger(__name__)


def _default_factory(config: RigConfig, options: RigOptions) -> Rig:
    return Rig.from_config(config, options)


class RigHolder:
    """Owns the open :class:`Rig`; ``rig`` is the current one."""

    def __init__(
        self,
        config: RigConfig,
        options: RigOptions | None = None,
        factory: RigFactory = _default_factory,
    ) -> None:
        self.config = config
        self.options = options or RigOptions()
        self._factory = factory
        self._lock = threading.Lock()
        self._rig: Rig | None = None
        self._action: str | None = None
        self.open_error: str | None = None
        """Why the rig (or a camera of it) could not be opened at start-up."""

    @property
    def simulated(self) -> bool:
        return all(c.backend == "sim" for c in self.config.cameras)

    @property
    def rig(self) -> Rig:
        if self._rig is None:
            raise RuntimeError("the rig is not open (the service is starting or stopping)")
        return self._rig

    @property
    def is_open(self) -> bool:
        return self._rig is not None

    def open(self) -> None:
        """Build and open the rig. A backend that cannot be loaded leaves no rig (the service
        runs degraded and refuses captures); cameras that fail to open are retried by each
        capture, which records them as missing if they stay away."""
        with self._lock:
            if self._rig is not None:
                return
            try:
                rig = self._factory(self.config, self.options)
            except (BackendUnavailableError, CameraError, ValueError) as exc:
                self.open_error = str(exc)
                log.error("the rig cannot be built: %s", exc)
                return
            try:
                rig.open()
            except CameraError as exc:
                self.open_error = str(exc)
                log.error("not every camera opened (captures retry them): %s", exc)
            self._rig = rig

    def close(self) -> None:
        with self._lock:
            if self._rig is not None:
                self._rig.close()
                self._rig = None

    def current_action(self) -> str | None:
        """The motion the simulated rig performs now (None on a real rig)."""
        if not self.simulated:
            return None
        if self._action is not None:
            return self._action
        sim = self.options.backend_options.get("sim")
        if sim is None:
            from drivers.sim.scene import SimOptions

            sim = SimOptions.model_validate({})
        return str(sim.action)

    def validate_action(self, action: str) -> None:
        """Raise :class:`UnknownActionError` when a simulated rig cannot perform ``action``."""
        check_action(action, simulated=self.simulated)

    def prepare(self, action: str) -> Rig:
        """The rig ready to record ``action`` (called by the capture thread only): each
        camera's ``prepare_take`` (the simulator sets its motion; real cameras do nothing)."""
        rig = self.rig
        with self._lock:
            rig.prepare_take(action)
            if self.simulated:
                self._action = action
        return rig
