"""The geofence as a pure function: where the drones are against the arena and the motion planned for the phase
they are in (take-off, move to start, trajectory, moves to the landing spots, landing); a reason per drone that
breaches it. `Flight` looks from motors on to motors off and aborts on any breach, naming the drone and phase."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: m a drone may stray beyond the arena's walls, floor and ceiling (the estimate's noise, a controller's overshoot).
ARENA_TOLERANCE = 0.25


@dataclass(frozen=True)
class PhasePlan:
    """The motion planned for one phase: its name and per drone a straight segment from `frm` to `to` (n, 3) it
    flies along (take-off and landing: the column above its pad; a move: the line between two hold points), or
    no segments where the phase's own check follows the motion (the trajectory: tracking) or none is planned."""

    name: str
    frm: np.ndarray | None = None
    to: np.ndarray | None = None


@dataclass(frozen=True)
class Fence:
    """The arena box [lo, hi] (None: unknown, no arena check) and how far (m) a drone may stray beyond it and
    from its phase's segment."""

    lo: np.ndarray | None
    hi: np.ndarray | None
    path_tolerance: float
    arena_tolerance: float = ARENA_TOLERANCE


def breaches(positions: np.ndarray, fence: Fence, plan: PhasePlan) -> dict[int, str]:
    """Per drone index (positions (n, 3), NaN when unknown: not judged here) why it breaches the fence during
    `plan`: outside the arena by more than its tolerance, or off its phase's segment by more than the path's."""
    pos = np.asarray(positions, float).reshape(-1, 3)
    known = np.all(np.isfinite(pos), axis=1)
    out: dict[int, str] = {}
    if fence.lo is not None and fence.hi is not None:
        beyond = np.maximum(np.asarray(fence.lo) - pos, pos - np.asarray(fence.hi)).max(axis=1)
        for i in np.flatnonzero(known & (beyond > fence.arena_tolerance)):
            out[int(i)] = (f"geofence: {beyond[i]:.2f} m outside the arena during {plan.name} (at {_at(pos[i])}; "
                           f"tolerance {fence.arena_tolerance:g} m)")
    if plan.frm is not None and plan.to is not None:
        off = segment_distance(pos, np.asarray(plan.frm, float), np.asarray(plan.to, float))
        for i in np.flatnonzero(known & (off > fence.path_tolerance)):
            out.setdefault(int(i), f"geofence: {off[i]:.2f} m off its planned path during {plan.name} (at "
                                   f"{_at(pos[i])}; tolerance {fence.path_tolerance:g} m)")
    return out


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (n,) from each point p (n, 3) to its segment [a, b] (n, 3 each; a == b: a point)."""
    ab = b - a
    length2 = np.einsum("ij,ij->i", ab, ab)
    s = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.where(length2 > 0, length2, 1.0), 0.0, 1.0)
    return np.asarray(np.linalg.norm(p - (a + s[:, None] * ab), axis=1))


def _at(p: np.ndarray) -> str:
    return ", ".join(f"{v:.2f}" for v in p)
