"""Parameters of one drone (port 2, param_logic.c): TOC, read and write, and their effect on the simulation."""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING

from sim.crtp import Packet
from sim.toc import PARAM_FORMATS, PARAM_TOC, PARAMS

if TYPE_CHECKING:
    from sim.swarm import Swarm

_TOC, _READ, _WRITE = 0, 1, 2  # channels
_INDEX = {p.full_name: i for i, p in enumerate(PARAMS)}


class ParamService:
    """Answers port-2 requests for drone `drone` of `swarm`; the caller holds the swarm's lock."""

    def __init__(self, swarm: Swarm, drone: int) -> None:
        self.swarm = swarm
        self.drone = drone
        self.values = [p.default for p in PARAMS]

    def value(self, name: str) -> float:
        """Current value of parameter `group.name`."""
        index = _INDEX[name]
        if name == "hlCommander.groupmask":
            return self.swarm.planners[self.drone].group_mask
        return self.values[index]

    def handle(self, packet: Packet) -> Packet | None:
        """Reply to a port-2 packet; an unknown index gets no reply, as in the firmware."""
        data = packet.data
        if packet.channel == _TOC:
            return PARAM_TOC.handle(packet)
        if len(data) < 2:
            return None
        index = struct.unpack_from("<H", data)[0]
        if index >= len(PARAMS):
            return None
        spec = PARAMS[index]
        fmt = PARAM_FORMATS[spec.type_id]
        if packet.channel == _READ:
            return packet.reply(data[:2] + b"\0" + struct.pack(fmt, self._typed(self.value(spec.full_name), fmt)))
        if packet.channel == _WRITE and len(data) == 2 + struct.calcsize(fmt):
            if not spec.read_only:
                self._write(index, struct.unpack_from(fmt, data, 2)[0])
            return packet.reply(data)
        return None

    def _write(self, index: int, value: float) -> None:
        name = PARAMS[index].full_name
        if name == "hlCommander.groupmask":
            self.swarm.planners[self.drone].group_mask = int(value)
        elif name == "kalman.resetEstimation" and value:
            self.swarm.reset_estimation(self.drone)
            value = 0  # the estimator clears the flag once it has reset
        self.values[index] = value

    @staticmethod
    def _typed(value: float, fmt: str) -> float | int:
        return float(value) if fmt == "<f" else int(value)
