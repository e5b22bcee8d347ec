"""Fast-forward flights without UDP: the server's planner, controller and physics, as fast as numpy goes.

    from sim.fastforward import fly
    from sim.commands import Takeoff, GoTo, Land
    flown = fly([[Takeoff(0.0, 1.0, 2.0), GoTo(3.0, 1, 0, 1, 0, 2.0), Land(6.0, 0.0, 2.0)]], [[0, 0, 0]], noise=0)
    flown.pos[0, -1]   # where drone 0 ended, m
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.errors import InputError
from sim.batch import Batch
from sim.commands import Command, GoTo, Land, Takeoff
from sim.dynamics import yaw_of
from sim.faults import Faults
from sim.localisation import DEFAULT_LOCALISATION, Localisation
from sim.params import CRAZYFLIE_21, Vehicle
from sim.planner import State
from sim.swarm import Swarm

SETTLE = 1.0  # s flown after the last command's planned end when no duration is given
MAX_DURATION = 3600.0  # s


@dataclass(frozen=True)
class FlownStates:
    """What n drones did, sampled at every planner tick (100 Hz), k samples.

    t (k,) s; pos, vel (n, k, 3) true state, m and m/s, world frame; yaw (n, k) true, rad; est_pos, est_vel (n, k, 3)
    the state estimate the controller saw (the filter's output); sp_pos, sp_vel, sp_acc (n, k, 3) the planner's
    set-points (held at their last value while idle); motors_on (n, k) bool; vbat (n, k) V. Sample j is the
    state at t[j] and the set-point the planner produced at t[j].
    """

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    yaw: np.ndarray
    est_pos: np.ndarray
    est_vel: np.ndarray
    sp_pos: np.ndarray
    sp_vel: np.ndarray
    sp_acc: np.ndarray
    motors_on: np.ndarray
    vbat: np.ndarray


def _planned_end(command: Command) -> float:
    """The time a command's own motion ends, ignoring trajectories' lengths (unknown before parsing)."""
    if isinstance(command, Takeoff | Land | GoTo):
        return command.t + command.duration
    return command.t


def fly(
    plan: Sequence[Sequence[Command]],
    initial_positions: np.ndarray | Sequence[Sequence[float]],
    *,
    noise: float | None = None,
    localisation: str | Localisation = DEFAULT_LOCALISATION,
    seed: int = 0,
    duration: float | None = None,
    faults: Faults | None = None,
    vehicle: Vehicle = CRAZYFLIE_21,
    downwash: bool = True,
    anchors: np.ndarray | None = None,
    exact_estimate: bool = False,
    batch: Batch | None = None,
) -> FlownStates:
    """Fly `plan[i]` (commands with their times, s) on drone i starting at `initial_positions[i]` (m).

    Commands run at the first planner tick at or after their time `t`, planned from `t` exactly, as the server
    stamps a received packet. `duration` (s) defaults to the end of the last takeoff/land/go_to or the end of
    the last started trajectory, plus one second. `DefineTrajectory.data` is written to memory first.
    `noise`, `localisation`, `downwash`, `anchors`, `exact_estimate` and `batch` are the Swarm's (sim.swarm.Swarm):
    noise 0 flies ideal drones.
    """
    positions = np.asarray(initial_positions, dtype=float)
    if len(plan) != len(positions):
        raise InputError(f"plan: {len(plan)} command lists for {len(positions)} drones")
    swarm = Swarm(positions, noise=noise, localisation=localisation, seed=seed, vehicle=vehicle, faults=faults,
                  downwash=downwash, anchors=anchors, exact_estimate=exact_estimate, batch=batch)
    queues = [sorted(commands, key=lambda c: c.t) for commands in plan]
    cursors = [0] * swarm.n
    last_command = max((c.t for q in queues for c in q), default=0.0)
    end = duration if duration is not None else max((_planned_end(c) for q in queues for c in q), default=0.0)
    k_max = int(np.ceil(min(end if duration is not None else MAX_DURATION, MAX_DURATION) / swarm.period)) + 1
    records: dict[str, list[np.ndarray]] = {key: [] for key in FlownStates.__dataclass_fields__}
    for _ in range(k_max):
        t = swarm.t
        for i, queue in enumerate(queues):
            while cursors[i] < len(queue) and queue[cursors[i]].t <= t + 1e-9:
                swarm.apply(i, queue[cursors[i]])
                cursors[i] += 1
        if duration is None and t >= last_command and t >= end and _settled(swarm, t, end):
            break
        _record_state(records, swarm)
        swarm.tick()
        _record_setpoint(records, swarm)
    return FlownStates(**{key: np.stack(values, axis=1 if key != "t" else 0) for key, values in records.items()})


def _settled(swarm: Swarm, t: float, end: float) -> bool:
    """True once every drone is idle or holding the end of its trajectory, at least SETTLE s after `end`."""
    for planner in swarm.planners:
        if planner.state is not State.IDLE and planner.trajectory is not None:
            end = max(end, planner.trajectory.t_begin + planner.trajectory.duration)
    return t > end + SETTLE + 1e-9


def _record_state(records: dict[str, list[np.ndarray]], swarm: Swarm) -> None:
    records["t"].append(np.array(swarm.t))
    records["pos"].append(swarm.dynamics.pos.copy())
    records["vel"].append(swarm.dynamics.vel.copy())
    records["yaw"].append(yaw_of(swarm.dynamics.quat))  # the true yaw, as pos is the true position
    records["est_pos"].append(swarm.est_pos.copy())
    records["est_vel"].append(swarm.est_vel.copy())
    records["vbat"].append(swarm.vbat)


def _record_setpoint(records: dict[str, list[np.ndarray]], swarm: Swarm) -> None:
    records["sp_pos"].append(swarm.sp_pos.copy())
    records["sp_vel"].append(swarm.sp_vel.copy())
    records["sp_acc"].append(swarm.sp_acc.copy())
    records["motors_on"].append(swarm.motors_on.copy())
