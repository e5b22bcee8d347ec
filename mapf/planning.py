"""The planner's entry point: `plan(problem, algorithm)` → PlanResult with a validated schedule and its guarantee.

Algorithms: "smtcbsr" (SMT-CBS^R, makespan-optimal, `mapf.smtcbsr`) and "prioritized" (prioritized planning with
continuous-time safe-interval search, for swarms of 50–200, `mapf.prioritized`). Instances that no plan can solve
(a goal out of reach, two goals or two starts closer than the agents' separation, agents that must pass each other on a
path or cycle) are "unsolvable" up front.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from core.errors import InputError
from mapf.status import PlanningError, PlanStatus

if TYPE_CHECKING:
    import numpy as np

    from core.model import Problem, Schedule
    from mapf.smtcbsr import SearchProgress, SearchResult

log = logging.getLogger(__name__)
log.addHandler(logging.NullHandler())

ALGORITHMS = ("smtcbsr", "prioritized")
#: Extra growth (m) of every body beyond half the margin when planning with one.
PLAN_SLACK = 0.005

GUARANTEES = {
    "smtcbsr": "makespan-optimal to 1 ms (SMT-CBS^R, waits at conflict-interval ends); on timeout or Ctrl-C the "
               "best plan found with a proven lower bound and its gap",
    "prioritized": "feasible (prioritized, no optimality bound)",
}
#: The guarantee of a plan SMT-CBS^R proved optimal.
OPTIMAL = "makespan-optimal to 1 ms (SMT-CBS^R, waits at conflict-interval ends)"


@dataclass(frozen=True)
class PlanResult:
    """Outcome of planning: a PlanStatus (solved, timeout, unsolvable), the schedule when solved, its guarantee.

    `lower_bound` (s) is a proven lower bound on the optimal makespan (None from prioritized planning); with a
    schedule, `gap` is how much longer than optimal it can be, (makespan − lower bound) / lower bound (0 when
    optimal). A search stopped by its timeout or by Ctrl-C (`interrupted`) that has a validated plan is solved,
    not optimal: status timeout means no plan at all."""

    status: PlanStatus
    schedule: Schedule | None
    optimal: bool
    guarantee: str
    makespan: float | None
    sum_of_costs: float | None
    seconds: float
    algorithm: str
    stats: dict[str, Any] = field(default_factory=dict)
    lower_bound: float | None = None
    interrupted: bool = False

    @property
    def solved(self) -> bool:
        return self.status == PlanStatus.SOLVED

    @property
    def reason(self) -> str | None:
        """Why no plan exists or none was found (unsolvable, timeout), in words; None when solved."""
        why = self.stats.get("reason")
        if why is None and self.status == PlanStatus.TIMEOUT:
            why = f"no plan found within the timeout ({self.seconds:.1f} s)"
        return None if self.solved else why

    @property
    def gap(self) -> float | None:
        if self.makespan is None or self.lower_bound is None or not self.lower_bound > 0:
            return None
        return max(self.makespan - self.lower_bound, 0.0) / self.lower_bound

    @property
    def assignment(self) -> dict[str, int]:
        """Which team member took which goal vertex (empty without teams)."""
        from mapf.teams import teams_of

        if self.schedule is None:
            return {}
        pb = self.schedule.problem
        return {pb.agents[m].name: pb.agents[m].goal for t in teams_of(pb) for m in t.members}

    def to_json(self) -> dict[str, Any]:
        """The `mapfly plan --json` record (with "assignment" {drone: goal vertex} when the scene has teams)."""
        gap = self.gap
        extra = {"assignment": self.assignment} if self.assignment else {}
        return extra | {
            "solved": self.solved, "optimal": self.optimal,
            "makespan": None if self.makespan is None else round(self.makespan, 6),
            "lower_bound": None if self.lower_bound is None else round(self.lower_bound, 6),
            "gap": None if gap is None else round(gap, 6),
            "sum_of_costs": None if self.sum_of_costs is None else round(self.sum_of_costs, 6),
            "seconds": round(self.seconds, 6), "status": self.status, "algorithm": self.algorithm,
            "guarantee": self.guarantee, "interrupted": self.interrupted, "reason": self.reason,
        }


def unsolvable_reason(problem: Problem, margin: float = 0.0) -> str | None:
    """Why no schedule can exist, when that is plain without search; else None. `margin` (m) is the planning
    margin the bodies are grown by (`with_margin`), named with its share of a distance the ends lack."""
    import numpy as np

    from core.bodies import separation_radii
    from mapf.mdd import RoadmapGraph
    from mapf.validate import DIST_TOL

    bare, problem = problem, with_margin(problem, margin)
    agents = problem.agents
    if not agents:
        return None
    graph = RoadmapGraph.of(problem.roadmap)
    starts = np.array([a.start for a in agents])
    goals = np.array([a.goal for a in agents])
    dist = graph.distances(np.unique(starts))
    row = {int(v): i for i, v in enumerate(np.unique(starts).tolist())}
    for a in agents:
        if not np.isfinite(dist[row[a.start], a.goal]):
            return f"agent {a.name}: goal vertex {a.goal} cannot be reached from start vertex {a.start}"
    radii = np.array([a.body.radii for a in agents])
    pos = problem.roadmap.positions
    for what, verts in (("goals", goals), ("starts", starts)):
        i, j = np.triu_indices(len(agents), k=1)
        c = separation_radii(radii[i], radii[j])
        sep = np.linalg.norm((pos[verts[j]] - pos[verts[i]]) / c, axis=1)
        bad = np.flatnonzero(sep < 1.0 - DIST_TOL / c.min(axis=1))
        if bad.size:
            return _too_close(bare, what, verts, int(i[bad[0]]), int(j[bad[0]]), float(sep[bad[0]]), margin)
    return _line_order(problem)


def _too_close(bare: Problem, what: str, verts: np.ndarray, ia: int, ib: int, sep: float, margin: float) -> str:
    """Two ends too close: their vertices, distance, the distance needed (the envelope and the margin's share of
    it) and the fix. `sep` is their distance in the grown bodies' separation norm (< 1)."""
    import numpy as np

    from core.bodies import separation_radii

    a, b = bare.agents[ia], bare.agents[ib]
    pos = bare.roadmap.positions
    d = pos[verts[ib]] - pos[verts[ia]]
    dist = float(np.linalg.norm(d))
    need = dist / sep if sep > 0 else float("nan")
    envelope = (dist / float(np.linalg.norm(d / separation_radii(a.body.radii, b.body.radii)))
                if dist > 0 else float("nan"))
    where = (f"{what[:-1]} vertices {verts[ia]} at {pos[verts[ia]].round(3).tolist()} and {verts[ib]} at "
             f"{pos[verts[ib]].round(3).tolist()}")
    if dist == 0:
        return (f"agents {a.name} and {b.name}: {what} at the same vertex {verts[ia]} ({pos[verts[ia]].tolist()}), "
                f"so they would collide; give each its own {what[:-1]}, or write {{near: [x, y, z]}} to snap to a "
                "free vertex")
    share = (f" = {envelope:.3f} m where the bodies' envelopes touch + {need - envelope:.3f} m from the "
             f"{margin:g} m margin (and the planner's {PLAN_SLACK:g} m slack per body)" if margin > 0 else "")
    return (f"agents {a.name} and {b.name}: {where} are {dist:.3f} m apart, closer than the {need:.3f} m their "
            f"bodies need in that direction{share}, so they would collide; move them apart, or write "
            "{near: [x, y, z]} to snap to a free vertex"
            + (", or lower the margin (defaults: {margin: …} in the scene)" if margin > 0 else ""))


