"""GenICam action commands: the GVCP packet and the UDP path, against a device on loopback.

The device side is a GigE Vision device's action logic in a few lines (decode, match the
keys, acknowledge when asked) on a real UDP socket at 127.0.0.1; the sender is the real
one.  Nothing leaves the loopback interface.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import pytest

from drivers.base import TriggerMode
from drivers.config import TriggerConfig
from drivers.trigger.action import (
    ActionCommand,
    ActionCommandSender,
    ActionCommandTrigger,
    ActionKeys,
    decode_action_command,
    encode_action_ack,
    encode_action_command,
)
from drivers.trigger.factory import create_trigger, parse_action_device

# What pylon 26.10's GigE transport layer put on the wire for
# IssueActionCommandNoWait(0x11223344, 0x55667788, 0xFFFFFFFF, ...), request id 0xFFFF.
PYLON_PACKET = bytes.fromhex("42000100000cffff1122334455667788ffffffff")


@dataclass
class LoopbackDevice:
    """A GigE device's action-command handling: fires (counts) and acks matching commands."""

    keys: ActionKeys
    sock: socket.socket = field(init=False)
    fired: list[ActionCommand] = field(default_factory=list)
    ignored: int = 0

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data, peer = self.sock.recvfrom(64)
            except TimeoutError:
                continue
            command = decode_action_command(data)
            k = command.keys
            if (k.device_key, k.group_key) != (self.keys.device_key, self.keys.group_key) or not (
                k.group_mask & self.keys.group_mask
            ):
                self.ignored += 1
                continue
            self.fired.append(command)
            if command.ack_required:
                self.sock.sendto(encode_action_ack(command.request_id), peer)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.sock.close()


@pytest.fixture
def device() -> Iterator[LoopbackDevice]:
    dev = LoopbackDevice(ActionKeys(0x0000_00A1, 0x0000_0002, 0x0000_0004))
    yield dev
    dev.close()


def _wait_for(predicate: Callable[[], bool], timeout_s: float = 1.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return False


def test_packet_matches_pylons_bytes() -> None:
    command = ActionCommand(ActionKeys(0x11223344, 0x55667788, 0xFFFFFFFF), request_id=0xFFFF)
    assert encode_action_command(command) == PYLON_PACKET
    assert decode_action_command(PYLON_PACKET) == command


def test_scheduled_and_acknowledged_commands_round_trip() -> None:
    command = ActionCommand(ActionKeys(1, 2, 3), 7, ack_required=True, action_time=123456789)
    packet = encode_action_command(command)
    assert len(packet) == 28 and packet[1] == 0x81  # ack + scheduled flags
    assert decode_action_command(packet) == command
    with pytest.raises(ValueError, match="ACTION_CMD"):
        decode_action_command(b"\x42\x00\x00\x80" + bytes(16))


def test_keys_are_validated_and_parsed() -> None:
    assert ActionKeys.parse("0x1:2:0xffffffff") == ActionKeys(1, 2, 0xFFFFFFFF)
    with pytest.raises(ValueError, match="32-bit"):
        ActionKeys(device_key=1 << 32)
    with pytest.raises(ValueError, match="selects no camera"):
        ActionKeys(group_mask=0)
    keys, address = parse_action_device("0x5:0x6:0x1@192.168.10.255")
    assert (keys, address) == (ActionKeys(5, 6, 1), "192.168.10.255")


def test_matching_device_fires_and_acknowledges(device: LoopbackDevice) -> None:
    sender = ActionCommandSender("127.0.0.1", device.port, bind_address="127.0.0.1")
    try:
        acks = sender.send(ActionKeys(0xA1, 0x2, 0xFFFF_FFFF), expected_acks=1, ack_timeout_s=1.0)
        assert acks == 1
        assert sender.send(ActionKeys(0xA1, 0x3, 0xFFFF_FFFF)) == 0  # other group: ignored
        assert _wait_for(lambda: device.ignored == 1)
    finally:
        sender.close()
    assert len(device.fired) == 1 and device.fired[0].ack_required


def test_trigger_counts_cameras_that_did_not_acknowledge(device: LoopbackDevice) -> None:
    sender = ActionCommandSender("127.0.0.1", device.port, bind_address="127.0.0.1")
    # two cameras expected, one on the wire: each fire is short one acknowledgement
    trigger = ActionCommandTrigger(
        ActionKeys(0xA1, 0x2, 0x4), sender, expected_acks=2, ack_timeout_s=0.05
    )
    assert trigger.camera_mode is TriggerMode.ACTION
    trigger.arm([])
    for _ in range(3):
        trigger.fire()
    trigger.close()
    assert len(device.fired) == 3
    assert [c.request_id for c in device.fired] == [1, 2, 3]
    assert trigger.unacknowledged == 3


def test_rig_config_action_trigger_uses_the_configured_keys_and_address() -> None:
    config = TriggerConfig(source="action", fps=30.0, device="0x7:0x8:0x1@127.0.0.1")
    trigger = create_trigger(config)
    try:
        assert isinstance(trigger, ActionCommandTrigger)
        assert trigger.keys == ActionKeys(7, 8, 1) and trigger.sender.address == "127.0.0.1"
    finally:
        trigger.close()
