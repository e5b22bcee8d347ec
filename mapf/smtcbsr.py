"""SMT-CBS^R (Surynek 2019, boOX's `smtcbsR*`) in 3D: makespan-optimal plans by lazy SAT over decision diagrams.

For a makespan bound μ each agent gets a decision diagram (`mapf.mdd`); one Boolean per node, arc and goal stay.
The formula says each agent leaves its start node and follows arcs until it stays at its goal. A model is decoded
and checked exactly (`mapf.validate.find_collisions`); each collision becomes a clause forbidding the pair of actions
and the ends of its conflict intervals become wait times. While the formula stays satisfiable the incremental
solver keeps its learnt clauses; on UNSAT, new wait times rebuild the diagrams at the same bound, and without any,
μ rises to the smallest next reachable time of any diagram. Optimal over waits at conflict-interval ends, as boOX,
to 1 ms (wait times and bounds are rounded up by less).

Beyond the paper, for speed in Python: partial diagrams (nodes only a few edge times late) are tried first at each
bound — their models are models of the full formula, and UNSAT is only concluded in full; a collision also forbids
the same-edge actions of each side at other times that hit the other's action; the SAT solver starts from
polarities on the direct routes; and an agent's wait times at one vertex keep a minimum gap, which stops conflict
ends from chasing each other up in ever smaller steps.
"""

from __future__ import annotations

import bisect
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pysat.solvers import Solver

from core.bodies import separation_radii
from core.model import Action, Problem, Schedule
from core.motion import clear_departure, min_separation
from mapf.mdd import BOUND_EPS, DecisionDiagram, RoadmapGraph, build_diagram, node_keys
from mapf.status import PlanningError, PlanStatus
from mapf.validate import Collision, find_collisions

log = logging.getLogger(__name__)
log.addHandler(logging.NullHandler())

#: Distance slack (m) of the collision check inside the loop: planned plans keep (almost) the full validator
#: slack free, so schedules printed with 3-decimal times still validate when read back.
PLAN_TOL = 1.0e-6
#: Wait times are rounded up to a multiple of this (s); well below the 1 ms of printed times.
WAIT_QUANTUM = 1.0e-4
#: Smallest gap between two wait times of an agent at a vertex, as a fraction of the median edge time, once
#: conflict ends start to chase each other (see _Conflicts.new_waits).
LADDER_GAP = 0.2
#: Makespan candidates closer than this (s) are tried as one bound: the printed schedule resolves 1 ms, and the
#: sums of move times and rounded wait times otherwise give many candidates a fraction of a millisecond apart.
BOUND_MERGE = 1.0e-3
#: SAT solver (pysat name); chosen by measurement on empty-16-16 (see benchmarks/mapf_scaling.py).
DEFAULT_SAT = "cadical195"

#: Partial diagrams tried first at each bound: nodes at most this many (median) edge times late, then all.
#: A model of a partial diagram is a model of the full one, so optimality is kept; UNSAT is only concluded in full.
DELAY_STEPS = (3.0, 8.0)
#: Partial diagrams only pay off from this many (vertex, agent) pairs; smaller problems go straight to full ones.
PARTIAL_FROM = 2000

SearchProgress = Callable[[dict[str, float]], None]


@dataclass
class SearchStats:
    """Counters of one SMT-CBS^R run."""

    bounds: list[float] = field(default_factory=list)
    builds: int = 0
    iterations: int = 0
    conflicts: int = 0
    clauses: int = 0
    variables: int = 0
    nodes: int = 0
    arcs: int = 0

    def as_dict(self) -> dict[str, object]:
        return {
            "bounds_tried": [round(b, 6) for b in self.bounds], "builds": self.builds, "iterations": self.iterations,
            "conflicts": self.conflicts, "clauses": self.clauses, "variables": self.variables,
            "nodes": self.nodes, "arcs": self.arcs,
        }


@dataclass(frozen=True)
class SearchResult:
    """What the search ended with: solved (with a schedule), timeout or unsolvable."""

    status: PlanStatus
    schedule: Schedule | None
    stats: SearchStats


# Identity of an action across rebuilds: (agent, tail node key, head node key); head -1 for staying at the goal.
ActionKey = tuple[int, int, int]


