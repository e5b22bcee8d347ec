"""Exact collision check of a schedule: every pair of time-overlapping actions of two agents, in closed form.

Positions are linear in time within an action, so the squared (scaled) distance of two agents during the overlap
of two actions is a quadratic in t; its minimum and the interval where it is below the limit are exact.

The pair's envelope (the Minkowski sum of the two bodies) is `core.bodies.separation_radii`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.bodies import separation_radii
from core.errors import InputError
from core.model import Schedule
from core.motion import closest_approach

#: Distance slack in metres. boOX prints times with 3 decimals (±0.5 ms per instant), which moves an agent at
#: 1 m/s by up to 0.5 mm; two agents approaching each other may so appear up to ~1 mm closer than boOX computed.
#: Bodies closer than the limit by no more than this are not counted as colliding.
DIST_TOL = 2.0e-3


@dataclass(frozen=True)
class Collision:
    """Two agents' actions (indices into their plans) come closer than allowed.

    `time` is the instant of closest approach, `distance` the centres' distance in metres then, `separation` the
    ellipsoid-normalised distance (1.0 = touching), and [t_enter, t_exit] the interval spent too close."""

    agent_a: int
    agent_b: int
    action_a: int
    action_b: int
    time: float
    distance: float
    separation: float
    t_enter: float
    t_exit: float

    def to_json(self, names: tuple[str, ...]) -> dict[str, object]:
        return {
            "agents": [names[self.agent_a], names[self.agent_b]],
            "actions": [self.action_a, self.action_b],
            "time": round(self.time, 6),
            "distance": round(self.distance, 6),
            "separation": round(self.separation, 6),
            "interval": [round(self.t_enter, 6), round(self.t_exit, 6)],
        }


@dataclass(frozen=True)
class Validation:
    """The verdict on a schedule: valid when no collision; boOX's makespan and sum of costs."""

    valid: bool
    makespan: float
    sum_of_costs: float
    collisions: tuple[Collision, ...]
    min_separation: float  # smallest ellipsoid-normalised distance between any two agents (inf for < 2 agents)

    def to_json(self, names: tuple[str, ...]) -> dict[str, object]:
        return {
            "valid": self.valid,
            "makespan": round(self.makespan, 6),
            "sum_of_costs": round(self.sum_of_costs, 6),
            "min_separation": None if not np.isfinite(self.min_separation) else round(self.min_separation, 6),
            "collisions": [c.to_json(names) for c in self.collisions],
        }


def validate(schedule: Schedule, tol: float = DIST_TOL) -> Validation:
    """Check every pair of agents exactly; agents stay at their goals after their last action."""
    collisions, min_sep = find_collisions(schedule, tol)
    return Validation(not collisions, schedule.makespan, schedule.sum_of_costs, collisions, min_sep)


def find_collisions(schedule: Schedule, tol: float = DIST_TOL) -> tuple[tuple[Collision, ...], float]:
    """All colliding pairs of actions (sorted by time) and the minimum normalised separation over the schedule."""
    pb = schedule.problem
    if pb.n_agents < 2:
        return (), float("inf")
    a = schedule.arrays
    n = pb.n_agents
    horizon = schedule.makespan + 1.0
    # Every agent holds its last vertex from the end of its plan to beyond the makespan (a virtual wait).
    counts = np.diff(a.offsets)
    has = counts > 0
    last = a.offsets[1:][has] - 1
    rest_pos = pb.start_positions().copy()
    rest_pos[has] = a.p1[last]
    rest_t0 = np.zeros(n)
    rest_t0[has] = a.t1[last]
    agent = np.concatenate([a.agent, np.arange(n)])
    index = np.concatenate([np.arange(len(a.agent)) - a.offsets[a.agent], counts])  # virtual wait: index = len(plan)
    t0 = np.concatenate([a.t0, rest_t0])
    t1 = np.concatenate([a.t1, np.full(n, horizon)])
    p0 = np.concatenate([a.p0, rest_pos])
    p1 = np.concatenate([a.p1, rest_pos])
    dur = t1 - t0
    vel = np.divide(p1 - p0, dur[:, None], out=np.zeros_like(p0), where=dur[:, None] > 0)

    i, j = _overlapping_pairs(t0, t1)
    keep = agent[i] != agent[j]
    i, j = i[keep], j[keep]
    radii = np.array([ag.body.radii for ag in pb.agents])
    c = separation_radii(radii[agent[i]], radii[agent[j]])
    ts = np.maximum(t0[i], t0[j])
    te = np.minimum(t1[i], t1[j])
    # Relative position in scaled coordinates: D(τ) = D0 + W τ for τ in [0, te - ts].
    d0 = ((p0[j] + vel[j] * (ts - t0[j])[:, None]) - (p0[i] + vel[i] * (ts - t0[i])[:, None])) / c
    w = (vel[j] - vel[i]) / c
    span = te - ts
    tau, dmin, ww, dw, dd = closest_approach(d0, w, span)
    min_sep = float(dmin.min()) if len(dmin) else float("inf")
    limit = 1.0 - tol / c.min(axis=1)
    hit = np.flatnonzero(dmin < limit)
    out = []
    for k in hit.tolist():
        # Interval where |D0 + W τ|² < limit²: roots of ww τ² + 2 dw τ + (dd - limit²) = 0.
        if ww[k] > 0:
            disc = np.sqrt(max(dw[k] ** 2 - ww[k] * (dd[k] - limit[k] ** 2), 0.0))
            lo, hi = (-dw[k] - disc) / ww[k], (-dw[k] + disc) / ww[k]
        else:
            lo, hi = 0.0, span[k]
        lo, hi = max(lo, 0.0), min(hi, span[k])
        ia, ib = int(i[k]), int(j[k])
        if agent[ia] > agent[ib]:
            ia, ib = ib, ia
        tmin = ts[k] + tau[k]
        dist = float(np.linalg.norm(d0[k] * c[k] + w[k] * c[k] * tau[k]))
        out.append(
            Collision(
                int(agent[ia]), int(agent[ib]), int(index[ia]), int(index[ib]),
                float(tmin), dist, float(dmin[k]), float(ts[k] + lo), float(min(ts[k] + hi, schedule.makespan)),
            )
        )
    out.sort(key=lambda col: (col.time, col.agent_a, col.agent_b))
    return tuple(out), min_sep


def _overlapping_pairs(t0: np.ndarray, t1: np.ndarray, chunk: int = 2_000_000) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j), i != j, of intervals [t0, t1] with a common stretch of positive length."""
    order = np.argsort(t0, kind="stable")
    s0, s1 = t0[order], t1[order]
    # In start order, i overlaps every later j that starts before i ends (and lasts > 0).
    hi = np.searchsorted(s0, s1, side="left")
    first = np.arange(len(s0)) + 1
    cnt = np.maximum(hi - first, 0)
    total = int(cnt.sum())
    if total == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if total > chunk * 50:
        raise InputError(f"schedule: {total} overlapping action pairs, too large to validate at once")
    ii = np.repeat(np.arange(len(s0)), cnt)
    starts = np.repeat(first - np.concatenate([[0], np.cumsum(cnt)[:-1]]), cnt)
    jj = np.arange(total) + starts
    pos = s1[jj] > s0[jj]
    pos &= s1[ii] > s0[ii]
    return order[ii[pos]], order[jj[pos]]
