"""GenICam action commands: one UDP broadcast that triggers every GigE camera of a group.

A GigE Vision ``ACTION_CMD`` (GigE Vision 2.x, section 16.8) is a GVCP packet sent to
UDP port 3956; every device whose ``ActionDeviceKey`` equals the packet's device key, whose
``ActionGroupKey`` equals its group key and whose ``ActionGroupMask`` shares a bit with its
group mask fires ``Action<n>`` at once.  The cameras are armed with
``TriggerSource = Action1`` (see :class:`drivers.base.TriggerMode.ACTION`).

Packet layout (big-endian)::

    0x42 | flags | 0x0100 (ACTION_CMD) | payload length | request id
    device key (u32) | group key (u32) | group mask (u32) [| action time (u64), scheduled]

``flags`` bit 0 asks each device for an ``ACTION_ACK`` (0x0101); bit 7 marks a scheduled
action (the 64-bit time field follows).  Bytes match pylon's ``IssueActionCommand``.
"""

from __future__ import annotations

import socket
import struct
import time
from dataclasses import dataclass

from drivers.base import Camera, Trigger, TriggerMode

GVCP_PORT = 3956
GVCP_KEY = 0x42
ACTION_CMD = 0x0100
ACTION_ACK = 0x0101
FLAG_ACK_REQUIRED = 0x01
FLAG_SCHEDULED = 0x80
_U32 = 0xFFFF_FFFF


@dataclass(frozen=True)
class ActionKeys:
    """The keys that select which cameras an action command fires (all u32).

    The same three values are written to every camera (``ActionDeviceKey``,
    ``ActionGroupKey``, ``ActionGroupMask``) and sent in every command.
    """

    device_key: int = 0x0000_0001
    group_key: int = 0x0000_0001
    group_mask: int = _U32

    def __post_init__(self) -> None:
        for name in ("device_key", "group_key", "group_mask"):
            value = getattr(self, name)
            if not 0 <= value <= _U32:
                raise ValueError(f"action {name} must be a 32-bit unsigned value, got {value}")
        if self.group_mask == 0:
            raise ValueError("action group_mask 0 selects no camera; use 0xFFFFFFFF for all")

    @classmethod
    def parse(cls, text: str) -> ActionKeys:
        """``"device_key:group_key:group_mask"``, each decimal or 0x-hex."""
        parts = text.split(":")
        if len(parts) != 3:
            raise ValueError(
                f"action keys {text!r}: expected 'device_key:group_key:group_mask', "
                "e.g. '0x1:0x1:0xffffffff'"
            )
        device_key, group_key, group_mask = (int(p, 0) for p in parts)
        return cls(device_key, group_key, group_mask)


def parse_action_device(text: str | None) -> tuple[ActionKeys, str]:
    """``"keys@address"`` -> (keys, broadcast address); either part may be left out."""
    if not text:
        return ActionKeys(), "255.255.255.255"
    keys_text, _, address = text.partition("@")
    keys = ActionKeys.parse(keys_text) if keys_text else ActionKeys()
    return keys, address or "255.255.255.255"


@dataclass(frozen=True)
class ActionCommand:
    """One decoded ``ACTION_CMD`` packet."""

    keys: ActionKeys
    request_id: int
    ack_required: bool = False
    action_time: int | None = None
    """Device clock time (ticks) at which a scheduled action fires; None: at once."""


def encode_action_command(command: ActionCommand) -> bytes:
    """The GVCP bytes of ``command``."""
    if not 1 <= command.request_id <= 0xFFFF:
        raise ValueError("GVCP request id must be in 1..65535")
    flags = FLAG_ACK_REQUIRED if command.ack_required else 0
    payload = struct.pack(
        ">III", command.keys.device_key, command.keys.group_key, command.keys.group_mask
    )
    if command.action_time is not None:
        flags |= FLAG_SCHEDULED
        payload += struct.pack(">Q", command.action_time)
    header = struct.pack(">BBHHH", GVCP_KEY, flags, ACTION_CMD, len(payload), command.request_id)
    return header + payload


