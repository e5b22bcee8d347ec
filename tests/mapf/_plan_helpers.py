"""Small problems built in code for the planner tests: lattices in 3D, spheres or Crazyflie ellipsoids."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.model import Agent, Body, Problem, Roadmap

DATA = Path(__file__).resolve().parents[1] / "data" / "boox"
MAPS = Path(__file__).resolve().parents[2] / "maps"


def grid_roadmap(nx: int, ny: int, nz: int, spacing: float = 1.0, diagonals: bool = False,
                 holes: tuple[int, ...] = ()) -> Roadmap:
    """A box lattice (ids with x fastest) with 6-neighbour edges (plus xy diagonals); `holes` lose their edges."""
    idx = np.arange(nx * ny * nz).reshape(nz, ny, nx)
    pos = np.array([[x, y, z] for z in range(nz) for y in range(ny) for x in range(nx)], dtype=float) * spacing
    edges = [(idx[z, y, x], idx[z, y, x + 1]) for z in range(nz) for y in range(ny) for x in range(nx - 1)]
    edges += [(idx[z, y, x], idx[z, y + 1, x]) for z in range(nz) for y in range(ny - 1) for x in range(nx)]
    edges += [(idx[z, y, x], idx[z + 1, y, x]) for z in range(nz - 1) for y in range(ny) for x in range(nx)]
    if diagonals:
        edges += [(idx[z, y, x], idx[z, y + 1, x + 1]) for z in range(nz) for y in range(ny - 1) for x in range(nx - 1)]
        edges += [(idx[z, y, x + 1], idx[z, y + 1, x]) for z in range(nz) for y in range(ny - 1) for x in range(nx - 1)]
    edges = [(int(a), int(b)) for a, b in edges if a not in holes and b not in holes]
    return Roadmap(pos, np.array(edges, dtype=np.int64).reshape(-1, 2))


def problem(roadmap: Roadmap, ends: list[tuple[int, int]], body: Body | None = None, speed: float = 1.0) -> Problem:
    """Agents named 1, 2, … with the given (start, goal) vertices, all with one body and speed."""
    body = body or Body.sphere(0.3)
    agents = [Agent(str(i + 1), s, g, speed, body, 0.1) for i, (s, g) in enumerate(ends)]
    return Problem(roadmap, tuple(agents))
