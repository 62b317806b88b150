"""Finding Basler devices: pypylon import, lookup by serial, enumeration for ``stc rig list``."""

from __future__ import annotations

import threading
import time
from types import ModuleType
from typing import Any

from drivers.base import DeviceInfo
from drivers.genicam.sdk import swig_import_guard
from drivers.pylon.emulator import is_emulator_serial, present_emulated_cameras
from drivers.registry import BackendUnavailableError


def import_pypylon() -> tuple[ModuleType, ModuleType]:
    """``(pylon, genicam)`` from pypylon, or an error that says how to install it."""
    try:
        with swig_import_guard():
            from pypylon import genicam, pylon
    except ImportError as exc:
        raise BackendUnavailableError(
            f"the pylon backend needs pypylon ({exc}); install it with 'pip install pypylon' "
            "(the wheel bundles the pylon runtime and its camera emulator)"
        ) from exc
    return pylon, genicam


def enable_emulator(count: int) -> None:
    """Present ``count`` emulated devices from the next enumeration on."""
    present_emulated_cameras(count)


def enumerate_devices() -> list[Any]:
    """Every pylon ``DeviceInfo`` visible now (all transport layers, emulator included)."""
    pylon, _ = import_pypylon()
    return list(pylon.TlFactory.GetInstance().EnumerateDevices())


_CACHE_MAX_AGE_S = 2.0
_cache_lock = threading.Lock()
_cache: tuple[float, dict[str, Any]] = (0.0, {})


def find_device(serial: str) -> Any | None:
    """The pylon ``DeviceInfo`` with this serial number, or None.

    One enumeration costs ~0.25 s however many devices there are, so a rig opening 50
    cameras shares one: the result is reused for a short while, and a serial missing from
    it triggers a fresh enumeration before the answer is "not found".
    """
    global _cache
    with _cache_lock:
        taken, by_serial = _cache
        if serial in by_serial and time.monotonic() - taken < _CACHE_MAX_AGE_S:
            return by_serial[serial]
        found = enumerate_devices()
        _cache = (time.monotonic(), {d.GetSerialNumber(): d for d in found})
        return _cache[1].get(serial)


def not_found_message(serial: str) -> str:
    seen = [d.GetSerialNumber() for d in enumerate_devices()]
    shown = ", ".join(seen[:10]) + (f" and {len(seen) - 10} more" if len(seen) > 10 else "")
    hint = (
        "for pylon's camera emulator set PylonOptions(emulated_cameras=N) or PYLON_CAMEMU=N"
        if is_emulator_serial(serial)
        else "check the cable, power and (GigE) that the camera's IP is on the NIC's subnet "
        "(pylon IP Configurator); 'stc rig list' shows what pylon sees"
    )
    return f"no pylon device with serial {serial}; pylon sees {shown or 'none'}; {hint}"


def list_pylon_devices() -> list[DeviceInfo]:
    """What pylon sees, for ``stc rig list``."""
    pylon, _ = import_pypylon()
    factory = pylon.TlFactory.GetInstance()
    out = []
    for info in enumerate_devices():
        out.append(
            DeviceInfo(
                backend="pylon",
                serial=info.GetSerialNumber(),
                model=info.GetModelName(),
                vendor=info.GetVendorName(),
                name=info.GetFriendlyName(),
                transport=info.GetDeviceClass(),
                accessible=bool(factory.IsDeviceAccessible(info)),
            )
        )
    return out
