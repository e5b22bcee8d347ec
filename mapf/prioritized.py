"""Prioritized planning with continuous-time safe-interval path planning (SIPP) for swarms of 50–200 agents.

Agents are planned one at a time (longest shortest path first); each plans against the exact motions of those
before it, and — as in revised prioritized planning (Čáp et al. 2015) — avoids the start of every agent still to
come, so no one is run over before it departs. Per vertex, the safe intervals are the times a body can sit there;
a move is checked exactly against nearby motions and departs at the earliest collision-free time (`core.motion`).
An agent that finds no plan goes first and the round restarts. Feasible plans, no optimality bound.
"""

from __future__ import annotations

import heapq
import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from core.bodies import separation_radii
from core.model import Action, Problem, Schedule
from core.motion import clear_departure, min_separation
from mapf.mdd import RoadmapGraph
from mapf.smtcbsr import SearchProgress
from mapf.status import PlanStatus

log = logging.getLogger(__name__)
log.addHandler(logging.NullHandler())

#: A departure found by bisection sits on a conflict boundary; this much later (s) keeps it strictly clear.
_NUDGE = 1.0e-7


@dataclass(frozen=True)
class PrioritizedResult:
    """Outcome of prioritized planning: solved with a schedule, or timeout."""

    status: PlanStatus
    schedule: Schedule | None
    stats: dict[str, Any] = field(default_factory=dict)


class _Reservations:
    """Motions of planned agents and the starts of agents still to plan, indexed by the vertices they come near."""

    def __init__(self, problem: Problem, reach: float) -> None:
        self.pos = problem.roadmap.positions
        self.tree = cKDTree(self.pos)
        self.reach = reach
        self.p0: list[np.ndarray] = []
        self.vel: list[np.ndarray] = []
        self.t0: list[float] = []
        self.t1: list[float] = []
        self.radii: list[np.ndarray] = []
        self.active: list[bool] = []
        self.near: list[list[int]] = [[] for _ in range(len(self.pos))]
        self._arrays: tuple[np.ndarray, ...] | None = None

    def add(self, p0: np.ndarray, p1: np.ndarray, t0: float, t1: float, radii: np.ndarray) -> int:
        """Reserve a linear motion p0 → p1 over [t0, t1] (t1 = inf: holding p0 forever); returns its index."""
        k = len(self.t0)
        dur = t1 - t0
        vel = (p1 - p0) / dur if np.isfinite(dur) and dur > 0 else np.zeros(3)
        self.p0.append(np.asarray(p0, dtype=float))
        self.vel.append(vel)
        self.t0.append(float(t0))
        self.t1.append(float(t1))
        self.radii.append(radii)
        self.active.append(True)
        mid, half = (p0 + p1) / 2, float(np.linalg.norm(p1 - p0)) / 2
        cand = np.asarray(self.tree.query_ball_point(mid, self.reach + half), dtype=np.int64)
        if cand.size:
            seg = p1 - p0
            ll = float(seg @ seg)
            rel = self.pos[cand] - p0
            s = np.clip(rel @ seg / ll, 0.0, 1.0) if ll > 0 else np.zeros(len(cand))
            d = np.linalg.norm(rel - s[:, None] * seg, axis=1)
            for v in cand[d <= self.reach].tolist():
                self.near[v].append(k)
        self._arrays = None
        return k

    def arrays(self) -> tuple[np.ndarray, ...]:
        if self._arrays is None:
            self._arrays = (np.array(self.p0).reshape(-1, 3), np.array(self.vel).reshape(-1, 3),
                            np.array(self.t0), np.array(self.t1), np.array(self.radii).reshape(-1, 3),
                            np.array(self.active, dtype=bool))
        return self._arrays

    def deactivate(self, k: int) -> None:
        self.active[k] = False
        self._arrays = None

    def activate(self, k: int) -> None:
        self.active[k] = True
        self._arrays = None

    def around(self, *vertices: int) -> np.ndarray:
        """Indices of active motions near any of the vertices."""
        idx = np.unique(np.concatenate([np.asarray(self.near[v], dtype=np.int64) for v in vertices]))
        if not idx.size:
            return idx
        return idx[self.arrays()[5][idx]]