@dataclass(frozen=True, eq=False)
class _Formula:
    """Variable layout of one build: per agent the first variable of its nodes, arcs and stays."""

    diagrams: tuple[DecisionDiagram, ...]
    node_base: np.ndarray
    arc_base: np.ndarray
    stay_base: np.ndarray
    stay_of_node: tuple[np.ndarray, ...]  # per agent (n,) stay index of each node, -1 if not at the goal
    n_vars: int
    positions: np.ndarray  # roadmap vertex positions (n, 3)
    _by_edge: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    def _arcs_on(self, a: int, u: int, v: int) -> np.ndarray:
        """Indices of agent a's arcs from vertex u to vertex v (moves along one edge, or waits when u == v)."""
        d = self.diagrams[a]
        got = self._by_edge.get(a)
        if got is None:
            code = d.vertex[d.tail] * len(self.positions) + d.vertex[d.head]
            order = np.argsort(code, kind="stable")
            got = self._by_edge[a] = (code[order], order)
        code, order = got
        want = u * len(self.positions) + v
        return order[np.searchsorted(code, want, "left"): np.searchsorted(code, want, "right")]

    def vars_of(self, keys: np.ndarray) -> np.ndarray:
        """Variables of many actions (k, 3) rows of (agent, tail key, head key or -1); 0 where not in the build."""
        out = np.zeros(len(keys), dtype=np.int64)
        for a, d in enumerate(self.diagrams):
            rows = np.flatnonzero(keys[:, 0] == a)
            if not rows.size or not d.n_nodes:
                continue
            tk, hk = keys[rows, 1], keys[rows, 2]
            tail = np.minimum(np.searchsorted(d.key, tk), d.n_nodes - 1)
            ok = d.key[tail] == tk
            stay = hk < 0
            s = self.stay_of_node[a][tail]
            out[rows[ok & stay & (s >= 0)]] = self.stay_base[a] + s[ok & stay & (s >= 0)]
            head = np.minimum(np.searchsorted(d.key, hk), d.n_nodes - 1)
            ok &= ~stay & (d.key[head] == hk)
            code = d.tail * d.n_nodes + d.head  # arcs are sorted by (tail, head)
            want = tail * d.n_nodes + head
            arc = np.minimum(np.searchsorted(code, want), max(d.n_arcs - 1, 0))
            ok &= (d.n_arcs > 0) & (code[arc] == want) if d.n_arcs else np.zeros_like(ok)
            out[rows[ok]] = self.arc_base[a] + arc[ok]
        return out

    def variants(self, key: ActionKey, other: tuple[np.ndarray, np.ndarray, float, float], c: np.ndarray,
                 limit: float) -> list[ActionKey]:
        """Actions of key's agent along the same edge (or waits, or stays at the same vertex) at any time of the
        diagram that collide with the other's motion (p0, velocity, t0, t1): one collision forbids them all."""
        a, tk, hk = key
        d = self.diagrams[a]
        tail = d.find_node(tk)
        u = int(d.vertex[tail])
        if hk < 0:
            nodes = d.goal_nodes
            t0, t1 = d.time[nodes], np.full(len(nodes), np.inf)
            vel = np.zeros((len(nodes), 3))
            keys = [(a, int(k), -1) for k in d.key[nodes].tolist()]
        else:
            v = int(d.vertex[d.find_node(hk)])
            arcs = self._arcs_on(a, u, v)
            t0, t1 = d.time[d.tail[arcs]], d.time[d.head[arcs]]
            step = self.positions[v] - self.positions[u]
            vel = step[None, :] / (t1 - t0)[:, None]
            keys = list(zip([a] * len(arcs), d.key[d.tail[arcs]].tolist(), d.key[d.head[arcs]].tolist(), strict=True))
        k = len(t0)
        qb, vb, tb0, tb1 = other
        sep = min_separation(np.broadcast_to(self.positions[u], (k, 3)), vel, t0, t1, np.broadcast_to(qb, (k, 3)),
                             np.broadcast_to(vb, (k, 3)), np.full(k, tb0), np.full(k, tb1),
                             np.broadcast_to(c, (k, 3)))
        return [keys[i] for i in np.flatnonzero(sep < limit).tolist()]

    def var(self, key: ActionKey) -> int:
        """Variable of an action in this build, or 0 when the diagrams do not contain it."""
        a, tk, hk = key
        d = self.diagrams[a]
        tail = d.find_node(tk)
        if tail < 0:
            return 0
        if hk < 0:
            s = int(self.stay_of_node[a][tail])
            return int(self.stay_base[a]) + s if s >= 0 else 0
        head = d.find_node(hk)
        arc = d.find_arc(tail, head) if head >= 0 else -1
        return int(self.arc_base[a]) + arc if arc >= 0 else 0


