"""High-level commander commands as values, and their CRTP encoding on port 8 (crtp_commander_high_level.c).

The UDP server decodes packets into these; the fast-forward API takes them directly. Every command carries the
time `t` (s, simulation clock) at which the drone receives it and the group mask it is addressed to (0 = all).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum


class TrajectoryKind(IntEnum):
    """Trajectory memory layouts (CRTP_CHL_TRAJECTORY_TYPE_*)."""

    POLY4D = 0
    COMPRESSED = 1


@dataclass(frozen=True)
class SetGroupMask:
    """Set the drone's group mask (bit field, 8 groups)."""

    t: float
    mask: int


@dataclass(frozen=True)
class VerticalMove:
    """What take-off and land share (one packet layout, `<BBff?f`): an absolute height (m) reached in `duration` s."""

    t: float
    height: float
    duration: float
    yaw: float = 0.0
    use_current_yaw: bool = True
    group: int = 0


@dataclass(frozen=True)
class Takeoff(VerticalMove):
    """Rest-to-rest climb to an absolute height (m) in `duration` s; refused unless the planner is idle."""


@dataclass(frozen=True)
class Land(VerticalMove):
    """Rest-to-rest descent to an absolute height (m); the motors stop when it ends."""


@dataclass(frozen=True)
class GoTo:
    """Fly to a position (m) and yaw (rad) in `duration` s, smooth or at constant velocity (`linear`)."""

    t: float
    x: float
    y: float
    z: float
    yaw: float
    duration: float
    relative: bool = False
    linear: bool = False
    group: int = 0


@dataclass(frozen=True)
class Stop:
    """Idle at once: the motors are cut."""

    t: float
    group: int = 0


@dataclass(frozen=True)
class DefineTrajectory:
    """Declare trajectory `trajectory_id` (0–30) at byte `offset` of trajectory memory.

    In the fast-forward API `data`, if given, is written to memory at `offset` first (an upload); over CRTP the
    memory is written through port 4 and `data` is empty.
    """

    t: float
    trajectory_id: int
    offset: int
    n_pieces: int
    kind: TrajectoryKind = TrajectoryKind.POLY4D
    data: bytes = b""


@dataclass(frozen=True)
class StartTrajectory:
    """Fly a defined trajectory from `t`; `time_scale` > 1 slows it down."""

    t: float
    trajectory_id: int
    time_scale: float = 1.0
    relative: bool = False
    relative_yaw: bool = False
    reversed: bool = False
    group: int = 0


Command = SetGroupMask | Takeoff | Land | GoTo | Stop | DefineTrajectory | StartTrajectory

_SET_GROUP_MASK, _STOP, _DEFINE, _TAKEOFF_2, _LAND_2, _GO_TO_2, _START_2 = 0, 3, 6, 7, 8, 12, 13
_LOCATION_MEMORY = 1
_FORMATS = {
    _SET_GROUP_MASK: struct.Struct("<BB"),
    _STOP: struct.Struct("<BB"),
    _DEFINE: struct.Struct("<BBBBIB"),
    _TAKEOFF_2: struct.Struct("<BBff?f"),
    _LAND_2: struct.Struct("<BBff?f"),
    _GO_TO_2: struct.Struct("<BBBBfffff"),
    _START_2: struct.Struct("<BBBBBBf"),
}


class CommandFormatError(ValueError):
    """A port-8 packet this simulator does not understand (unknown command or wrong length)."""


def decode(payload: bytes, t: float) -> Command:
    """Decode one high-level commander packet payload received at time `t`."""
    if not payload or payload[0] not in _FORMATS:
        raise CommandFormatError(f"unsupported high-level command {payload[:1].hex()}")
    fmt = _FORMATS[payload[0]]
    if len(payload) < fmt.size:
        raise CommandFormatError(f"high-level command {payload[0]} has {len(payload)} bytes, needs {fmt.size}")
    fields = fmt.unpack_from(payload)
    cmd = fields[0]
    if cmd == _SET_GROUP_MASK:
        return SetGroupMask(t=t, mask=fields[1])
    if cmd == _STOP:
        return Stop(t=t, group=fields[1])
    if cmd in (_TAKEOFF_2, _LAND_2):
        _, group, height, yaw, use_current_yaw, duration = fields
        kind = Takeoff if cmd == _TAKEOFF_2 else Land
        return kind(t=t, height=height, duration=duration, yaw=yaw, use_current_yaw=use_current_yaw, group=group)
    if cmd == _GO_TO_2:
        _, group, relative, linear, x, y, z, yaw, duration = fields
        return GoTo(t, x, y, z, yaw, duration, relative=bool(relative), linear=bool(linear), group=group)
    if cmd == _DEFINE:
        _, trajectory_id, location, kind, offset, n_pieces = fields
        if location != _LOCATION_MEMORY or kind not in (TrajectoryKind.POLY4D, TrajectoryKind.COMPRESSED):
            raise CommandFormatError(f"trajectory location {location} / type {kind} is not supported")
        return DefineTrajectory(t, trajectory_id, offset, n_pieces, TrajectoryKind(kind))
    _, group, relative, relative_yaw, reverse, trajectory_id, time_scale = fields
    return StartTrajectory(
        t, trajectory_id, time_scale, bool(relative), bool(relative_yaw), bool(reverse), group=group
    )
