"""The high-level commander of one drone: firmware state machine (planner.c, crtp_commander_high_level.c).

The planner keeps the firmware's "last setpoint" (position, velocity, yaw): the state estimate while idle, the
planned set-point while flying. Commands are planned from it at their receipt time; `tick` is called at 100 Hz
and returns the polynomial segment to fly, or None when idle (motors off).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from enum import Enum

import numpy as np

from core import hlcommander
from sim import pptraj
from sim.commands import (
    Command,
    DefineTrajectory,
    GoTo,
    Land,
    SetGroupMask,
    StartTrajectory,
    Stop,
    Takeoff,
    TrajectoryKind,
)

logger = logging.getLogger(__name__)

N_TRAJECTORY_DEFINITIONS = 31  # firmware NUM_TRAJECTORY_DEFINITIONS
ALL_GROUPS = 0


class State(Enum):
    """Planner states (TRAJECTORY_STATE_*); DISABLED is never entered by high-level commands."""

    IDLE = "idle"
    FLYING = "flying"
    LANDING = "landing"


@dataclass(frozen=True)
class Definition:
    """A trajectory declared with define_trajectory: where it lives in memory and how it is encoded."""

    offset: int
    n_pieces: int
    kind: TrajectoryKind


class Planner:
    """One drone's high-level commander; `memory` is its trajectory memory, read when a trajectory starts."""

    def __init__(self, memory: bytearray) -> None:
        self.memory = memory
        self.state = State.IDLE
        self.group_mask = 0
        self.trajectory: pptraj.Trajectory | None = None
        self.definitions: dict[int, Definition] = {}
        self.last_pos = np.zeros(3)
        self.last_vel = np.zeros(3)
        self.last_yaw = 0.0
        self._segment: pptraj.Segment | None = None
        self._segment_from = 0.0
        self.trajectory_started = -1.0  # time (s) the last accepted start_trajectory began; -1 before the first

    def in_group(self, group: int) -> bool:
        """Whether a command addressed to `group` applies to this drone (firmware isInGroup)."""
        return group == ALL_GROUPS or (group & self.group_mask) != 0

    def apply(self, command: Command) -> bool:
        """Execute a command at its time `command.t`; False when the firmware would refuse or ignore it."""
        if isinstance(command, SetGroupMask):
            self.group_mask = command.mask & 0xFF
            return True
        if isinstance(command, DefineTrajectory):
            return self._define(command)
        if not self.in_group(command.group):
            return False
        if isinstance(command, Stop):
            self.state = State.IDLE
            return True
        if isinstance(command, Takeoff | Land):
            return self._takeoff_or_land(command)
        if isinstance(command, GoTo):
            return self._go_to(command)
        return self._start_trajectory(command)

    def tick(self, t: float, est_pos: np.ndarray, est_vel: np.ndarray, est_yaw: float) -> pptraj.Segment | None:
        """The segment to fly at time `t` (s), or None when idle; the estimate feeds the last setpoint when idle."""
        if self.state is State.LANDING and self.trajectory is not None and self.trajectory.is_finished(t):
            self.state = State.IDLE
        if self.state is State.IDLE or self.trajectory is None:
            self.last_pos, self.last_vel, self.last_yaw = est_pos.copy(), est_vel.copy(), est_yaw
            return None
        return self._segment_at(self.trajectory, t)

    def remember(self, pos: np.ndarray, vel: np.ndarray, yaw: float) -> None:
        """Store the set-point just flown as the last setpoint (called after `tick` returned a segment)."""
        self.last_pos, self.last_vel, self.last_yaw = pos, vel, yaw

    def current_goal(self, t: float) -> pptraj.Flat | None:
        """The planned set-point at `t`, or None when idle (firmware plan_current_goal)."""
        if self.state is State.IDLE or self.trajectory is None:
            return None
        segment = self._segment_at(self.trajectory, t)
        return pptraj.evaluate_one(segment.coeffs, t - segment.origin)

    def _segment_at(self, trajectory: pptraj.Trajectory, t: float) -> pptraj.Segment:
        """The segment of the current `trajectory` at `t`, reused while time moves forward inside it (the planner
        asks 100 times a second)."""
        cached = self._segment
        if cached is None or not self._segment_from <= t <= cached.until:
            cached = trajectory.segment(t)
            self._segment = cached
            self._segment_from = t
        return cached

    def _fly(self, trajectory: pptraj.Trajectory, state: State) -> bool:
        """Switch to a new trajectory, unless it is not finite (a zero duration linear go_to, NaN inputs)."""
        if not all(np.isfinite(p.coeffs).all() and np.isfinite(p.duration) for p in trajectory.pieces):
            logger.warning("refused a command that plans a non-finite trajectory")
            return False
        self.trajectory = trajectory
        self.state = state
        self._segment = None
        return True

    def _define(self, command: DefineTrajectory) -> bool:
        if not 0 <= command.trajectory_id < N_TRAJECTORY_DEFINITIONS:
            return False
        if command.data:
            end = command.offset + len(command.data)
            if command.offset < 0 or end > len(self.memory):
                return False
            self.memory[command.offset : end] = command.data
        self.definitions[command.trajectory_id] = Definition(command.offset, command.n_pieces, command.kind)
        return True

    def _takeoff_or_land(self, command: Takeoff | Land) -> bool:
        landing = isinstance(command, Land)
        if (not landing and self.state is not State.IDLE) or (landing and self.state is State.LANDING):
            return False
        coeffs = hlcommander.vertical(self.last_pos, self.last_yaw, command.height, command.yaw,
                                      command.use_current_yaw, command.duration)
        piece = pptraj.Piece(coeffs=coeffs, duration=command.duration)
        return self._fly(pptraj.Trajectory((piece,), t_begin=command.t), State.LANDING if landing else State.FLYING)

    def _go_to(self, command: GoTo) -> bool:
        if command.linear and not command.duration > 0:
            return False  # constant velocity over no time: the firmware would divide by zero
        goal = self.current_goal(command.t)
        if goal is None:
            pos, vel, acc, yaw, yaw_rate = self.last_pos, self.last_vel, np.zeros(3), self.last_yaw, 0.0
        else:
            pos, vel, acc = goal.pos[0], goal.vel[0], goal.acc[0]
            yaw, yaw_rate = float(goal.yaw[0]), float(goal.yaw_rate[0])
        coeffs = hlcommander.go_to(pos, vel, acc, yaw, yaw_rate, np.array([command.x, command.y, command.z]),
                                   command.yaw, command.duration, command.relative, command.linear)
        piece = pptraj.Piece(coeffs=coeffs, duration=command.duration)
        return self._fly(pptraj.Trajectory(pieces=(piece,), t_begin=command.t), State.FLYING)

    def _start_trajectory(self, command: StartTrajectory) -> bool:
        definition = self.definitions.get(command.trajectory_id)
        if definition is None:
            return False
        compressed = definition.kind is TrajectoryKind.COMPRESSED
        if compressed and (command.time_scale != 1.0 or command.reversed):
            return False  # firmware answers ENOEXEC
        try:
            if compressed:
                pieces = pptraj.parse_compressed(self.memory, definition.offset)
            else:
                pieces = pptraj.parse_poly4d(self.memory, definition.offset, definition.n_pieces)
        except pptraj.TrajectoryFormatError as exc:
            logger.warning("start_trajectory %d refused: %s", command.trajectory_id, exc)
            return False
        trajectory = pptraj.Trajectory(
            pieces=pieces, t_begin=command.t, timescale=command.time_scale, reversed=command.reversed
        )
        if command.relative:
            initial = trajectory.segment(command.t)
            start = pptraj.evaluate_one(initial.coeffs, command.t - initial.origin)
            shift_yaw = 0.0
            if command.relative_yaw and not compressed:
                traj_yaw = hlcommander.normalize_radians(float(start.yaw[0]))
                shift_yaw = hlcommander.shortest_signed_angle(traj_yaw, hlcommander.normalize_radians(self.last_yaw))
            trajectory = pptraj.Trajectory(
                pieces=pieces,
                t_begin=command.t,
                timescale=command.time_scale,
                shift=self.last_pos - start.pos[0],
                shift_yaw=shift_yaw,
                reversed=command.reversed,
            )
        if not self._fly(trajectory, State.FLYING):
            return False
        self.trajectory_started = command.t
        return True