def _encode(diagrams: tuple[DecisionDiagram, ...], positions: np.ndarray) -> tuple[_Formula, list[list[int]]]:
    """Variables and clauses saying: each agent starts at its start node and follows arcs until it stays at its goal."""
    clauses: list[list[int]] = []
    node_base, arc_base, stay_base, stay_of = [], [], [], []
    nxt = 1
    for d in diagrams:
        n, m, g = d.n_nodes, d.n_arcs, len(d.goal_nodes)
        xb, eb, sb = nxt, nxt + n, nxt + n + m
        nxt += n + m + g
        node_base.append(xb)
        arc_base.append(eb)
        stay_base.append(sb)
        stay = np.full(n, -1, dtype=np.int64)
        stay[d.goal_nodes] = np.arange(g)
        stay_of.append(stay)
        x = xb + np.arange(n)
        e = eb + np.arange(m)
        s = sb + np.arange(g)
        clauses.append([int(x[d.start])])
        # An arc (or stay) implies its end nodes.
        imp = np.concatenate([
            np.stack([-e, x[d.head]], axis=1), np.stack([-e, x[d.tail]], axis=1),
            np.stack([-s, x[d.goal_nodes]], axis=1),
        ])
        clauses.extend(imp.tolist())
        # A node in the plan is left by one of its arcs, or is the goal where the agent stays.
        owner = np.concatenate([np.arange(n), d.tail, d.goal_nodes])
        lits = np.concatenate([-x, e, s])
        rank = np.concatenate([np.zeros(n, np.int64), np.ones(m, np.int64), np.full(g, 2, np.int64)])
        order = np.lexsort((rank, owner))
        flat = lits[order].tolist()
        ends = np.cumsum(np.bincount(owner, minlength=n)).tolist()
        begin = 0
        for end in ends:
            clauses.append(flat[begin:end])
            begin = end
    formula = _Formula(
        diagrams, np.array(node_base), np.array(arc_base), np.array(stay_base), tuple(stay_of), nxt - 1, positions
    )
    return formula, clauses


def _phases(formula: _Formula, to_goal: list[np.ndarray], from_start: list[np.ndarray]) -> list[int]:
    """Preferred polarity of every variable: true on one family of delay-free shortest paths, false elsewhere.

    Started there, the solver repairs conflicts near direct routes instead of wandering (plans without detours)."""
    phases = -np.arange(1, formula.n_vars + 1)
    for a, d in enumerate(formula.diagrams):
        fs, tg = from_start[a], to_goal[a]
        direct = tg[d.vertex[d.start]]
        on = (np.abs(d.time - fs[d.vertex]) < 1e-6) & (np.abs(d.time + tg[d.vertex] - direct) < 1e-6)
        arcs = on[d.tail] & on[d.head] & (d.vertex[d.tail] != d.vertex[d.head])
        xb, eb, sb = int(formula.node_base[a]), int(formula.arc_base[a]), int(formula.stay_base[a])
        phases[xb - 1 + np.flatnonzero(on)] *= -1
        phases[eb - 1 + np.flatnonzero(arcs)] *= -1
        phases[sb - 1 + np.flatnonzero(on[d.goal_nodes])] *= -1
    return phases.tolist()


@dataclass(frozen=True)
class _Decoded:
    """One agent's decoded plan: actions, their identity keys, and the stay's key."""

    actions: tuple[Action, ...]
    keys: tuple[ActionKey, ...]  # len(actions) + 1: the last is the stay at the goal


