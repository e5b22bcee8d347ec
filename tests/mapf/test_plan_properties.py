"""Property tests on small random 3D instances: SMT-CBS^R against a brute-force search, and both planners valid.

The brute force enumerates every joint plan without waits (each agent walks edge after edge and stays at its goal
when it last arrives) and keeps the smallest makespan the exact validator accepts (with no distance slack). Such
plans are paths of the SMT-CBS^R decision diagrams, so its optimal makespan can be no larger; and no schedule can
beat the longest shortest path."""

from __future__ import annotations

import numpy as np
from _plan_helpers import grid_roadmap, problem
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from core.model import CRAZYFLIE_BODY, Action, Body, Problem, Schedule
from mapf.mdd import RoadmapGraph
from mapf.planning import plan, unsolvable_reason
from mapf.validate import find_collisions, validate

MAX_MOVES = 4
#: SMT-CBS^R is makespan-optimal to the 1 ms of printed schedules (wait times and bounds are rounded up by less).
RESOLUTION = 1.0e-3


def walks(pb: Problem, i: int, horizon: float) -> list[tuple[Action, ...]]:
    """Agent i's wait-free walks from start to goal (ending there) that arrive by `horizon`, at most MAX_MOVES moves."""
    ag, rm = pb.agents[i], pb.roadmap
    out: list[tuple[Action, ...]] = []

    def go(v: int, t: float, acts: tuple[Action, ...]) -> None:
        if v == ag.goal:
            out.append(acts)
        if len(acts) == MAX_MOVES:
            return
        for w in sorted(rm.neighbours(v)):
            t1 = t + rm.distance(v, w) / ag.speed
            if t1 <= horizon + 1e-9:
                go(w, t1, (*acts, Action(v, w, t, t1)))

    go(ag.start, 0.0, ())
    return out


def _end(plan_: tuple[Action, ...]) -> float:
    return plan_[-1].t1 if plan_ else 0.0


def brute_force_makespan(pb: Problem, horizon: float) -> float | None:
    """Smallest makespan of a collision-free joint wait-free plan arriving by `horizon`, or None.

    Candidate makespans (walk arrival times) in increasing order; for each, a joint choice of walks arriving by
    then whose every pair the validator accepts (pairs checked once, on demand)."""
    n = pb.n_agents
    cands = [sorted(walks(pb, i, horizon), key=_end) for i in range(n)]
    ends = [np.array([_end(w) for w in c]) for c in cands]
    cache: dict[tuple[int, int, int, int], bool] = {}

    def ok(i: int, a: int, j: int, b: int) -> bool:
        key = (i, a, j, b)
        if key not in cache:
            sub = Problem(pb.roadmap, (pb.agents[i], pb.agents[j]))
            collisions, _ = find_collisions(Schedule(sub, (cands[i][a], cands[j][b])), tol=0.0)
            cache[key] = not collisions
        return cache[key]

    def extend(chosen: list[int], m: float) -> bool:
        i = len(chosen)
        if i == n:
            return True
        for a in np.flatnonzero(ends[i] <= m + 1e-9).tolist():
            if all(ok(j, chosen[j], i, a) for j in range(i)) and extend([*chosen, a], m):
                return True
        return False

    for m in sorted(set(np.concatenate(ends).tolist())):
        if all(np.any(e <= m + 1e-9) for e in ends) and extend([], m):
            return m
    return None


@st.composite
def instances(draw: st.DrawFn) -> Problem:
    shape = draw(st.sampled_from([(3, 2, 1), (2, 2, 2), (3, 2, 2), (3, 3, 1)]))
    diagonals = draw(st.booleans())
    crazyflie = draw(st.booleans())
    spacing = 0.6 if crazyflie else 1.0  # layers at the Crazyflies' vertical separation (see the report's gaps)
    rm = grid_roadmap(*shape, spacing=spacing, diagonals=diagonals)
    body = CRAZYFLIE_BODY if crazyflie else Body.sphere(draw(st.sampled_from([0.2, 0.3, 0.45])))
    k = draw(st.integers(2, 3))
    verts = list(range(rm.n_vertices))
    starts = draw(st.permutations(verts))[:k]
    goals = draw(st.permutations(verts))[:k]
    assume(all(s != g for s, g in zip(starts, goals, strict=True)))
    return problem(rm, list(zip(starts, goals, strict=True)), body, speed=0.5 if crazyflie else 1.0)


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(instances())
def test_smtcbsr_matches_or_beats_brute_force(pb: Problem) -> None:
    assume(unsolvable_reason(pb) is None)
    graph = RoadmapGraph.of(pb.roadmap)
    dist = graph.distances(np.array([a.start for a in pb.agents]))
    lower = max(dist[i, a.goal] / a.speed for i, a in enumerate(pb.agents))
    step = float(pb.roadmap.edge_lengths.max()) / pb.agents[0].speed
    bf = brute_force_makespan(pb, lower + step)
    res = plan(pb, timeout=20)
    if bf is not None:
        assert res.status == "solved"
    if res.status != "solved":
        return
    assert validate(res.schedule).valid
    assert res.makespan >= lower - 1e-9
    if bf is not None:
        assert res.makespan <= bf + RESOLUTION
        if bf <= lower + 1e-9:
            assert abs(res.makespan - lower) < RESOLUTION


@settings(max_examples=30, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(instances())
def test_prioritized_plans_validate(pb: Problem) -> None:
    assume(unsolvable_reason(pb) is None)
    res = plan(pb, "prioritized", timeout=20)
    assert res.status in ("solved", "timeout")
    if res.status == "solved":
        assert validate(res.schedule).valid
        assert res.guarantee.startswith("feasible")
        assert not res.optimal