def decode_action_command(packet: bytes) -> ActionCommand:
    """Parse an ``ACTION_CMD`` packet; raises ValueError on anything else."""
    if len(packet) < 20:
        raise ValueError(f"GVCP action command is at least 20 bytes, got {len(packet)}")
    key, flags, command, length, request_id = struct.unpack(">BBHHH", packet[:8])
    if key != GVCP_KEY or command != ACTION_CMD:
        raise ValueError(f"not a GVCP ACTION_CMD (key 0x{key:02x}, command 0x{command:04x})")
    scheduled = bool(flags & FLAG_SCHEDULED)
    if length != (20 if scheduled else 12) or len(packet) != 8 + length:
        raise ValueError(f"GVCP ACTION_CMD payload length {length} does not match its flags")
    device_key, group_key, group_mask = struct.unpack(">III", packet[8:20])
    action_time = struct.unpack(">Q", packet[20:28])[0] if scheduled else None
    return ActionCommand(
        ActionKeys(device_key, group_key, group_mask),
        request_id,
        ack_required=bool(flags & FLAG_ACK_REQUIRED),
        action_time=action_time,
    )


def encode_action_ack(request_id: int, status: int = 0) -> bytes:
    """The ``ACTION_ACK`` a device answers with (status 0: success)."""
    return struct.pack(">HHHH", status, ACTION_ACK, 0, request_id)


class ActionCommandSender:
    """Sends action commands over UDP and, when asked, counts the devices' acknowledgements.

    ``address`` is the subnet's broadcast address of the camera network interface
    (e.g. ``192.168.10.255``), or one camera's address for a unicast command.
    """

    def __init__(
        self, address: str = "255.255.255.255", port: int = GVCP_PORT, *, bind_address: str = ""
    ) -> None:
        self.address = address
        self.port = port
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._socket.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        self._socket.bind((bind_address, 0))
        self._request_id = 0

    def _next_request_id(self) -> int:
        self._request_id = self._request_id % 0xFFFF + 1
        return self._request_id

    def send(
        self,
        keys: ActionKeys,
        *,
        expected_acks: int = 0,
        ack_timeout_s: float = 0.05,
        action_time: int | None = None,
    ) -> int:
        """Send one command; returns how many devices acknowledged it (0 when none asked).

        With ``expected_acks`` > 0 the command asks for acknowledgements and waits up to
        ``ack_timeout_s`` for that many; fewer means some cameras did not get the command.
        """
        request_id = self._next_request_id()
        command = ActionCommand(keys, request_id, expected_acks > 0, action_time)
        self._socket.sendto(encode_action_command(command), (self.address, self.port))
        if expected_acks <= 0:
            return 0
        return self._collect_acks(request_id, expected_acks, ack_timeout_s)

    def _collect_acks(self, request_id: int, expected: int, timeout_s: float) -> int:
        deadline = time.monotonic() + timeout_s
        acks = 0
        while acks < expected:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            self._socket.settimeout(remaining)
            try:
                data = self._socket.recv(64)
            except TimeoutError:
                break
            if len(data) >= 8:
                status, answer, _, ack_id = struct.unpack(">HHHH", data[:8])
                if answer == ACTION_ACK and ack_id == request_id and status == 0:
                    acks += 1
        return acks

    def close(self) -> None:
        self._socket.close()


class ActionCommandTrigger(Trigger):
    """Triggers a GigE rig with one action command per ``fire`` (cameras armed ACTION).

    With ``expected_acks`` set (usually the number of cameras), each fire asks for
    acknowledgements; ``unacknowledged`` counts the missing ones over the capture.
    """

    camera_mode = TriggerMode.ACTION

    def __init__(
        self,
        keys: ActionKeys,
        sender: ActionCommandSender | None = None,
        *,
        expected_acks: int = 0,
        ack_timeout_s: float = 0.05,
    ) -> None:
        super().__init__()
        self.keys = keys
        self.sender = sender or ActionCommandSender()
        self.expected_acks = expected_acks
        self.ack_timeout_s = ack_timeout_s
        self.unacknowledged = 0

    def _do_arm(self, cameras: list[Camera]) -> None:
        self.unacknowledged = 0

    def _do_fire(self, index: int) -> None:
        acks = self.sender.send(
            self.keys, expected_acks=self.expected_acks, ack_timeout_s=self.ack_timeout_s
        )
        if self.expected_acks:
            self.unacknowledged += max(0, self.expected_acks - acks)

    def close(self) -> None:
        self.sender.close()
