"""Small hand-built schedules for compiler tests (real model objects, no planner needed)."""

from __future__ import annotations

import numpy as np

from core.model import CRAZYFLIE_BODY, Action, Agent, Box, Problem, Roadmap, Scene, Schedule


def grid_roadmap(nx: int, ny: int, spacing: float = 1.0, z: float = 1.0) -> Roadmap:
    """A 4-connected nx × ny lattice at height z; vertex id = y * nx + x."""
    pos = [[x * spacing, y * spacing, z] for y in range(ny) for x in range(nx)]
    edges = [(y * nx + x, y * nx + x + 1) for y in range(ny) for x in range(nx - 1)]
    edges += [(y * nx + x, (y + 1) * nx + x) for y in range(ny - 1) for x in range(nx)]
    return Roadmap(np.array(pos, dtype=float), np.array(edges))


def crossing(scene: bool = True, obstacles: tuple[Box, ...] = ()) -> Schedule:
    """Two drones crossing the centre of a 3 × 3 lattice (1 m spacing), the second waiting 0.5 s for the first."""
    rm = grid_roadmap(3, 3)
    agents = (
        Agent("1", 3, 5, 1.0, CRAZYFLIE_BODY, 0.15),
        Agent("2", 1, 7, 1.0, CRAZYFLIE_BODY, 0.15),
    )
    sc = Scene(Box([-0.5, -0.5, 0.0], [2.5, 2.5, 2.0]), obstacles) if scene else None
    pb = Problem(rm, agents, sc)
    plans = (
        (Action(3, 4, 0.0, 1.0), Action(4, 5, 1.0, 2.0)),
        (Action(1, 1, 0.0, 1.5), Action(1, 4, 1.5, 2.5), Action(4, 7, 2.5, 3.5)),
    )
    return Schedule(pb, plans)