def _decode(formula: _Formula, model: np.ndarray, a: int) -> _Decoded:
    """Follow agent a's true arcs from its start node until a true stay."""
    d = formula.diagrams[a]
    xb, eb, sb = int(formula.node_base[a]), int(formula.arc_base[a]), int(formula.stay_base[a])
    stay_of = formula.stay_of_node[a]
    node = d.start
    actions: list[Action] = []
    keys: list[ActionKey] = []
    while True:
        s = int(stay_of[node])
        if s >= 0 and model[sb + s]:
            keys.append((a, int(d.key[node]), -1))
            return _Decoded(tuple(actions), tuple(keys))
        lo, hi = int(d.out_ptr[node]), int(d.out_ptr[node + 1])
        true_arcs = np.flatnonzero(model[eb + lo: eb + hi])
        if not true_arcs.size or not model[xb + node]:
            raise PlanningError(f"SAT model breaks the diagram formula at agent {a}, node {node}")
        head = int(d.head[lo + int(true_arcs[0])])
        actions.append(Action(int(d.vertex[node]), int(d.vertex[head]), float(d.time[node]), float(d.time[head])))
        keys.append((a, int(d.key[node]), int(d.key[head])))
        node = head


def _merge_waits(plan: tuple[Action, ...], end: float) -> tuple[Action, ...]:
    """Consecutive waits joined into one, and a final wait at the goal up to `end` (boOX pads to the makespan)."""
    out: list[Action] = []
    for act in plan:
        if out and act.is_wait and out[-1].is_wait:
            out[-1] = Action(act.u, act.v, out[-1].t0, act.t1)
        else:
            out.append(act)
    if out and out[-1].t1 < end:
        if out[-1].is_wait:
            out[-1] = Action(out[-1].u, out[-1].v, out[-1].t0, end)
        else:
            out.append(Action(out[-1].v, out[-1].v, out[-1].t1, end))
    return tuple(out)


