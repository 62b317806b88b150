"""What each backend sees on this machine, for ``stc rig list``.

Each backend is asked in turn; one whose SDK or producer is missing reports why in its
:class:`BackendScan` instead of failing the listing.  Backends are imported only here,
inside the functions, so listing never loads an SDK the caller did not ask for.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers.base import DeviceInfo

__all__ = ["BACKEND_NAMES", "BackendScan", "DeviceInfo", "DiscoveryOptions", "scan_backends"]

# libusb must be loaded before pypylon: once pylon's own USB stack is in the process,
# pyusb's libusb-1.0 backend fails to initialise (seen with pypylon 26.10)
BACKEND_NAMES: tuple[str, ...] = ("trigger-box", "pylon", "genicam", "v4l2")


@dataclass(frozen=True)
class BackendScan:
    backend: str
    devices: tuple[DeviceInfo, ...]
    error: str | None = None
    """Why the backend could not list devices (SDK missing, no producer, no backend)."""


@dataclass(frozen=True)
class DiscoveryOptions:
    """gentl_cti : GenTL producers to ask (default: the ``STC_GENTL_CTI`` setting)
    usb_backend : pyusb backend object for trigger boxes (None: libusb-1.0)
    pylon_emulated_cameras : > 0 lists that many emulated Basler cameras too
    """

    gentl_cti: tuple[Path, ...] = ()
    usb_backend: Any = None
    pylon_emulated_cameras: int = 0


def _scan_pylon(options: DiscoveryOptions) -> list[DeviceInfo]:
    from drivers.pylon import devices

    if options.pylon_emulated_cameras:
        devices.enable_emulator(options.pylon_emulated_cameras)
    return devices.list_pylon_devices()


def _scan_genicam(options: DiscoveryOptions) -> list[DeviceInfo]:
    from drivers.genicam.devices import list_gentl_devices

    return list_gentl_devices(options.gentl_cti or None)


def _scan_v4l2(options: DiscoveryOptions) -> list[DeviceInfo]:
    from drivers.v4l2.devices import list_v4l2_devices

    return list_v4l2_devices()


def _scan_trigger_boxes(options: DiscoveryOptions) -> list[DeviceInfo]:
    from drivers.trigger.usb_box import list_trigger_boxes

    return list_trigger_boxes(backend=options.usb_backend)


_SCANNERS: dict[str, Callable[[DiscoveryOptions], list[DeviceInfo]]] = {
    "pylon": _scan_pylon,
    "genicam": _scan_genicam,
    "v4l2": _scan_v4l2,
    "trigger-box": _scan_trigger_boxes,
}


def scan_backends(
    backends: Sequence[str] = BACKEND_NAMES, options: DiscoveryOptions | None = None
) -> list[BackendScan]:
    """Ask each backend what it sees; errors are reported per backend, never raised."""
    options = options or DiscoveryOptions()
    scans = []
    for name in backends:
        scanner = _SCANNERS.get(name)
        if scanner is None:
            raise ValueError(f"unknown backend {name!r}; choose from {', '.join(BACKEND_NAMES)}")
        try:
            scans.append(BackendScan(name, tuple(scanner(options))))
        except Exception as exc:  # an SDK failing to load must not hide the other backends
            scans.append(BackendScan(name, (), f"{type(exc).__name__}: {exc}"))
    return scans


def list_devices(
    backends: Sequence[str] = BACKEND_NAMES, options: DiscoveryOptions | None = None
) -> list[DeviceInfo]:
    """Every device every backend sees (backends that fail contribute none)."""
    return [d for scan in scan_backends(backends, options) for d in scan.devices]
