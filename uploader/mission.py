"""A bundle's whole mission as the fast-forward simulator's commands: what `Flight` sends, pad to pad, on its clock.

`Flight` takes off from the pads (`uploader.pads`), moves to the starts, starts the trajectories at T0, holds
`settle` s, moves the drones whose landing spot is not below their goal to above it, and lands; this lays the same
commands out in time with the same durations (FlightOptions' speeds, `min_motion` and `settle`), so
`sim.fastforward.fly` flies the whole flight, motors on to motors off, in a fraction of real time (benchmarks,
tests where real time is not the point). The failure paths are not here: they are `Flight`'s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.commands import DefineTrajectory, GoTo, Land, StartTrajectory, Takeoff, TrajectoryKind
from uploader.flight import (
    DOWN,
    LANDING,
    MOVE_TO_START,
    TAKE_OFF,
    TO_LANDING_SPOTS,
    TRAJECTORY,
    FlightOptions,
)
from uploader.pads import GivenPads, Pads, bundle_pads


@dataclass(frozen=True, eq=False)
class Mission:
    """Per drone its commands (times in s from the take-off): `takeoff` (climb and move to start), `trajectory`
    (define and start it at `t0`) and `landing` (from `landing_at`: move above the landing spot, land); where it
    sits at first (n, 3) and the pads. `timeline` says when each stage begins (s since T0, as run.json has it),
    `end` (s from the take-off) when the last motor stops."""

    takeoff: tuple[tuple[Any, ...], ...]
    trajectory: tuple[tuple[Any, ...], ...]
    landing: tuple[tuple[Any, ...], ...]
    initial: np.ndarray
    pads: Pads
    t0: float
    end: float
    timeline: dict[str, float] = field(default_factory=dict)

    @property
    def commands(self) -> tuple[tuple[Any, ...], ...]:
        """Every drone's commands, take-off to landing (for `sim.fastforward.fly`)."""
        return tuple((*a, *b, *c) for a, b, c in zip(self.takeoff, self.trajectory, self.landing, strict=True))


def mission_commands(bundle: Any, options: FlightOptions | None = None, given: GivenPads | None = None,
                     trajectory_id: int = 1, landing_at: float | None = None) -> Mission:
    """The whole flight of `bundle` (a formats.bundle.Bundle or alike) as fast-forward commands; the landing
    begins `landing_at` s from the take-off (default: `settle` s after the trajectories end, as `Flight` does)."""
    opts = options or FlightOptions()
    pads = bundle_pads(bundle, given)
    drones = bundle.drones
    starts = np.array([d.start for d in drones], float).reshape(-1, 3)
    goals = np.array([d.goal for d in drones], float).reshape(-1, 3)
    climb = float((starts[:, 2] - pads.pads[:, 2]).max())
    t_up = max(opts.min_motion, climb / opts.takeoff_speed)
    t_move = max(opts.min_motion, float(np.linalg.norm(starts[:, :2] - pads.pads[:, :2], axis=1).max())
                 / opts.move_speed)
    up_end = t_up + opts.settle
    t0 = up_end + t_move + opts.settle
    after = t0 + float(bundle.duration) + opts.settle if landing_at is None else landing_at
    moving = ~np.all(np.isclose(pads.landings[:, :2], goals[:, :2]), axis=1)
    t_over = max(opts.min_motion, float(np.linalg.norm(pads.landings[:, :2] - goals[:, :2], axis=1).max())
                 / opts.move_speed) if moving.any() else 0.0
    land_at = after + (t_over + opts.settle if moving.any() else 0.0)
    t_land = max(opts.min_motion, float(goals[:, 2].max()) / opts.land_speed)
    takeoff, trajectory, landing = [], [], []
    for i, d in enumerate(drones):
        kind = TrajectoryKind.COMPRESSED if d.format == "compressed" else TrajectoryKind.POLY4D
        takeoff.append((Takeoff(0.0, float(starts[i, 2]), t_up), GoTo(up_end, *map(float, starts[i]), 0.0, t_move)))
        trajectory.append((DefineTrajectory(0.0, trajectory_id, 0, d.n_pieces, kind, bytes(d.data)),
                           StartTrajectory(t0, trajectory_id)))
        over = (GoTo(after, float(pads.landings[i, 0]), float(pads.landings[i, 1]), float(goals[i, 2]), 0.0, t_over),)
        landing.append((*(over if moving[i] else ()), Land(land_at, float(pads.landings[i, 2]), t_land)))
    timeline = {TAKE_OFF: -t0, MOVE_TO_START: up_end - t0, TRAJECTORY: 0.0}
    if moving.any():
        timeline[TO_LANDING_SPOTS] = after - t0
    timeline |= {LANDING: land_at - t0, DOWN: land_at + t_land - t0}
    return Mission(tuple(takeoff), tuple(trajectory), tuple(landing), pads.pads.copy(), pads, t0, land_at + t_land,
                   timeline)