class _Conflicts:
    """Collisions seen so far, as forbidden action pairs, and the wait times they give each agent.

    Wait times matter only once the formula is UNSAT, so they are worked out then, for all new collisions at once."""

    def __init__(self, problem: Problem, min_gap: float) -> None:
        self.problem = problem
        self.min_gap = min_gap
        self._times: dict[tuple[int, int], list[float]] = {}  # (agent, vertex) -> sorted wait times
        self.pairs: list[tuple[ActionKey, ActionKey]] = []
        self._seen_pairs: set[tuple[ActionKey, ActionKey]] = set()
        self.waits: list[dict[int, tuple[int, float]]] = [{} for _ in problem.agents]  # node key -> (vertex, t)
        self._radii = np.array([ag.body.radii for ag in problem.agents])
        # Delay requests (agent, other agent, vertex, p0, velocity, duration, t_from, other's p0, velocity, t0, t1).
        self._moves: list[tuple[int, int, int, np.ndarray, np.ndarray, float, float, np.ndarray, np.ndarray, float,
                                float]] = []
        self._direct: list[tuple[int, int, float, float]] = []  # (agent, vertex, t, after)
        # The same moves, to be cleared of the other's whole plan: (agent, other, vertex, p0, v, duration, t_from,
        # the other's actions).
        self._whole: list[tuple[int, int, int, np.ndarray, np.ndarray, float, float, tuple[Action, ...]]] = []

    def add(self, col: Collision, decoded: list[_Decoded]) -> tuple[ActionKey, ActionKey] | None:
        """Record a collision: the pair of actions (None if already known) and the delays it asks for."""
        ka = decoded[col.agent_a].keys[col.action_a]
        kb = decoded[col.agent_b].keys[col.action_b]
        pair = (ka, kb)
        if pair in self._seen_pairs:
            return None
        self._seen_pairs.add(pair)
        self.pairs.append(pair)
        for me, k_me, other, k_other in ((col.agent_a, col.action_a, col.agent_b, col.action_b),
                                         (col.agent_b, col.action_b, col.agent_a, col.action_a)):
            self._request(me, decoded[me].actions, k_me, other, decoded[other].actions, k_other, col)
        return pair

    def generalise(
        self, formula: _Formula, col: Collision, decoded: list[_Decoded], pair: tuple[ActionKey, ActionKey],
    ) -> list[tuple[int, int]]:
        """Variable pairs to forbid for a new collision: the pair itself, and each side's same-edge variants at
        other times against the other side's action (recorded for rebuilds too)."""
        ka, kb = pair
        c = separation_radii(self._radii[col.agent_a], self._radii[col.agent_b])
        limit = 1.0 - PLAN_TOL / float(c.min())
        motion_a = self._motion(col.agent_a, decoded[col.agent_a].actions, col.action_a)
        motion_b = self._motion(col.agent_b, decoded[col.agent_b].actions, col.action_b)
        found = [pair]
        found += [(x, kb) for x in formula.variants(ka, motion_b, c, limit) if x != ka]
        found += [(ka, y) for y in formula.variants(kb, motion_a, c, limit) if y != kb]
        out = []
        for p in found:
            if p is not pair:
                if p in self._seen_pairs:
                    continue
                self._seen_pairs.add(p)
                self.pairs.append(p)
            va, vb = formula.var(p[0]), formula.var(p[1])
            if va and vb:
                out.append((va, vb))
        return out

    def _motion(self, agent: int, plan: tuple[Action, ...], k: int) -> tuple[np.ndarray, np.ndarray, float, float]:
        """Position at start, velocity, start and end time of action k of a plan (k == len: staying forever)."""
        pos = self.problem.roadmap.positions
        if k >= len(plan):
            v = plan[-1].v if plan else self.problem.agents[agent].start
            t0 = plan[-1].t1 if plan else 0.0
            return pos[v], np.zeros(3), t0, np.inf
        act = plan[k]
        dur = act.t1 - act.t0
        vel = (pos[act.v] - pos[act.u]) / dur if dur > 0 and not act.is_wait else np.zeros(3)
        return pos[act.u], vel, act.t0, act.t1

    def _request(
        self, me: int, plan: tuple[Action, ...], k: int, other: int, other_plan: tuple[Action, ...], k_other: int,
        col: Collision,
    ) -> None:
        """Ask for the end of `me`'s conflict interval: a later departure of its move (or of the move before).

        Also: depart when the other's action ends. Those times are sums of move times, as a plan that lets the
        other pass first has them; without them, conflict ends would creep up the bound in ever smaller steps."""
        qb, vb, tb0, tb1 = self._motion(other, other_plan, k_other)
        if k < len(plan) and not plan[k].is_wait:
            p0, vel, t0, t1 = self._motion(me, plan, k)
            self._moves.append((me, other, plan[k].u, p0, vel, t1 - t0, t0, qb, vb, tb0, tb1))
            self._whole.append((me, other, plan[k].u, p0, vel, t1 - t0, t0, other_plan))
            if np.isfinite(tb1):
                self._direct.append((me, plan[k].u, tb1, t0))
            return
        # Stationary (a wait, or the stay at the goal): arrive once the other has passed — delay the move in.
        if not np.isfinite(tb1):
            return
        j = k - 1
        while j >= 0 and plan[j].is_wait:
            j -= 1
        if j >= 0:
            act = plan[j]
            self._direct.append((me, act.u, col.t_exit - (act.t1 - act.t0), act.t0))
            self._direct.append((me, act.u, tb1 - (act.t1 - act.t0), act.t0))

    def _clear_of_plan(self, me: int, other: int, p0: np.ndarray, vel: np.ndarray, dur: float, t: float,
                       other_plan: tuple[Action, ...]) -> float:
        """Earliest departure ≥ t of a move that avoids every action of the other agent's plan (and its stay):
        a wait long enough to let the other pass for good, so the chase of one conflict end after another
        (each a little later) is cut short."""
        motions = [self._motion(other, other_plan, k) for k in range(len(other_plan) + 1)]
        q = np.array([m[0] for m in motions])
        qv = np.array([m[1] for m in motions])
        s0 = np.array([m[2] for m in motions])
        s1 = np.array([m[3] for m in motions])
        c = np.broadcast_to(separation_radii(self._radii[me], self._radii[other]), q.shape)
        n = len(motions)
        pa, va = np.broadcast_to(p0, (n, 3)), np.broadcast_to(vel, (n, 3))
        for _ in range(len(motions) + 1):
            sep = min_separation(pa, va, np.full(n, t), np.full(n, t + dur), q, qv, s0, s1, c)
            bad = np.flatnonzero(sep < 1.0 - 1e-9)
            if not bad.size:
                return t
            t = float(clear_departure(p0, vel, dur, t, q[bad], qv[bad], s0[bad], s1[bad], c[bad]).max())
            if not np.isfinite(t):
                return t
        return np.inf

    def new_waits(self) -> list[tuple[int, int, float]]:
        """Wait times (agent, vertex, t) from the requests since the last call that no diagram has yet."""
        found = list(self._direct)
        if self._moves:
            me, other, vert, p0, vel, dur, t0, qb, vb, tb0, tb1 = (
                np.array(col) for col in zip(*self._moves, strict=True))
            c = separation_radii(self._radii[me], self._radii[other])
            clear = clear_departure(p0, vel, dur, t0, qb, vb, tb0, tb1, c)
            found += list(zip(me.tolist(), vert.tolist(), clear.tolist(), t0.tolist(), strict=True))
        for me_, other_, vertex, p0_, vel_, dur_, t0_, other_plan in self._whole:
            found.append((me_, vertex, self._clear_of_plan(me_, other_, p0_, vel_, dur_, t0_, other_plan), t0_))
        self._moves.clear()
        self._direct.clear()
        self._whole.clear()
        out = []
        for agent, vertex, t_exact, after in found:
            if not (np.isfinite(t_exact) and t_exact > after):
                continue
            # Later by under WAIT_QUANTUM, never earlier: conflict ends found from both sides of a pair (or with
            # float noise) fall on one time, instead of near-duplicate nodes that would multiply without end.
            t = float(np.ceil(t_exact / WAIT_QUANTUM - 1e-3) * WAIT_QUANTUM)
            # Conflict ends can chase each other up in tiny steps (each wait makes the next collision end a little
            # later). Within `min_gap` above a known wait, wait `min_gap` longer than it instead: later, so still
            # past the conflict, and the chase needs at most bound / min_gap steps.
            times = self._times.setdefault((agent, vertex), [])
            i = bisect.bisect_right(times, t)
            if i and times[i - 1] < t < times[i - 1] + self.min_gap:
                t = float(np.ceil((times[i - 1] + self.min_gap) / WAIT_QUANTUM - 1e-3) * WAIT_QUANTUM)
            key = int(node_keys(np.array([vertex]), np.array([t]))[0])
            if key not in self.waits[agent]:
                self.waits[agent][key] = (vertex, t)
                bisect.insort(times, t)
                out.append((agent, vertex, t))
        return out

    def wait_array(self, agent: int) -> np.ndarray:
        w = self.waits[agent]
        return np.array(list(w.values()), dtype=float).reshape(-1, 2)


