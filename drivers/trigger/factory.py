"""The rig YAML's ``trigger:`` block -> a trigger source.

``source`` and ``device`` (see ``rig_config/studio-50-pylon.example.yaml``):

- ``software``: :class:`SoftwareFanOutTrigger`; ``device`` unused.
- ``usb``: the STC USB trigger box; ``device`` is ``"vid:pid"`` or ``"vid:pid:serial"``
  (hex, as ``lsusb`` prints), default ``1209:0001``.
- ``action``: GigE action commands; ``device`` is
  ``"device_key:group_key:group_mask@broadcast_address"``, e.g.
  ``"0x1:0x1:0xffffffff@192.168.10.255"`` (the camera NIC's broadcast address).
- ``hardware``: an external pulse source the rig does not control (a signal generator, a
  master camera's output); cameras are armed HARDWARE and ``fire`` only counts.
"""

from __future__ import annotations

from typing import Any

from drivers.base import Trigger, TriggerMode
from drivers.config import TriggerConfig
from drivers.trigger.action import (
    ActionCommandSender,
    ActionCommandTrigger,
    parse_action_device,
)
from drivers.trigger.software import SoftwareFanOutTrigger
from drivers.trigger.usb_box import BoxIdentity, UsbTriggerBox, UsbTriggerBoxTrigger

__all__ = ["ExternalTrigger", "create_trigger", "parse_action_device"]


class ExternalTrigger(Trigger):
    """Pulses come from outside the rig; ``fire`` marks where the rig expects one."""

    camera_mode = TriggerMode.HARDWARE

    def _do_fire(self, index: int) -> None:
        return None


def create_trigger(
    config: TriggerConfig, *, n_cameras: int = 0, usb_backend: Any = None
) -> Trigger:
    """Build the trigger a rig config names.

    n_cameras : with ``action``, how many acknowledgements to wait for per command
                (0: send without asking for them)
    usb_backend : a pyusb backend object for ``usb`` (None: libusb-1.0)
    """
    if config.source == "software":
        return SoftwareFanOutTrigger()
    if config.source == "usb":
        box = UsbTriggerBox.find(BoxIdentity.parse(config.device), backend=usb_backend)
        return UsbTriggerBoxTrigger(box, config.fps)
    if config.source == "action":
        keys, address = parse_action_device(config.device)
        return ActionCommandTrigger(keys, ActionCommandSender(address), expected_acks=n_cameras)
    return ExternalTrigger()
