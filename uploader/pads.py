"""Where each drone sits before take-off and where it lands: its pad and its landing spot on the floor.

A drone's pad is the floor spot below its start when that is safe, else the nearest free spot on a 0.3 m grid
around it; it climbs straight up to its start height there and then moves straight to its start. Its landing
spot is the floor below its goal when that is safe, else the nearest free spot: it first moves straight to above
it at its goal height, then descends. Drones are placed lowest start (goal) first, each where every stage —
climb and move to start, or move and descent — keeps it apart from the drones placed so far (exactly, see
`uploader.verticals`) and its obstacle sphere clear of the scene's boxes; so two drones never share a pad, and a
drone never lands onto another. Deterministic: the simulator places its drones on the same pads.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from core.model import Scene
from uploader.verticals import stage_separation

#: Grid step (m) of the candidate spots and the farthest (m) a spot may be from below the start or goal.
STEP, REACH = 0.3, 1.8
#: Sampling step (m) of the clearance check of a climb, descent or move (the compiler samples at ≤ 1 cm too).
SAMPLE = 0.01


@dataclass(frozen=True, eq=False)
class Pads:
    """Per drone (bundle order): its pad (n, 3) and landing spot (n, 3), both on the floor (z = 0); `problem`
    names a drone (index) for which no safe spot was found (it and the drones not yet placed then get the spots
    below their start and goal, which are not checked)."""

    pads: np.ndarray
    landings: np.ndarray
    problem: tuple[int, str] | None = None


def _offsets() -> np.ndarray:
    """Candidate horizontal offsets (k, 2), nearest first (ties in a fixed order): (0, 0) first."""
    r = round(REACH / STEP)
    g = np.arange(-r, r + 1) * STEP
    xy = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    xy = xy[np.linalg.norm(xy, axis=1) <= REACH + 1e-9]
    return xy[np.lexsort((np.arctan2(xy[:, 1], xy[:, 0]), np.round(np.linalg.norm(xy, axis=1), 9)))]


def _clear(points: list[np.ndarray], radius: float, scene: Scene | None) -> bool:
    """Whether straight paths through the points keep an obstacle sphere of `radius` off every box and the
    points' x, y inside the arena (the floor itself is where pads are)."""
    if scene is None:
        return True
    path = np.concatenate([np.linspace(a, b, max(2, int(np.ceil(np.linalg.norm(b - a) / SAMPLE)) + 1))
                           for a, b in itertools.pairwise(points)])
    lo, hi = scene.arena.lo[:2] + radius, scene.arena.hi[:2] - radius
    if np.any(path[:, :2] < lo) or np.any(path[:, :2] > hi):
        return False
    if not scene.obstacles:
        return True
    gap = np.maximum(np.maximum(scene.obstacle_lo - path[:, None], path[:, None] - scene.obstacle_hi), 0.0)
    return bool(np.linalg.norm(gap, axis=-1).min() >= radius)


def _place(tops: np.ndarray, radii: np.ndarray, obstacle_radius: np.ndarray, scene: Scene | None,
           taking_off: bool) -> tuple[np.ndarray, int | None]:
    """Floor spots (n, 3) for drones whose flight begins (taking_off) or ends at `tops`, and the first drone
    (index) with no safe spot within REACH, or None."""
    n = len(tops)
    spots = np.zeros((n, 3))
    placed: list[int] = []
    for i in np.argsort(tops[:, 2], kind="stable").tolist():
        for dx, dy in _offsets():
            spot = np.array([tops[i, 0] + dx, tops[i, 1] + dy, 0.0])
            above = np.array([spot[0], spot[1], tops[i, 2]])
            path = [spot, above, tops[i]] if taking_off else [tops[i], above, spot]
            if not _clear(path, float(obstacle_radius[i]), scene):
                continue
            idx = [*placed, i]
            spots[i] = spot
            over = np.column_stack([spots[idx, :2], tops[idx, 2]])
            stages = ((spots[idx], over), (over, tops[idx])) if taking_off else ((tops[idx], over), (over, spots[idx]))
            if all(stage_separation(a[None], b[None], radii[idx])[1] is None for a, b in stages):
                placed.append(i)
                break
        else:
            rest = [j for j in range(n) if j not in placed]
            spots[rest] = np.column_stack([tops[rest, :2], np.zeros(len(rest))])  # below, as a placeholder
            return spots, i
    return spots, None


def plan_pads(starts: np.ndarray, goals: np.ndarray, radii: np.ndarray, obstacle_radius: np.ndarray,
              scene: Scene | None, pads: np.ndarray | None = None) -> Pads:
    """Pads and landing spots for drones with these starts and goals (n, 3), body radii (n, 3) and obstacle
    radii (n,); `pads` (n, 3) where the lab put them (crazyflies.yaml's initial_position) instead of planned ones."""
    starts, goals = np.asarray(starts, float), np.asarray(goals, float)
    if pads is None:
        pads, bad_pad = _place(starts, radii, obstacle_radius, scene, taking_off=True)
    else:
        pads, bad_pad = np.asarray(pads, float).reshape(-1, 3), None
    landings, bad_landing = _place(goals, radii, obstacle_radius, scene, taking_off=False)
    problem = None
    if bad_pad is not None:
        problem = (bad_pad, f"no pad within {REACH:g} m of below its start from which it can climb and move to "
                   "its start clear of the others and the obstacles")
    elif bad_landing is not None:
        problem = (bad_landing, f"no landing spot within {REACH:g} m of below its goal clear of the others and "
                   "the obstacles")
    return Pads(pads, landings, problem)


def bundle_pads(bundle: object, pads: np.ndarray | None = None) -> Pads:
    """`plan_pads` for a bundle's drones (formats.bundle.Bundle or anything with the same drone records)."""
    drones = bundle.drones  # type: ignore[attr-defined]
    return plan_pads(np.array([d.start for d in drones], float).reshape(-1, 3),
                     np.array([d.goal for d in drones], float).reshape(-1, 3),
                     np.array([d.body_radii for d in drones], float).reshape(-1, 3),
                     np.array([d.obstacle_radius for d in drones], float),
                     getattr(bundle, "scene", None), pads)