class _Deadline:
    """Wall-clock budget, checked between SAT calls of a bounded number of conflicts (CaDiCaL cannot interrupt);
    between two calls `tick` reports progress, so that a long SAT search shows it is alive."""

    #: Conflicts per SAT call between two looks at the clock.
    CONFLICTS_PER_CALL = 20_000

    def __init__(self, timeout: float | None, tick: Callable[[], None] | None = None) -> None:
        self.end = None if timeout is None else time.monotonic() + timeout
        self.tick = tick

    def expired(self) -> bool:
        return self.end is not None and time.monotonic() >= self.end

    def solve(self, solver: Solver) -> bool | None:
        """solver.solve(), or None when the budget runs out first. Short calls also let Ctrl-C through as a plain
        KeyboardInterrupt between them (inside one unlimited call pysat reports it as its own error)."""
        while not self.expired():
            solver.conf_budget(self.CONFLICTS_PER_CALL)
            res = solver.solve_limited()
            if res is not None:
                return res
            if self.tick is not None:
                self.tick()
        return None


def search(
    problem: Problem, timeout: float | None = None, progress: SearchProgress | None = None, sat: str = DEFAULT_SAT,
) -> SearchResult:
    """Makespan-optimal schedule by SMT-CBS^R; "unsolvable" only when no bound can ever be satisfied."""
    stats = SearchStats()
    bound = 0.0

    def tick() -> None:
        if progress is not None:
            progress({"bound": bound, "clauses": stats.clauses, "conflicts": stats.conflicts,
                      "iterations": stats.iterations})

    deadline = _Deadline(timeout, tick)
    agents = problem.agents
    if not agents:
        return SearchResult(PlanStatus.SOLVED, Schedule(problem, ()), stats)
    graph = RoadmapGraph.of(problem.roadmap)
    verts = np.unique([v for ag in agents for v in (ag.start, ag.goal)])
    dist = graph.distances(verts)
    row = {int(v): i for i, v in enumerate(verts.tolist())}
    to_goal = [dist[row[ag.goal]] / ag.speed for ag in agents]
    from_start = [dist[row[ag.start]] / ag.speed for ag in agents]
    bound = max(float(tg[ag.start]) for tg, ag in zip(to_goal, agents, strict=True))
    step = float(np.median(problem.roadmap.edge_lengths)) / min(ag.speed for ag in agents) if len(
        problem.roadmap.edges) else 1.0
    conflicts = _Conflicts(problem, LADDER_GAP * step)
    small = problem.roadmap.n_vertices * len(agents) < PARTIAL_FROM
    delays = ([] if small else [f * step for f in DELAY_STEPS]) + [np.inf]
    level = 0

    while True:
        if not stats.bounds or stats.bounds[-1] != bound:
            stats.bounds.append(bound)
        diagrams = tuple(
            build_diagram(graph, ag.speed, ag.start, ag.goal, to_goal[i], from_start[i], bound,
                          conflicts.wait_array(i), delays[level])
            for i, ag in enumerate(agents)
        )
        formula, clauses = _encode(diagrams, problem.roadmap.positions)
        stats.builds += 1
        stats.nodes = sum(d.n_nodes for d in diagrams)
        stats.arcs = sum(d.n_arcs for d in diagrams)
        stats.variables = formula.n_vars
        if conflicts.pairs:
            keys = np.array(conflicts.pairs, dtype=np.int64).reshape(-1, 6)
            vars_a, vars_b = formula.vars_of(keys[:, :3]), formula.vars_of(keys[:, 3:])
            both = (vars_a > 0) & (vars_b > 0)
            clauses.extend(np.stack([-vars_a[both], -vars_b[both]], axis=1).tolist())
        stats.clauses = len(clauses)
        log.debug("bound %.3f: %d nodes, %d arcs, %d clauses", bound, stats.nodes, stats.arcs, stats.clauses)
        if deadline.expired():
            return SearchResult(PlanStatus.TIMEOUT, None, stats)
        with Solver(name=sat, bootstrap_with=clauses) as solver:
            del clauses
            solver.set_phases(_phases(formula, to_goal, from_start))
            while True:
                tick()
                res = deadline.solve(solver)
                stats.iterations += 1
                if res is None:
                    return SearchResult(PlanStatus.TIMEOUT, None, stats)
                if not res:
                    break
                model = np.zeros(formula.n_vars + 1, dtype=bool)
                lits = np.array(solver.get_model(), dtype=np.int64)
                model[lits[lits > 0]] = True
                decoded = [_decode(formula, model, a) for a in range(len(agents))]
                schedule = Schedule(problem, tuple(d.actions for d in decoded))
                collisions, _ = find_collisions(schedule, PLAN_TOL)
                if not collisions:
                    makespan = schedule.makespan
                    final = Schedule(problem, tuple(_merge_waits(d.actions, makespan) for d in decoded))
                    return SearchResult(PlanStatus.SOLVED, final, stats)
                added = new_clauses = 0
                for col in collisions:
                    pair = conflicts.add(col, decoded)
                    if pair is None:
                        continue
                    added += 1
                    for va, vb in conflicts.generalise(formula, col, decoded, pair):
                        solver.add_clause([-va, -vb])
                        new_clauses += 1
                stats.conflicts += added
                stats.clauses += new_clauses
                if added == 0:
                    raise PlanningError("SMT-CBS^R: a collision repeats an already forbidden pair of actions")
        if level + 1 < len(delays):
            level += 1  # the partial diagrams are UNSAT: allow later nodes before any conclusion
            continue
        fresh = conflicts.new_waits()
        if any(t >= from_start[a][v] - BOUND_EPS and t + to_goal[a][v] <= bound + BOUND_EPS for a, v, t in fresh):
            continue
        above = [t + to_goal[a][v] for a, v, t in fresh if t >= from_start[a][v] - BOUND_EPS]
        nxt = min([d.next_bound for d in diagrams] + above)
        if not np.isfinite(nxt):
            return SearchResult(PlanStatus.UNSOLVABLE, None, stats)
        bound = float(nxt) + BOUND_MERGE  # candidates within BOUND_MERGE above the next one join it
        level = 0
