"""The supervisor (port 9, protocol ≥ 12) of one drone: state bit field and arming, as cflib's Supervisor reads it.

A Crazyflie 2.1 (brushed) is auto-armed, so it flies without an arming request; a disarm request cuts the motors
(like an emergency stop) and is reported until the drone is armed again.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sim.commands import Stop
from sim.crtp import Packet
from sim.planner import State

if TYPE_CHECKING:
    from sim.swarm import Swarm

_INFO, _COMMAND = 0, 1  # channels
_GET_STATE_BITFIELD, _ARM, _RECOVER, _EMERGENCY_STOP = 0x0C, 0x01, 0x02, 0x03
_RESPONSE = 0x80
_CAN_BE_ARMED, _IS_ARMED, _IS_AUTO_ARMED, _CAN_FLY, _IS_FLYING = 0, 1, 2, 3, 4
_HL_CONTROL_ACTIVE, _HL_TRAJ_FINISHED = 8, 9


class SupervisorService:
    """Answers port-9 requests for drone `drone` of `swarm`; the caller holds the swarm's lock."""

    def __init__(self, swarm: Swarm, drone: int) -> None:
        self.swarm = swarm
        self.drone = drone
        self.armed = True

    def bitfield(self, t: float) -> int:
        """The supervisor state bits (cflib Supervisor.STATES order) at time `t`."""
        planner = self.swarm.planners[self.drone]
        finished = planner.trajectory is None or planner.trajectory.is_finished(t)
        bits = {
            _CAN_BE_ARMED: True,
            _IS_ARMED: self.armed,
            _IS_AUTO_ARMED: True,
            _CAN_FLY: self.armed,
            _IS_FLYING: bool(self.swarm.motors_on[self.drone]),
            _HL_CONTROL_ACTIVE: planner.state is not State.IDLE,
            _HL_TRAJ_FINISHED: finished,
        }
        return sum(1 << bit for bit, on in bits.items() if on)

    def handle(self, packet: Packet, t: float) -> Packet | None:
        """Reply to a supervisor packet received at time `t` (s): the state bits are those the simulation has
        reached (it may run behind `t`), a disarm or emergency stop acts at `t`."""
        if not packet.data:
            return None
        cmd = packet.data[0]
        if packet.channel == _INFO and cmd == _GET_STATE_BITFIELD:
            bits = self.bitfield(min(t, self.swarm.t))
            return packet.reply(bytes([cmd | _RESPONSE]) + bits.to_bytes(2, "little"))
        if packet.channel != _COMMAND:
            return None
        if cmd == _ARM and len(packet.data) >= 2:
            self.armed = bool(packet.data[1])
            if not self.armed:
                self.swarm.apply(self.drone, Stop(t))
            return packet.reply(bytes([cmd | _RESPONSE, 1, int(self.armed)]))
        if cmd == _RECOVER:
            return packet.reply(bytes([cmd | _RESPONSE, 1, 1]))
        if cmd == _EMERGENCY_STOP:
            self.swarm.apply(self.drone, Stop(t))
        return None
