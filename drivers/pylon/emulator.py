"""The Basler camera emulator that ships in the pypylon wheel (no hardware needed).

pylon's emulator transport layer presents ``PYLON_CAMEMU`` devices (serials
``0815-0000``, ``0815-0001``, ...).  It reads the variable at every device enumeration,
so :func:`present_emulated_cameras` may run before or after ``import pypylon``, as long
as it runs before the enumeration that must see the devices.

Emulator facts the backend relies on (pypylon 26.x):

- no device clock: result timestamps are 0, so the backend stamps frames on the host;
- ``TestImageSelector = Off`` + ``ImageFileMode = On`` + ``ImageFilename = <folder>``
  serves the folder's image files in name order, cycling; each must match the current
  Width, Height and PixelFormat;
- a trigger that arrives while the device is still busy with the previous frame is lost,
  as on a real camera;
- ``FirePnPCallbackValue`` / ``FirePnPCallback`` make the device report itself removed,
  which pylon turns into its device-removal callback (:func:`simulate_removal`).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from drivers.pylon.camera import PylonCamera

ENV_VAR = "PYLON_CAMEMU"
SERIAL_PREFIX = "0815-"
DEVICE_CLASS = "BaslerCamEmu"


def emulator_serial(index: int) -> str:
    """Serial number of the ``index``-th emulated camera: 0 -> ``"0815-0000"``."""
    return f"{SERIAL_PREFIX}{index:04d}"


def is_emulator_serial(serial: str) -> bool:
    return serial.startswith(SERIAL_PREFIX)


def present_emulated_cameras(count: int) -> None:
    """Make pylon's emulator present at least ``count`` devices from the next enumeration.

    Only ever raises the count: another part of the process may already use more.
    """
    if count < 0:
        raise ValueError("count must be >= 0")
    try:
        current = int(os.environ.get(ENV_VAR, "0"))
    except ValueError:
        current = 0
    if count > current:
        os.environ[ENV_VAR] = str(count)


def simulate_removal(camera: PylonCamera) -> None:
    """Make an emulated device report itself unplugged (the removal a real cable pull causes).

    The camera sees it through pylon's removal callback; its next grab raises
    :class:`drivers.base.CameraDisconnectedError`.  Emulated devices only.
    """
    device = camera.instant_camera
    if device is None or not camera.is_emulated:
        raise ValueError(
            f"camera {camera.camera_id}: removal can be simulated on an open emulated camera only"
        )
    device.GetNodeMap().GetNode("FirePnPCallbackValue").SetValue(1)
