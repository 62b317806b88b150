"""Software trigger fan-out: one ``Camera.trigger()`` per armed camera per fire.

The skew between the first and the last camera is the time the loop takes (about 30 us
per pylon camera; ~1.6 ms for 50 emulated cameras, measured in tests/test_pylon.py), so a
rig that needs sub-millisecond sync uses a trigger box or action commands instead. Each
pypylon call hands the GIL back, so beside busy Python threads the loop also waits for
it once per camera: 50 emulated cameras took 3.8 ms alone, 14.5 ms beside one spinning
thread, ~10 ms (median) inside the service writing the take (``benchmarks/bench_soak.py``).
"""

from __future__ import annotations

from drivers.base import Camera, CameraError, CameraState, Trigger, TriggerMode


class SoftwareFanOutTrigger(Trigger):
    """Fires every armed camera in turn; a camera that fails is recorded, not fatal.

    ``failures`` maps camera id -> the number of fires it failed (disconnected, refused);
    ``last_error`` keeps the latest message per camera.  The rig sees the consequence as
    a missing frame in the set, so a failing camera never stops the capture.
    """

    camera_mode = TriggerMode.SOFTWARE

    def __init__(self) -> None:
        super().__init__()
        self.failures: dict[str, int] = {}
        self.last_error: dict[str, str] = {}

    def _do_arm(self, cameras: list[Camera]) -> None:
        self.failures = {}
        self.last_error = {}

    def _do_fire(self, index: int) -> None:
        for camera in self._cameras:
            if camera.state is not CameraState.ARMED:
                continue
            try:
                camera.trigger()
            except CameraError as exc:
                self.failures[camera.camera_id] = self.failures.get(camera.camera_id, 0) + 1
                self.last_error[camera.camera_id] = str(exc)