class _AgentSearch:
    """SIPP for one agent against the reservations: safe intervals per vertex, exact departure times per edge."""

    def __init__(self, problem: Problem, graph: RoadmapGraph, res: _Reservations, i: int, to_goal: np.ndarray) -> None:
        self.pb = problem
        self.graph = graph
        self.res = res
        self.agent = problem.agents[i]
        self.radii = self.agent.body.radii
        self.h = to_goal / self.agent.speed
        self._safe: dict[int, list[tuple[float, float]]] = {}
        self._near: dict[int, np.ndarray] = {}
        self.expansions = 0
        # The reservations are fixed while this agent plans: its separation from each motion once, up front.
        self.p0, self.vel, self.t0, self.t1, radii, _ = res.arrays()
        self.c = separation_radii(np.broadcast_to(self.radii, radii.shape), radii)

    def near(self, v: int) -> np.ndarray:
        got = self._near.get(v)
        if got is None:
            got = self._near[v] = self.res.around(v)
        return got

    def safe_intervals(self, v: int) -> list[tuple[float, float]]:
        """Disjoint, sorted time intervals [lo, hi) in which the agent may sit at v."""
        got = self._safe.get(v)
        if got is not None:
            return got
        idx = self.near(v)
        intervals: list[tuple[float, float]] = []
        if idx.size:
            p0, vel, t0, t1, c = self.p0, self.vel, self.t0, self.t1, self.c[idx]
            x = self.res.pos[v]
            d0 = (p0[idx] - x) / c
            w = vel[idx] / c
            ww = np.einsum("ij,ij->i", w, w)
            dw = np.einsum("ij,ij->i", d0, w)
            dd = np.einsum("ij,ij->i", d0, d0)
            disc = dw**2 - ww * (dd - 1.0)
            moving = ww > 0
            root = np.sqrt(np.maximum(disc, 0.0))
            lo = np.where(moving, (-dw - root) / np.where(moving, ww, 1.0), -np.inf)
            hi = np.where(moving, (-dw + root) / np.where(moving, ww, 1.0), np.inf)
            hit = np.where(moving, disc > 0, dd < 1.0)
            a = np.maximum(t0[idx] + np.where(np.isfinite(lo), lo, -np.inf), t0[idx])
            b = np.minimum(t0[idx] + hi, t1[idx])
            keep = hit & (b > a)
            spans = sorted(zip(a[keep].tolist(), b[keep].tolist(), strict=True))
            cur = 0.0
            for s, e in spans:
                if s > cur:
                    intervals.append((cur, s))
                cur = max(cur, e)
            if np.isfinite(cur):
                intervals.append((cur, np.inf))
        else:
            intervals.append((0.0, np.inf))
        self._safe[v] = intervals
        return intervals

    def departure(self, u: int, w: int, dur: float, lo: float, hi: float) -> float | None:
        """Earliest τ in [lo, hi) to move u → w (taking dur) without coming too close to any reserved motion."""
        idx = np.concatenate([self.near(u), self.near(w)])
        idx = idx[(self.t0[idx] < hi + dur) & (self.t1[idx] > lo)]
        if not idx.size:
            return lo
        pos = self.res.pos
        v = (pos[w] - pos[u]) / dur
        c, q, qv, s0, s1 = self.c[idx], self.p0[idx], self.vel[idx], self.t0[idx], self.t1[idx]
        n = len(idx)
        pu, vv = np.broadcast_to(pos[u], (n, 3)), np.broadcast_to(v, (n, 3))
        tau = lo
        while tau < hi:
            sep = min_separation(pu, vv, np.full(n, tau), np.full(n, tau + dur), q, qv, s0, s1, c)
            bad = np.flatnonzero(sep < 1.0)
            if not bad.size:
                return tau
            nxt = clear_departure(pos[u], v, dur, tau, q[bad], qv[bad], s0[bad], s1[bad], c[bad])
            tau = float(nxt.max()) + _NUDGE
        return None

    def run(self, deadline: float | None) -> list[Action] | None:
        """The agent's actions from start to goal (it then stays), or None when it has none or time is up."""
        ag = self.agent
        start_iv = self.safe_intervals(ag.start)
        k0 = next((k for k, (lo, hi) in enumerate(start_iv) if lo <= 0.0 < hi), None)
        if k0 is None:
            return None
        pos = self.pb.roadmap.positions
        best: dict[tuple[int, int], float] = {(ag.start, k0): 0.0}
        parent: dict[tuple[int, int], tuple[tuple[int, int], float, float] | None] = {(ag.start, k0): None}
        # Heap entries (f, arrival, vertex, interval, move): move = None for an exact state, else a pending move
        # (from state, departure window lo, hi, duration) whose exact departure is only worked out when popped —
        # its optimistic arrival is a lower bound, so A* stays exact while most moves are never checked.
        heap: list[tuple[float, float, int, int, int, tuple | None]] = [
            (float(self.h[ag.start]), 0.0, 0, ag.start, k0, None)]
        tie = 0
        g_ptr, idx_, len_ = self.graph.indptr, self.graph.indices, self.graph.length
        while heap:
            _, g, _, u, k, move = heapq.heappop(heap)
            if move is not None:
                (pu, pk), lo, hi, dur = move
                if best.get((u, k), np.inf) <= g:
                    continue
                tau = self.departure(pu, u, dur, lo, hi)
                if tau is None:
                    continue
                arr = tau + dur
                if arr < best.get((u, k), np.inf):
                    best[(u, k)] = arr
                    parent[(u, k)] = ((pu, pk), tau, arr)
                    tie += 1
                    heapq.heappush(heap, (arr + float(self.h[u]), arr, tie, u, k, None))
                continue
            if g > best.get((u, k), np.inf):
                continue
            self.expansions += 1
            if deadline is not None and self.expansions % 256 == 0 and time.monotonic() > deadline:
                return None
            u_hi = self.safe_intervals(u)[k][1]
            if u == ag.goal and not np.isfinite(u_hi):
                return self._actions((u, k), parent, pos)
            for e in range(int(g_ptr[u]), int(g_ptr[u + 1])):
                w = int(idx_[e])
                if not np.isfinite(self.h[w]):
                    continue
                dur = float(len_[e]) / ag.speed
                for j, (w_lo, w_hi) in enumerate(self.safe_intervals(w)):
                    if w_lo >= u_hi + dur:
                        break
                    dep_lo, dep_hi = max(g, w_lo - dur), min(u_hi, w_hi - dur)
                    if dep_lo >= dep_hi or best.get((w, j), np.inf) <= dep_lo + dur:
                        continue
                    arr = dep_lo + dur
                    tie += 1
                    heapq.heappush(heap, (arr + float(self.h[w]), arr, tie, w, j, ((u, k), dep_lo, dep_hi, dur)))
        return None

    @staticmethod
    def _actions(state: tuple[int, int], parent: dict, pos: np.ndarray) -> list[Action]:
        steps = []
        while parent[state] is not None:
            prev, tau, arr = parent[state]
            steps.append((prev[0], state[0], tau, arr))
            state = prev
        steps.reverse()
        out: list[Action] = []
        t = 0.0
        for u, w, tau, arr in steps:
            if tau > t:
                out.append(Action(u, u, t, tau))
            out.append(Action(u, w, tau, arr))
            t = arr
        return out


