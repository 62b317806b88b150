"""GenTL devices the configured producers see, for ``stc rig list``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from drivers.base import DeviceInfo
from drivers.genicam import producer


def _attribute(info: Any, name: str) -> str:
    try:
        value = getattr(info, name)
    except Exception:  # the producer may not support this query ("not available")
        return ""
    return "" if value is None else str(value)


def list_gentl_devices(cti: tuple[Path, ...] | None = None) -> list[DeviceInfo]:
    """Devices of the producers ``cti`` (default: the ``STC_GENTL_CTI`` setting)."""
    producers = producer.resolve_producers(cti)
    harvester = producer.acquire_harvester(producers)
    try:
        harvester.update()
        return [
            DeviceInfo(
                backend="genicam",
                serial=_attribute(info, "serial_number"),
                model=_attribute(info, "model"),
                vendor=_attribute(info, "vendor"),
                name=_attribute(info, "display_name"),
                transport=_attribute(info, "tl_type"),
                accessible=_attribute(info, "access_status") in ("", "1"),
            )
            for info in harvester.device_info_list
        ]
    finally:
        producer.release_harvester(harvester)
