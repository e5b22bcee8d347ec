"""Log and parameter tables of contents (log.c, param_logic.c): the variables, their wire types, and CRCs.

Both TOCs use protocol v2 (u16 indices). cflib caches TOCs by CRC alone, so each CRC covers its TOC's bytes
with a distinct prefix: the two never collide, and a changed TOC gets a new CRC.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sim.crtp import Packet

if TYPE_CHECKING:
    from sim.swarm import Swarm

CMD_TOC_ITEM_V2 = 2
CMD_TOC_INFO_V2 = 3
MAX_LOG_BLOCKS = 16
MAX_LOG_OPERATIONS = 128

# Log variable types (LogTocElement.types): id → struct format.
LOG_FORMATS = {1: "<B", 2: "<H", 3: "<I", 4: "<b", 5: "<h", 6: "<i", 7: "<f", 8: "<e"}
LOG_UINT16, LOG_FLOAT = 2, 7

# Parameter types (ParamTocElement.types, low nibble): id → struct format; flag 0x40 = read-only.
PARAM_FORMATS = {0x08: "<B", 0x09: "<H", 0x0A: "<I", 0x00: "<b", 0x01: "<h", 0x02: "<i", 0x06: "<f"}
PARAM_UINT8, PARAM_UINT16, PARAM_FLOAT = 0x08, 0x09, 0x06
PARAM_READ_ONLY = 0x40


@dataclass(frozen=True)
class LogVariable:
    """A loggable variable: `column(swarm)` gives its value (n,) for every drone, in the TOC's units."""

    group: str
    name: str
    type_id: int
    column: Callable[[Swarm], np.ndarray]


@dataclass(frozen=True)
class ParamSpec:
    """A parameter with its type id, default value and access."""

    group: str
    name: str
    type_id: int
    default: float
    read_only: bool = False

    @property
    def full_name(self) -> str:
        """`group.name`, as cflib addresses it."""
        return f"{self.group}.{self.name}"


def _motor_pwm(index: int) -> Callable[[Swarm], np.ndarray]:
    def column(s: Swarm) -> np.ndarray:
        return s.dynamics.motors[:, index] / s.vehicle.quad.max_motor_thrust * 65535.0

    return column


LOG_VARIABLES: tuple[LogVariable, ...] = (
    LogVariable("stateEstimate", "x", LOG_FLOAT, lambda s: s.est_pos[:, 0]),
    LogVariable("stateEstimate", "y", LOG_FLOAT, lambda s: s.est_pos[:, 1]),
    LogVariable("stateEstimate", "z", LOG_FLOAT, lambda s: s.est_pos[:, 2]),
    LogVariable("stateEstimate", "vx", LOG_FLOAT, lambda s: s.est_vel[:, 0]),
    LogVariable("stateEstimate", "vy", LOG_FLOAT, lambda s: s.est_vel[:, 1]),
    LogVariable("stateEstimate", "vz", LOG_FLOAT, lambda s: s.est_vel[:, 2]),
    LogVariable("stateEstimate", "roll", LOG_FLOAT, lambda s: np.degrees(s.roll_pitch[0])),
    LogVariable("stateEstimate", "pitch", LOG_FLOAT, lambda s: np.degrees(s.roll_pitch[1])),
    LogVariable("stateEstimate", "yaw", LOG_FLOAT, lambda s: np.degrees(s.yaw)),
    LogVariable("kalman", "varPX", LOG_FLOAT, lambda s: s.estimator.variance[:, 0]),
    LogVariable("kalman", "varPY", LOG_FLOAT, lambda s: s.estimator.variance[:, 1]),
    LogVariable("kalman", "varPZ", LOG_FLOAT, lambda s: s.estimator.variance[:, 2]),
    LogVariable("ctrltarget", "x", LOG_FLOAT, lambda s: s.sp_pos[:, 0]),
    LogVariable("ctrltarget", "y", LOG_FLOAT, lambda s: s.sp_pos[:, 1]),
    LogVariable("ctrltarget", "z", LOG_FLOAT, lambda s: s.sp_pos[:, 2]),
    LogVariable("ctrltarget", "vx", LOG_FLOAT, lambda s: s.sp_vel[:, 0]),
    LogVariable("ctrltarget", "vy", LOG_FLOAT, lambda s: s.sp_vel[:, 1]),
    LogVariable("ctrltarget", "vz", LOG_FLOAT, lambda s: s.sp_vel[:, 2]),
    LogVariable("pm", "vbat", LOG_FLOAT, lambda s: s.vbat),
    LogVariable("motor", "m1", LOG_UINT16, _motor_pwm(0)),
    LogVariable("motor", "m2", LOG_UINT16, _motor_pwm(1)),
    LogVariable("motor", "m3", LOG_UINT16, _motor_pwm(2)),
    LogVariable("motor", "m4", LOG_UINT16, _motor_pwm(3)),
    LogVariable("sim", "x", LOG_FLOAT, lambda s: s.dynamics.pos[:, 0]),
    LogVariable("sim", "y", LOG_FLOAT, lambda s: s.dynamics.pos[:, 1]),
    LogVariable("sim", "z", LOG_FLOAT, lambda s: s.dynamics.pos[:, 2]),
    LogVariable("sim", "tStart", LOG_FLOAT, lambda s: np.array([p.trajectory_started for p in s.planners])),
)

PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("kalman", "resetEstimation", PARAM_UINT8, 0),
    ParamSpec("hlCommander", "groupmask", PARAM_UINT8, 0),
    ParamSpec("hlCommander", "vtoff", PARAM_FLOAT, 0.5),
    ParamSpec("hlCommander", "vland", PARAM_FLOAT, 0.2),
    ParamSpec("stabilizer", "controller", PARAM_UINT8, 2),
    ParamSpec("stabilizer", "estimator", PARAM_UINT8, 2),
    ParamSpec("commander", "enHighLevel", PARAM_UINT8, 1),
    ParamSpec("ring", "effect", PARAM_UINT8, 6),
    *(ParamSpec("pid_attitude", f"{axis}_{gain}", PARAM_FLOAT, value)  # the firmware's attitude PID (unused here)
      for axis, gains in (("roll", (6.0, 3.0, 0.0)), ("pitch", (6.0, 3.0, 0.0)), ("yaw", (6.0, 1.0, 0.35)))
      for gain, value in zip(("kp", "ki", "kd"), gains, strict=True)),
    ParamSpec("locSrv", "extPosStdDev", PARAM_FLOAT, 0.01),
    ParamSpec("locSrv", "extQuatStdDev", PARAM_FLOAT, 4.5e-3),
    ParamSpec("deck", "bcLoco", PARAM_UINT8, 1, read_only=True),
    ParamSpec("deck", "bcLighthouse4", PARAM_UINT8, 0, read_only=True),
    ParamSpec("firmware", "revision0", PARAM_UINT16, 0x5157, read_only=True),
)


class Toc:
    """A table of contents on one port: answers info and item requests (protocol v2)."""

    def __init__(self, items: Sequence[bytes], prefix: bytes, info_suffix: bytes = b"") -> None:
        self.items = list(items)
        self.crc = zlib.crc32(prefix + b"".join(self.items)) & 0xFFFFFFFF
        self._info_suffix = info_suffix

    def handle(self, packet: Packet) -> Packet | None:
        """Reply to a TOC-channel request, or None if malformed or out of range."""
        data = packet.data
        if data[:1] == bytes([CMD_TOC_INFO_V2]):
            return packet.reply(struct.pack("<BHI", CMD_TOC_INFO_V2, len(self.items), self.crc) + self._info_suffix)
        if len(data) >= 3 and data[0] == CMD_TOC_ITEM_V2:
            index = struct.unpack_from("<H", data, 1)[0]
            if index < len(self.items):
                return packet.reply(data[:3] + self.items[index])
        return None


def _item(type_byte: int, group: str, name: str) -> bytes:
    return bytes([type_byte]) + group.encode("ascii") + b"\0" + name.encode("ascii") + b"\0"


LOG_TOC = Toc(
    [_item(v.type_id, v.group, v.name) for v in LOG_VARIABLES],
    prefix=b"mapfly-sim log",
    info_suffix=bytes([MAX_LOG_BLOCKS, MAX_LOG_OPERATIONS]),
)
PARAM_TOC = Toc(
    [_item(p.type_id | (PARAM_READ_ONLY if p.read_only else 0), p.group, p.name) for p in PARAMS],
    prefix=b"mapfly-sim param",
)