def _search(
    problem: Problem, graph: RoadmapGraph, res: _Reservations, i: int, to_goal: np.ndarray, deadline: float | None,
    stats: dict[str, Any],
) -> list[Action] | None:
    search = _AgentSearch(problem, graph, res, i, to_goal)
    acts = search.run(deadline)
    stats["expansions"] += search.expansions
    return acts


def _pad(plan: list[Action], end: float) -> tuple[Action, ...]:
    """The plan with a final wait at its goal up to `end` (boOX pads every plan to the makespan)."""
    if plan and plan[-1].t1 < end:
        plan = [*plan, Action(plan[-1].v, plan[-1].v, plan[-1].t1, end)]
    return tuple(plan)


def plan_prioritized(
    problem: Problem, timeout: float | None = None, progress: SearchProgress | None = None,
) -> PrioritizedResult:
    """Plan agents one by one with SIPP; restart with a failed agent first until all fit or time runs out."""
    deadline = None if timeout is None else time.monotonic() + timeout
    agents = problem.agents
    n = len(agents)
    if n == 0:
        return PrioritizedResult(PlanStatus.SOLVED, Schedule(problem, ()), {"rounds": 0})
    graph = RoadmapGraph.of(problem.roadmap)
    goals = np.unique([a.goal for a in agents])
    dist = graph.distances(goals)
    to_goal = {int(g): dist[i] for i, g in enumerate(goals.tolist())}
    radii = np.array([a.body.radii for a in agents])
    reach_sep = float(separation_radii(radii[:, None, :], radii[None, :, :]).max())
    max_edge = float(problem.roadmap.edge_lengths.max()) if len(problem.roadmap.edges) else 0.0
    reach = reach_sep + max_edge / 2
    order = sorted(range(n), key=lambda i: -float(to_goal[agents[i].goal][agents[i].start]))
    stats: dict[str, Any] = {"rounds": 0, "expansions": 0, "restarts": 0}
    pos = problem.roadmap.positions
    while True:
        stats["rounds"] += 1
        res = _Reservations(problem, reach)
        start_res = {i: res.add(pos[agents[i].start], pos[agents[i].start], 0.0, np.inf, radii[i]) for i in order}
        plans: dict[int, list[Action]] = {}
        failed = None
        for done, i in enumerate(order):
            res.deactivate(start_res[i])
            acts = _search(problem, graph, res, i, to_goal[agents[i].goal], deadline, stats)
            if acts is None:
                # Its goal or way may lie at a later agent's start: plan it ignoring those (they may go first later).
                later = [start_res[j] for j in order[done + 1:]]
                for k in later:
                    res.deactivate(k)
                acts = _search(problem, graph, res, i, to_goal[agents[i].goal], deadline, stats)
                for k in later:
                    res.activate(k)
            if acts is None:
                if deadline is not None and time.monotonic() > deadline:
                    return PrioritizedResult(PlanStatus.TIMEOUT, None, stats)
                failed = i
                break
            plans[i] = acts
            for a in acts:
                res.add(pos[a.u], pos[a.v], a.t0, a.t1, radii[i])
            last_v = acts[-1].v if acts else agents[i].start
            last_t = acts[-1].t1 if acts else 0.0
            res.add(pos[last_v], pos[last_v], last_t, np.inf, radii[i])
            if progress is not None:
                progress({"planned": done + 1, "agents": n, "round": stats["rounds"]})
        if failed is None:
            makespan = max((p[-1].t1 for p in plans.values() if p), default=0.0)
            schedule = Schedule(problem, tuple(_pad(plans[i], makespan) for i in range(n)))
            return PrioritizedResult(PlanStatus.SOLVED, schedule, stats)
        log.debug("agent %s found no plan: it goes first", agents[failed].name)
        stats["restarts"] += 1
        if order[0] == failed or stats["rounds"] > 2 * n:
            stats["reason"] = f"prioritized planning gave up: agent {agents[failed].name} finds no plan"
            return PrioritizedResult(PlanStatus.TIMEOUT, None, stats)
        order = [failed] + [i for i in order if i != failed]
