"""Where each drone sits before take-off and where it lands: its pad and its landing spot.

A drone's pad is the one named for it (`GivenPads`: the scene's `pad:`, or any other source such as
crazyflies.yaml), else a free pad of the scene's `pads:` list (nearest below its start first), else the floor spot
below its start when that is safe, else the nearest free spot on a 0.3 m grid around it; it climbs straight up to
its start height there and then moves straight to its start. Its landing spot is a free pad of the scene's (named
or listed, nearest below its goal first) when the scene lists pads, else the floor below its goal when that is
safe, else the nearest free spot: it first moves straight to above it at its goal height, then descends. Drones
with a named pad are placed first, then lowest start (goal) first, each where every stage — climb and move to
start, or move and descent — keeps it apart from the drones placed so far (exactly, see `compiler.verticals`,
every pair's envelope grown by the bundle's margin) and its obstacle sphere, plus the margin, clear of the
scene's boxes and side walls; so two drones never share a pad, and a drone never lands onto another.
Deterministic: the simulator places its drones on the same pads.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from compiler.verticals import stage_separation
from core.model import Scene
from core.spots import REACH
from core.spots import offsets as spot_offsets

#: Sampling step (m) of the clearance check of a climb, descent or move (the compiler samples at ≤ 1 cm too).
SAMPLE = 0.01


@dataclass(frozen=True, eq=False)
class Pads:
    """Per drone (bundle order): its pad (n, 3) and landing spot (n, 3); `problem` names a drone (index) for
    which no safe spot was found (it and the drones not yet placed then get the spots below their start and
    goal, which are not checked)."""

    pads: np.ndarray
    landings: np.ndarray
    problem: tuple[int, str] | None = None


@dataclass(frozen=True, eq=False)
class GivenPads:
    """Pads named from outside the planner: `by_drone` maps a drone's name to its own pad (x, y, z), `shared`
    (k, 3) lists pads any drone may use (None: no list, the free floor is used). From the scene
    (`scene_pads`), crazyflies.yaml or a script; `merged` combines two sources."""

    by_drone: Mapping[str, np.ndarray] = field(default_factory=dict)
    shared: np.ndarray | None = None

    @classmethod
    def at(cls, names: Sequence[str], positions: np.ndarray) -> GivenPads:
        """Each named drone's own pad at its position (n, 3), e.g. where crazyflies.yaml says the robot sits."""
        return cls({n: np.asarray(p, float) for n, p in zip(names, np.asarray(positions, float), strict=True)})

    def merged(self, other: GivenPads | None) -> GivenPads:
        """These pads with `other`'s on top: its per-drone pads win, the shared lists are joined."""
        if other is None:
            return self
        lists = [s for s in (self.shared, other.shared) if s is not None]
        return GivenPads({**self.by_drone, **other.by_drone}, np.concatenate(lists) if lists else None)


def scene_pads(scene: Scene | None) -> GivenPads:
    """The pads a scene names: per agent (`pad:`) and for anyone (`pads:`)."""
    pads = () if scene is None else scene.pads
    own = {p.drone: p.position for p in pads if p.drone is not None}
    shared = [p.position for p in pads if p.drone is None]
    return GivenPads(own, np.array(shared, float).reshape(-1, 3) if shared else None)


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