def _line_order(problem: Problem) -> str | None:
    """Agents that must pass each other on a path or a cycle of the roadmap, which no plan can do.

    On a component whose vertices have degree <= 2 every agent stays on one curve, and two agents that swap their
    order along it meet at one point on the way (bodies touch): a path keeps the agents' order, a cycle their cyclic
    order. Cheap: one pass over the components, walks only on those with agents of degree <= 2."""
    import numpy as np
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rm, agents = problem.roadmap, problem.agents
    n = rm.n_vertices
    e = rm.edges
    _, label = connected_components(coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)), directed=False)
    degree = np.bincount(e.ravel(), minlength=n)
    wide = np.zeros(label.max() + 1, dtype=bool)
    np.logical_or.at(wide, label, degree > 2)
    by_component: dict[int, list[int]] = {}
    for k, a in enumerate(agents):
        by_component.setdefault(int(label[a.start]), []).append(k)
    for comp, members in by_component.items():
        if len(members) < 2 or wide[comp]:
            continue
        verts = np.flatnonzero(label == comp)
        ends = verts[degree[verts] < 2]
        cycle = len(ends) == 0
        order, prev, v = [], -1, int(ends[0] if len(ends) else verts[0])
        while True:  # walk the curve from one end (or around the cycle)
            order.append(v)
            nxt = [w for w in rm.neighbours(v) if w != prev]
            if not nxt or (cycle and len(order) == len(verts)):
                break
            prev, v = v, min(nxt)
        at = {u: i for i, u in enumerate(order)}
        by_start = sorted(members, key=lambda k: at[agents[k].start])
        by_goal = sorted(members, key=lambda k: at[agents[k].goal])
        if cycle:
            turn = by_goal.index(by_start[0])
            by_goal = by_goal[turn:] + by_goal[:turn]
        if by_start != by_goal:
            i = next(i for i, (x, y) in enumerate(zip(by_start, by_goal, strict=True)) if x != y)
            a, b = agents[by_start[i]], agents[by_goal[i]]
            shape = "cycle" if cycle else "path"
            return (f"agents {a.name} and {b.name} must pass each other on a {shape} of the roadmap (vertices "
                    f"{order[0]}…{order[-1]}, no branch to step aside): their order along it cannot change")
    return None


