"""V4L2 capture devices on this machine, for ``stc rig list``."""

from __future__ import annotations

import os
from pathlib import Path

from drivers.base import DeviceInfo
from drivers.v4l2 import ioctl

DEV = Path("/dev")
BY_ID = Path("/dev/v4l/by-id")


def _stable_names() -> dict[Path, str]:
    """/dev/videoN -> its /dev/v4l/by-id name (carries the USB serial number)."""
    if not BY_ID.is_dir():
        return {}
    return {link.resolve(): link.name for link in BY_ID.iterdir()}


def list_v4l2_devices(dev: Path = DEV) -> list[DeviceInfo]:
    """Every /dev/video* that is a capture device (metadata nodes are left out)."""
    names = _stable_names()
    out = []
    for node in sorted(dev.glob("video*")):
        try:
            fd = ioctl.open_device(node)
        except PermissionError:
            out.append(
                DeviceInfo(
                    "v4l2", str(node), "?", name=str(node), transport="v4l2", accessible=False
                )
            )
            continue
        except OSError:
            continue
        try:
            capability = ioctl.query_capability(fd)
        except OSError:
            continue
        finally:
            os.close(fd)
        if not capability.can_capture:
            continue
        out.append(
            DeviceInfo(
                backend="v4l2",
                serial=names.get(node.resolve(), str(node)),
                model=capability.card,
                vendor=capability.driver,
                name=f"{node} ({capability.bus_info})",
                transport="v4l2",
            )
        )
    return out