def _candidates(top: np.ndarray, own: np.ndarray, shared: np.ndarray | None, free: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Spots (k, 3) to try for a drone whose flight begins or ends at `top`, best first, and each one's row in
    `shared` (−1: not a shared pad): its own pad (when finite), else the free shared pads nearest below `top`
    first, else the grid around below it."""
    if np.all(np.isfinite(own)):
        return own[None], np.array([-1])
    if shared is not None:
        rows = np.flatnonzero(free)
        rows = rows[np.argsort(np.linalg.norm(shared[rows, :2] - top[:2], axis=1), kind="stable")]
        return shared[rows], rows
    off = spot_offsets()
    return np.column_stack([top[:2] + off, np.zeros(len(off))]), np.full(len(off), -1)


@dataclass(frozen=True, eq=False)
class PadDrones:
    """The drones pads are planned for (bundle order): starts and goals (n, 3), body radii (n, 3), obstacle
    radii (n,) and names (default 1, 2, …)."""

    starts: np.ndarray
    goals: np.ndarray
    radii: np.ndarray
    obstacle_radius: np.ndarray
    names: tuple[str, ...] = ()

    @classmethod
    def of(cls, records: Sequence[Any]) -> PadDrones:
        """From drone records with start, goal, body_radii, obstacle_radius and name (formats.bundle.BundleDrone)."""
        return cls(np.array([d.start for d in records], float).reshape(-1, 3),
                   np.array([d.goal for d in records], float).reshape(-1, 3),
                   np.array([d.body_radii for d in records], float).reshape(-1, 3),
                   np.array([d.obstacle_radius for d in records], float), tuple(d.name for d in records))


@dataclass(frozen=True)
class _Keep:
    """What every stage keeps clear of: the scene's boxes and walls (None: free space), `margin` m beyond every
    envelope and obstacle radius."""

    scene: Scene | None
    margin: float


def _place(tops: np.ndarray, drones: PadDrones, keep: _Keep, taking_off: bool, own: np.ndarray,
           shared: np.ndarray | None) -> tuple[np.ndarray, int | None]:
    """Spots (n, 3) for drones whose flight begins (taking_off) or ends at `tops`, and the first drone (index)
    with no safe spot, or None. `own` (n, 3) is each drone's named pad (NaN: none); `shared` the pads anyone may
    take (None: the floor grid)."""
    radii, obstacle_radius, scene, margin = drones.radii, drones.obstacle_radius, keep.scene, keep.margin
    n = len(tops)
    spots = np.zeros((n, 3))
    placed: list[int] = []
    free = np.ones(0 if shared is None else len(shared), bool)  # rows of `shared` not in use
    named = np.all(np.isfinite(own), axis=1)
    for i in np.lexsort((tops[:, 2], ~named)).tolist():  # named pads first, then lowest first
        for spot, row in zip(*_candidates(tops[i], own[i], shared, free), strict=True):
            above = np.array([spot[0], spot[1], tops[i, 2]])
            path = [spot, above, tops[i]] if taking_off else [tops[i], above, spot]
            if not _clear(path, float(obstacle_radius[i]) + margin, scene):
                continue
            idx = [*placed, i]
            spots[i] = spot
            over = np.column_stack([spots[idx, :2], tops[idx, 2]])
            stages = ((spots[idx], over), (over, tops[idx])) if taking_off else ((tops[idx], over), (over, spots[idx]))
            if all(stage_separation(a[None], b[None], radii[idx], margin)[1] is None for a, b in stages):
                placed.append(i)
                if row >= 0:
                    free[row] = False
                break
        else:
            rest = [j for j in range(n) if j not in placed]
            spots[rest] = np.column_stack([tops[rest, :2], np.zeros(len(rest))])  # below, as a placeholder
            return spots, i
    return spots, None


def plan_pads(drones: PadDrones, scene: Scene | None, margin: float = 0.0, given: GivenPads | None = None) -> Pads:
    """Pads and landing spots for `drones`, keeping `margin` m beyond every envelope and obstacle radius;
    `given` names pads (per drone name, and shared)."""
    starts, goals = np.asarray(drones.starts, float), np.asarray(drones.goals, float)
    n = len(starts)
    given = given or GivenPads()
    names = list(drones.names) or [str(i + 1) for i in range(n)]
    own = np.array([given.by_drone.get(name, np.full(3, np.nan)) for name in names], float).reshape(n, 3)
    keep = _Keep(scene, margin)
    pads, bad_pad = _place(starts, drones, keep, True, own, given.shared)
    landing_pads = None
    if given.shared is not None:  # a scene that lists its pads lands on them (on any drone's, each once)
        landing_pads = np.concatenate([given.shared, own[np.all(np.isfinite(own), axis=1)]])
    landings, bad_landing = _place(goals, drones, keep, False, np.full((n, 3), np.nan), landing_pads)
    problem = None
    clear = f"clear of the others and the obstacles (margin {margin:g} m)"
    if bad_pad is not None:
        if np.all(np.isfinite(own[bad_pad])):
            at = ", ".join(f"{v:g}" for v in own[bad_pad])
            problem = (bad_pad, f"its pad ({at}): cannot climb from it and move to its start {clear}")
        else:
            where = "no free pad of the scene's" if given.shared is not None else \
                f"no pad within {REACH:g} m of below its start"
            problem = (bad_pad, f"{where} from which it can climb and move to its start {clear}")
    elif bad_landing is not None:
        where = "no free pad of the scene's" if landing_pads is not None else \
            f"no landing spot within {REACH:g} m of below its goal"
        problem = (bad_landing, f"{where} {clear}")
    return Pads(pads, landings, problem)


def bundle_margin(bundle: object) -> float:
    """The margin (m) a bundle was compiled to keep: its manifest's margins.margin (another bundle-like object, a
    hover plan or a test's: its `margin` attribute, else 0)."""
    margins = getattr(getattr(bundle, "manifest", None), "margins", None)  # formats.bundle.Manifest
    margin = getattr(margins if margins is not None else bundle, "margin", 0.0)
    ok = isinstance(margin, int | float) and not isinstance(margin, bool) and np.isfinite(margin) and margin > 0
    return float(margin) if ok else 0.0


def bundle_pads(bundle: object, given: GivenPads | None = None) -> Pads:
    """`plan_pads` for a bundle's drones (formats.bundle.Bundle or anything with the same drone records) with
    its margin and its scene's pads, and `given` pads from another source on top (they win per drone)."""
    scene = getattr(bundle, "scene", None)
    return plan_pads(PadDrones.of(bundle.drones), scene, bundle_margin(bundle),  # type: ignore[attr-defined]
                     scene_pads(scene).merged(given))