def with_margin(problem: Problem, margin: float) -> Problem:
    """The problem the planner searches: every body grown by half the margin plus PLAN_SLACK on each axis, so two
    equal bodies' envelope grows by margin + 2·PLAN_SLACK — room the compiler needs to round corners."""
    from core.model import Body

    if margin <= 0:
        return problem
    grow = margin / 2 + PLAN_SLACK
    agents = tuple(dataclasses.replace(a, body=Body(a.body.radii + grow)) for a in problem.agents)
    return dataclasses.replace(problem, agents=agents)


def plan(
    problem: Problem, algorithm: str = "smtcbsr", timeout: float | None = None, progress: SearchProgress | None = None,
    margin: float | None = None,
) -> PlanResult:
    """Plan collision-free schedules; every returned schedule passes `mapf.validate.validate`.

    timeout (s of wall time) turns an unfinished search into status "timeout"; progress, when given, is called
    with a dict of counters (bound, clauses, conflicts, iterations for smtcbsr; agents planned for prioritized).
    `margin` (m, default the problem's) is kept beyond every pair's envelope (see `with_margin`); the schedule
    returned belongs to `problem` itself."""
    from core.model import MAX_MARGIN, Schedule
    from mapf import prioritized
    from mapf.teams import assign, by_bottleneck, teams_of
    from mapf.validate import validate

    margin = problem.margin if margin is None else margin
    if not (math.isfinite(margin) and 0 <= margin <= MAX_MARGIN):
        raise InputError(f"margin: expected metres in 0..{MAX_MARGIN:g}, got {margin}")
    original, problem = problem, with_margin(problem, margin)
    if algorithm not in ALGORITHMS:
        raise InputError(f"unknown algorithm {algorithm!r}: expected one of {', '.join(ALGORITHMS)}")
    if timeout is not None and not timeout > 0:
        raise InputError(f"timeout: expected a positive number of seconds, got {timeout}")
    t0 = time.perf_counter()
    guarantee = GUARANTEES[algorithm]
    reason = unsolvable_reason(original, margin)
    if reason is not None:
        log.info("unsolvable: %s", reason)
        return PlanResult(PlanStatus.UNSOLVABLE, None, False, guarantee, None, None, time.perf_counter() - t0,
                          algorithm, {"reason": reason})
    lower: float | None = None
    optimal = interrupted = False
    if algorithm == "smtcbsr":
        res = _anytime(problem, timeout, progress)
        status, schedule, stats = res.status, res.schedule, res.stats.as_dict()
        lower, optimal, interrupted = res.lower_bound, res.optimal, res.interrupted
        if status == PlanStatus.UNSOLVABLE:
            stats["reason"] = "no makespan bound is satisfiable: no agent can move"
        elif schedule is not None and not optimal:
            status = PlanStatus.SOLVED  # the incumbent, validated below, with its proven gap
    else:
        pres = prioritized.plan_prioritized(by_bottleneck(problem), timeout=timeout, progress=progress)
        status, schedule, stats = pres.status, pres.schedule, pres.stats
    seconds = time.perf_counter() - t0
    if schedule is None:
        return PlanResult(status, None, False, guarantee, None, None, seconds, algorithm, stats, lower, interrupted)
    check = validate(schedule)
    ends = {i: a.goal for i, a in enumerate(schedule.problem.agents)}
    schedule = Schedule(assign(original, ends) if teams_of(original) else original, schedule.plans)
    if not check.valid:
        c = check.collisions[0]
        raise PlanningError(
            f"{algorithm} returned a schedule with {len(check.collisions)} collision(s), first agents "
            f"{problem.agents[c.agent_a].name}, {problem.agents[c.agent_b].name} at t={c.time:.3f}"
        )
    if algorithm == "smtcbsr":
        guarantee = OPTIMAL if optimal else bound_text(check.makespan, lower)
    return PlanResult(PlanStatus.SOLVED, schedule, optimal, guarantee, check.makespan, check.sum_of_costs, seconds,
                      algorithm, stats, lower, interrupted)


def bound_text(makespan: float, lower: float | None) -> str:
    """"optimum ≥ L s (proven), gap g %" for an unproven plan."""
    if lower is None or not lower > 0:
        return "feasible (no lower bound proven yet)"
    gap = max(makespan - lower, 0.0) / lower
    return f"optimum ≥ {lower:.3f} s (proven), gap {100 * gap:.1f} %"


def _anytime(problem: Problem, timeout: float | None, progress: SearchProgress | None) -> SearchResult:
    """SMT-CBS^R with the prioritized plan as its first incumbent (when prioritized finds one in time)."""
    from mapf import prioritized, smtcbsr
    from mapf.teams import by_bottleneck
    from mapf.validate import validate

    t0 = time.monotonic()
    incumbent = None
    pres = prioritized.plan_prioritized(by_bottleneck(problem), timeout=timeout)
    if pres.schedule is not None and validate(pres.schedule).valid:
        incumbent = pres.schedule
    left = None if timeout is None else max(timeout - (time.monotonic() - t0), 1e-3)
    return smtcbsr.search(problem, timeout=left, progress=progress, incumbent=incumbent)
