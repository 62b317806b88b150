"""The USB trigger box client through pyusb's real code path, with a fake box on the bus.

``FakeBoxBackend`` is a pyusb backend object: ``usb.core.find`` enumerates it, every
``Device.ctrl_transfer`` (vendor requests and the standard GET_DESCRIPTOR string reads)
goes through pyusb into it, and it answers as the firmware does.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from drivers.config import TriggerConfig
from drivers.discovery import DiscoveryOptions, scan_backends
from drivers.trigger import box_protocol as proto
from drivers.trigger.factory import create_trigger
from drivers.trigger.fake_box import FakeBoxBackend, FakeTriggerBox
from drivers.trigger.usb_box import (
    BoxIdentity,
    TriggerBoxNotFoundError,
    TriggerBoxPermissionError,
    TriggerBoxProtocolError,
    UsbTriggerBox,
    UsbTriggerBoxTrigger,
)

REPO = Path(__file__).resolve().parent.parent


class ManualClock:
    """Nanoseconds that move only when the test says so."""

    def __init__(self) -> None:
        self.now = 1_000_000_000

    def __call__(self) -> int:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += round(seconds * 1e9)


def _box(**kwargs: object) -> tuple[UsbTriggerBox, FakeTriggerBox, FakeBoxBackend]:
    fake = FakeTriggerBox(**kwargs)  # type: ignore[arg-type]
    backend = FakeBoxBackend([fake])
    return UsbTriggerBox.find(backend=backend), fake, backend


def test_find_reads_info_and_strings_through_pyusb() -> None:
    box, fake, backend = _box(serial="TB-42", outputs=4)
    info = box.info()
    assert (info.protocol_major, info.protocol_minor, info.outputs) == (1, 0, 4)
    assert info.max_rate_mhz == 1_000_000
    assert box._device.serial_number == "TB-42"  # GET_DESCRIPTOR string via ctrl_transfer
    assert box._device.manufacturer == "STC"
    box.close()
    assert backend.open_handles == 0


def test_pulse_train_runs_at_the_set_rate_and_the_counter_follows() -> None:
    clock = ManualClock()
    box, fake, _ = _box(clock=clock)
    box.set_rate(30.0, pulse_width_us=200)
    assert (fake.rate_mhz, fake.pulse_width_us) == (30_000, 200)
    box.arm()
    assert box.status().state is proto.BoxState.ARMED
    box.fire(10)
    assert box.read_counter() == proto.PulseCounter(emitted=1, requested=10)  # first at once
    assert box.status().state is proto.BoxState.FIRING
    clock.advance(4.5 / 30)
    assert box.read_counter().emitted == 5
    clock.advance(1.0)
    assert box.read_counter() == proto.PulseCounter(emitted=10, requested=10)
    assert box.status().state is proto.BoxState.ARMED
    box.fire(0)  # continuous until STOP
    clock.advance(2.0)
    box.stop()
    assert box.read_counter().emitted == 10 + 61
    clock.advance(1.0)
    assert box.read_counter().emitted == 71  # stopped means stopped
    box.arm()
    assert box.read_counter() == proto.PulseCounter(0, 0)  # ARM clears the counter


def test_requests_the_firmware_refuses_are_protocol_errors_naming_the_request() -> None:
    clock = ManualClock()
    box, fake, _ = _box(clock=clock, max_rate_mhz=200_000)
    with pytest.raises(TriggerBoxProtocolError, match="FIRE"):
        box.fire(1)  # not armed
    box.arm()
    with pytest.raises(TriggerBoxProtocolError, match="SET_RATE"):
        box.set_rate(500.0)  # above the box's 200 Hz
    assert box.status().fault is proto.BoxFault.RATE_TOO_HIGH
    box.set_rate(100.0)
    box.fire(5)
    with pytest.raises(TriggerBoxProtocolError, match="FIRE"):
        box.fire(1)  # a train is still running
    with pytest.raises(ValueError, match="shorter than the period"):
        box.set_rate(100.0, pulse_width_us=20_000)


def test_trigger_fires_one_pulse_per_frame_and_counts_pulses_lost_to_a_fault() -> None:
    clock = ManualClock()
    box, fake, _ = _box(clock=clock, overload_after=3)
    trigger = UsbTriggerBoxTrigger(box, rate_hz=15.0)
    trigger.arm([])
    assert fake.armed and fake.rate_mhz == 15_000
    for _ in range(3):
        trigger.fire()
        clock.advance(1 / 15)
    assert (trigger.fired, trigger.missed_pulses) == (3, 0)
    assert box.status().fault is proto.BoxFault.OUTPUT_OVERLOAD
    with pytest.raises(TriggerBoxProtocolError, match="stall"):
        trigger.fire()  # the box shut its outputs down
    assert box.read_counter().emitted == 3
    trigger.close()
    assert not fake.armed


def test_absent_box_says_what_to_check() -> None:
    with pytest.raises(TriggerBoxNotFoundError, match=r"no trigger box 1209:0001.*lsusb"):
        UsbTriggerBox.find(backend=FakeBoxBackend([]))


def test_permission_denied_gives_the_udev_rule_to_install() -> None:
    backend = FakeBoxBackend([FakeTriggerBox(permission_denied=True)])
    with pytest.raises(TriggerBoxPermissionError) as err:
        UsbTriggerBox.find(backend=backend)
    message = str(err.value)
    assert "99-stc-trigger.rules" in message and "udevadm" in message and "plugdev" in message
    assert 'ATTRS{idVendor}=="1209"' in message


def test_udev_rule_file_matches_the_default_ids() -> None:
    text = (REPO / "docs" / "udev" / "99-stc-trigger.rules").read_text()
    rules = [line for line in text.splitlines() if line and not line.startswith("#")]
    assert len(rules) == 1
    vid = re.search(r'ATTRS\{idVendor\}=="([0-9a-f]{4})"', rules[0])
    pid = re.search(r'ATTRS\{idProduct\}=="([0-9a-f]{4})"', rules[0])
    assert vid and pid
    assert (int(vid.group(1), 16), int(pid.group(1), 16)) == (
        proto.DEFAULT_VENDOR_ID,
        proto.DEFAULT_PRODUCT_ID,
    )


def test_several_boxes_are_told_apart_by_serial() -> None:
    backend = FakeBoxBackend([FakeTriggerBox(serial="A"), FakeTriggerBox(serial="B")])
    with pytest.raises(TriggerBoxNotFoundError, match="name one by serial"):
        UsbTriggerBox.find(backend=backend)
    box = UsbTriggerBox.find(BoxIdentity.parse("1209:0001:B"), backend=backend)
    box.arm()
    assert [b.armed for b in backend.boxes] == [False, True]
    with pytest.raises(TriggerBoxNotFoundError, match="boxes seen: A, B"):
        UsbTriggerBox.find(BoxIdentity(serial="C"), backend=backend)


def test_other_major_protocol_version_is_refused() -> None:
    with pytest.raises(TriggerBoxProtocolError, match="protocol 2.0"):
        UsbTriggerBox.find(backend=FakeBoxBackend([FakeTriggerBox(protocol=(2, 0))]))


def test_identity_parsing() -> None:
    assert BoxIdentity.parse("16c0:05dc") == BoxIdentity(0x16C0, 0x05DC, None)
    assert BoxIdentity.parse(None) == BoxIdentity()
    with pytest.raises(ValueError, match="vid:pid"):
        BoxIdentity.parse("1209")


def test_rig_config_usb_trigger_builds_an_armed_box_trigger() -> None:
    fake = FakeTriggerBox(serial="S1")
    config = TriggerConfig(source="usb", fps=25.0, device="1209:0001:S1")
    trigger = create_trigger(config, usb_backend=FakeBoxBackend([fake]))
    assert isinstance(trigger, UsbTriggerBoxTrigger)
    trigger.arm([])
    trigger.fire()
    assert fake.rate_mhz == 25_000 and fake.emitted() == 1


def test_discovery_lists_boxes_with_serials() -> None:
    backend = FakeBoxBackend([FakeTriggerBox(serial="A"), FakeTriggerBox(permission_denied=True)])
    (scan,) = scan_backends(["trigger-box"], DiscoveryOptions(usb_backend=backend))
    assert scan.error is None
    assert [(d.serial, d.accessible) for d in scan.devices] == [("A", True), ("", False)]
