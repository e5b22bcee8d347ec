"""The swarm's start as one broadcast: the high-level commander's start-trajectory to the flight's group mask, sent
to a radio channel's broadcast address and repeated, as Crazyswarm2 starts its swarms.

Every Crazyflie on a channel hears a packet sent to the broadcast address 0xFFE7E7E7E7 at the same instant, so the
drones start together however many there are; nothing acknowledges it, so it is sent `repeats` times, `spacing`
s apart (default back to back: a drone restarts its trajectory at each copy it hears, so the copies' spread is
skew for a drone that misses the last; a Crazyradio copy takes its USB round trip, COPY_S, of its own).
cflib (0.1.34) has no broadcaster: the Crazyradio is reached through its radio driver's shared instance
(`RadioManager`, which the links of the same dongle also use), tuned to the channel, data rate and broadcast
address for each packet. A Crazyradio with its factory firmware retries each packet its automatic-retry count
(no acknowledgement ever comes): more copies, still one instant each. A simulated swarm has a broadcast port of
its own (`sim.server.SimSwarm.broadcast_uri`). Links that no broadcast reaches (another transport, a dongle named
by serial) are started one by one as before; the per-drone confirmation of every start is unchanged.
"""

from __future__ import annotations

import socket
import struct
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol
from urllib.parse import urlparse

from uploader.timing import sleep_until

#: The broadcast address every Crazyflie listens on (crazyflie2-nrf-firmware), as cflib orders address bytes
BROADCAST_ADDRESS = (0xFF, 0xE7, 0xE7, 0xE7, 0xE7)
#: CRTP header of the high-level commander (port 8, channel 0), with the two bits cflib sets
_HL_HEADER = (8 << 4) | (3 << 2)
#: start_trajectory_2 (crtp_commander_high_level.c): <BBBBBBf cmd, group, relative, relative yaw, reversed, id, scale
_START_TRAJECTORY_2 = 13
_RATES = {"250K": 0, "1M": 1, "2M": 2}  # cflib.drivers.crazyradio.Crazyradio.DR_*
#: s one copy takes on a Crazyradio: a USB round trip and the radio's automatic retries (cflib sets 3; nothing
#: acknowledges a broadcast), the 1 ms Crazyswarm2 spaces its broadcast copies by
COPY_S = 0.001


class Sender(Protocol):
    """Sends one CRTP packet (header byte and payload) to every drone on its channel."""

    def send(self, packet: bytes) -> None: ...

    def close(self) -> None: ...


def start_packet(trajectory_id: int, group: int) -> bytes:
    """start_trajectory_2 (absolute, forwards, time scale 1) of trajectory `trajectory_id` to group mask `group`."""
    return bytes([_HL_HEADER]) + struct.pack("<BBBBBBf", _START_TRAJECTORY_2, group, 0, 0, 0, trajectory_id, 1.0)


def channel_of(uri: str, sim_broadcasts: Mapping[str, str]) -> str | None:
    """The broadcast address that reaches a link's drone, or None: a simulated drone's swarm's port (from
    `sim_broadcasts`, link URI → broadcast URI), or for a radio URI `radio://DEVID/CHANNEL/RATE/...` the
    channel's `radio://DEVID/CHANNEL/RATE/broadcast` (a dongle named by serial is not resolved)."""
    if uri in sim_broadcasts:
        return sim_broadcasts[uri]
    parsed = urlparse(uri)
    path = parsed.path.strip("/").split("/")
    if parsed.scheme != "radio" or not parsed.netloc.isdigit() or not path[0].isdigit():
        return None
    rate = path[1] if len(path) > 1 else "2M"
    return f"radio://{int(parsed.netloc)}/{int(path[0])}/{rate}/broadcast" if rate in _RATES else None


@dataclass(frozen=True)
class Plan:
    """Which links each broadcast address reaches (indices into the links), and the links started one by one."""

    channels: dict[str, tuple[int, ...]]
    unicast: tuple[int, ...]


def plan(uris: Sequence[str], sim_broadcasts: Mapping[str, str] | None = None) -> Plan:
    """Group the links by the broadcast that reaches them (`channel_of`)."""
    channels: dict[str, list[int]] = {}
    unicast = []
    for i, uri in enumerate(uris):
        channel = channel_of(uri, sim_broadcasts or {})
        if channel is None:
            unicast.append(i)
        else:
            channels.setdefault(channel, []).append(i)
    return Plan({k: tuple(v) for k, v in channels.items()}, tuple(unicast))


class UdpSender:
    """A simulated swarm's broadcast port (udp://HOST:PORT)."""

    def __init__(self, uri: str) -> None:
        parsed = urlparse(uri)
        if parsed.hostname is None or parsed.port is None:
            raise OSError(f"not a UDP broadcast address: {uri}")
        self._to = (parsed.hostname, parsed.port)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, packet: bytes) -> None:
        self._sock.sendto(packet, self._to)

    def close(self) -> None:
        self._sock.close()


class RadioSender:
    """A Crazyradio channel's broadcast address, through cflib's shared radio instance (radio://DEVID/CH/RATE/...)."""

    def __init__(self, uri: str) -> None:
        from cflib.crtp.radiodriver import RadioManager

        parsed = urlparse(uri)
        channel, rate = parsed.path.strip("/").split("/")[:2]
        self._radio = RadioManager.open(int(parsed.netloc))
        self._radio.set_channel(int(channel))
        self._radio.set_data_rate(_RATES[rate])
        self._radio.set_address(BROADCAST_ADDRESS)

    def send(self, packet: bytes) -> None:
        self._radio.send_packet(list(packet))  # no acknowledgement comes: its answer says nothing

    def close(self) -> None:
        self._radio.close()


def open_sender(channel: str) -> Sender:
    """The sender for a broadcast address of `plan` (OSError when it cannot be opened: no Crazyradio)."""
    if channel.startswith("udp://"):
        return UdpSender(channel)
    try:
        return RadioSender(channel)
    except Exception as exc:  # cflib raises bare Exceptions (no dongle, USB errors)
        raise OSError(f"cannot open the broadcast {channel}: {exc}") from exc


def send_repeated(senders: Sequence[Sender], packet: bytes, repeats: int, spacing: float) -> list[float]:
    """Send `packet` on every sender `repeats` times, `spacing` s apart (a precise wait, as the start's), from now;
    returns each sender's last send time (PC monotonic s): the instant its drones start, when they hear the last
    copy."""
    last = [0.0] * len(senders)
    first = time.monotonic()
    for k in range(repeats):
        sleep_until(first + k * spacing)
        for i, sender in enumerate(senders):
            sender.send(packet)
            last[i] = time.monotonic()
    return last


def skew_bound(repeats: int, spacing: float) -> float:
    """Largest start skew (s) a broadcast start leaves: a drone that lost every copy but the first started
    (repeats − 1) · max(spacing, COPY_S) before one that heard the last; each copy reaches all drones at once.
    (This PC preempted between copies widens it: `broadcast_start` logs their spread.)"""
    return max(0, repeats - 1) * max(spacing, COPY_S)
