"""CRTP framing over UDP: one packet per datagram, `[header][0..30 payload bytes]`, header = port << 4 | channel."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

MAX_PAYLOAD = 30
_LINK_BITS = 0x0C  # bits 2–3, set by cflib and by the firmware; ignored when parsing


class Port(IntEnum):
    """CRTP ports the simulator answers."""

    PARAM = 2
    COMMANDER = 3
    MEM = 4
    LOG = 5
    LOCALIZATION = 6
    SETPOINT_HL = 8
    SUPERVISOR = 9
    PLATFORM = 13
    LINK = 15


@dataclass(frozen=True)
class Packet:
    """A CRTP packet: port (0–15), channel (0–3) and payload."""

    port: int
    channel: int
    data: bytes = b""

    @classmethod
    def parse(cls, datagram: bytes) -> Packet:
        """Split a datagram into header fields and payload; raises ValueError on an empty datagram."""
        if not datagram:
            raise ValueError("empty CRTP datagram")
        header = datagram[0]
        return cls(port=header >> 4, channel=header & 0x03, data=bytes(datagram[1:]))

    def encode(self) -> bytes:
        """The datagram for this packet."""
        if len(self.data) > MAX_PAYLOAD:
            raise ValueError(f"CRTP payload of {len(self.data)} bytes exceeds {MAX_PAYLOAD}")
        return bytes([(self.port & 0x0F) << 4 | _LINK_BITS | (self.channel & 0x03)]) + self.data

    def reply(self, data: bytes) -> Packet:
        """A packet on the same port and channel with another payload."""
        return Packet(self.port, self.channel, data)
