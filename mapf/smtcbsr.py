"""SMT-CBS^R (Surynek 2019, boOX's `smtcbsR*`) in 3D: makespan-optimal plans by lazy SAT over decision diagrams.

For a makespan bound μ each agent gets a decision diagram (`mapf.mdd`); one Boolean per node, arc and goal stay.
The formula says each agent leaves its start node and follows arcs until it stays at its goal. A model is decoded
and checked exactly (`mapf.validate.find_collisions`); each collision becomes a family of clauses (`mapf.unsafe`:
every pair of the two agents' actions on those edges whose start times collide as well, for the nodes that exist
and those added later), and the ends of its conflict intervals become wait times. Within a build the SAT solver is
incremental (learnt clauses carry over between models); variables keep their identity across builds, so the pairs
and families found carry over to every later build. (One solver across builds, the bound's clauses guarded by an
assumption literal, was several times slower with CaDiCaL here.) On UNSAT, new wait times rebuild the diagrams at
the same bound, and without any, μ rises to the smallest next reachable time of any diagram: every bound refuted is
a proven lower bound. Optimal over waits at conflict-interval ends, as boOX, to 1 ms (wait times and bounds are
rounded up by less).

Anytime: given an incumbent (the prioritized plan), the search stops as soon as the lower bound reaches it, and on
timeout or Ctrl-C returns it with the lower bound proven so far. Teams (`mapf.teams`): a member's diagram ends at any
of its team's goals, and at most one member stays at each goal.

Beyond the paper, for speed in Python: partial diagrams (nodes only a few edge times late) are tried first at each
bound — their models are models of the full formula, and UNSAT is only concluded in full; the SAT solver starts from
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
from mapf.teams import Team, assign, by_bottleneck, goal_sets, teams_of
from mapf.unsafe import Family, Motion, UnsafeIntervals, family_pairs
from mapf.validate import Collision, find_collisions

log = logging.getLogger(__name__)
log.addHandler(logging.NullHandler())

#: Distance slack (m) of the collision check inside the loop: planned plans keep (almost) the full validator
#: slack free, so schedules printed with 3-decimal times still validate when read back.
PLAN_TOL = 1.0e-6
#: Wait times are rounded up to a multiple of this (s); well below the 1 ms of printed times.
WAIT_QUANTUM = 1.0e-4
#: Smallest gap between two wait times of an agent at a vertex, as a fraction of the median edge time, once
#: conflict ends start to chase each other (see _Waits.new_waits).
LADDER_GAP = 0.2
#: Makespan candidates closer than this (s) are tried as one bound: the printed schedule resolves 1 ms, and the
#: sums of move times and rounded wait times otherwise give many candidates a fraction of a millisecond apart.
BOUND_MERGE = 1.0e-3
#: SAT solver (pysat name); chosen by measurement on empty-16-16 (see benchmarks/mapf_scaling.py).
DEFAULT_SAT = "cadical195"

#: Most pairs of actions the families forbid in one build (clauses; see _Forbidden.rebuild).
FAMILY_PAIRS_PER_BUILD = 1_000_000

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
    families: int = 0
    clauses: int = 0
    variables: int = 0
    nodes: int = 0
    arcs: int = 0

    def as_dict(self) -> dict[str, object]:
        return {
            "bounds_tried": [round(b, 6) for b in self.bounds], "builds": self.builds, "iterations": self.iterations,
            "conflicts": self.conflicts, "families": self.families, "clauses": self.clauses,
            "variables": self.variables, "nodes": self.nodes, "arcs": self.arcs}


@dataclass(frozen=True)
class SearchResult:
    """What the search ended with: solved (with a schedule), timeout or unsolvable.

    `lower_bound` (s) is proven: no schedule has a smaller makespan (within the search's model, to 1 ms). A timed
    out search still returns the incumbent it was given as `schedule`; `optimal` says the schedule is proven
    makespan-optimal; `interrupted` that Ctrl-C stopped it."""

    status: PlanStatus
    schedule: Schedule | None
    stats: SearchStats
    lower_bound: float = 0.0
    optimal: bool = False
    interrupted: bool = False


class _Vars:
    """SAT variables that keep their identity across rebuilds: per agent, nodes by key, arcs by (tail, head)
    variables, stays by their node's variable. New ones are numbered on from the last."""

    def __init__(self, n_agents: int) -> None:
        self.top = 0
        empty = (np.zeros(0, np.int64), np.zeros(0, np.int64))
        self.nodes = [empty] * n_agents
        self.arcs = [empty] * n_agents
        self.stays = [empty] * n_agents

    def intern(self, table: tuple[np.ndarray, np.ndarray], keys: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """Variables of unique `keys` (k,), new ones created: (variables, which are new, the grown table)."""
        known, var = table
        out = np.zeros(len(keys), np.int64)
        found = np.zeros(len(keys), bool)
        if len(known):
            pos = np.minimum(np.searchsorted(known, keys), len(known) - 1)
            found = known[pos] == keys
            out[found] = var[pos[found]]
        new = ~found
        k = int(new.sum())
        out[new] = self.top + 1 + np.arange(k)
        self.top += k
        if k:
            merged = np.concatenate([known, keys[new]])
            order = np.argsort(merged, kind="stable")
            table = (merged[order], np.concatenate([var, out[new]])[order])
        return out, new, table


@dataclass(frozen=True, eq=False)
class _Formula:
    """One build: the diagrams and, aligned with them, the variables of every node, arc and stay."""

    diagrams: tuple[DecisionDiagram, ...]
    node_var: tuple[np.ndarray, ...]
    arc_var: tuple[np.ndarray, ...]
    stay_var: tuple[np.ndarray, ...]  # per agent, one per goal node (d.goal_nodes order)
    stay_of_node: tuple[np.ndarray, ...]  # per agent (n,) stay index of each node, -1 if not at the goal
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

    def actions_on(self, a: int, edge: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Agent a's actions on an edge (u, v): its moves when u != v, else its waits and stays at u, as
        (variables, start times, end times; inf for the stay at the goal)."""
        d = self.diagrams[a]
        u, v = edge
        arcs = self._arcs_on(a, u, v)
        var = self.arc_var[a][arcs]
        t0, t1 = d.time[d.tail[arcs]], d.time[d.head[arcs]]
        if u == v and len(d.goal_nodes):
            goal = np.flatnonzero(d.vertex[d.goal_nodes] == u)
            if len(goal):
                var = np.concatenate([var, self.stay_var[a][goal]])
                t0 = np.concatenate([t0, d.time[d.goal_nodes[goal]]])
                t1 = np.concatenate([t1, np.full(len(goal), np.inf)])
        return var, t0, t1


def _encode(vars_: _Vars, diagrams: tuple[DecisionDiagram, ...], positions: np.ndarray
            ) -> tuple[_Formula, list[list[int]]]:
    """The build's variables (kept from earlier builds where nodes and arcs are the same) and its clauses: each
    agent starts at its start node and follows arcs until it stays at its goal."""
    clauses: list[list[int]] = []
    node_var, arc_var, stay_var, stay_of = [], [], [], []
    for a, d in enumerate(diagrams):
        n, g = d.n_nodes, len(d.goal_nodes)
        x, _, vars_.nodes[a] = vars_.intern(vars_.nodes[a], d.key)
        code = (x[d.tail] << np.int64(31)) | x[d.head]
        order = np.argsort(code, kind="stable")
        e_sorted, _, vars_.arcs[a] = vars_.intern(vars_.arcs[a], code[order])
        e = np.empty_like(e_sorted)
        e[order] = e_sorted
        s, _, vars_.stays[a] = vars_.intern(vars_.stays[a], x[d.goal_nodes])
        stay = np.full(n, -1, dtype=np.int64)
        stay[d.goal_nodes] = np.arange(g)
        node_var.append(x)
        arc_var.append(e)
        stay_var.append(s)
        stay_of.append(stay)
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
        rank = np.concatenate([np.zeros(n, np.int64), np.ones(len(e), np.int64), np.full(g, 2, np.int64)])
        order = np.lexsort((rank, owner))
        flat = lits[order].tolist()
        ends = np.cumsum(np.bincount(owner, minlength=n)).tolist()
        begin = 0
        for end in ends:
            clauses.append(flat[begin:end])
            begin = end
    formula = _Formula(diagrams, tuple(node_var), tuple(arc_var), tuple(stay_var), tuple(stay_of), positions)
    return formula, clauses


def _one_member_per_goal(formula: _Formula, teams: tuple[Team, ...]) -> list[list[int]]:
    """Each team goal is where at most one member stays (so, as many goals as members, exactly one)."""
    out: list[list[int]] = []
    for team in teams:
        for g in team.goals:
            stays = [formula.actions_on(m, (g, g))[0][np.isinf(formula.actions_on(m, (g, g))[2])]
                     for m in team.members]
            for i in range(len(stays)):
                for j in range(i + 1, len(stays)):
                    if len(stays[i]) and len(stays[j]):
                        a, b = np.meshgrid(stays[i], stays[j], indexing="ij")
                        out += (-np.stack([a.ravel(), b.ravel()], axis=1)).tolist()
    return out


def _phases(formula: _Formula, to_goal: list[np.ndarray], from_start: list[np.ndarray]) -> list[int]:
    """Preferred polarity of the build's variables: true on one family of delay-free shortest paths, false elsewhere.

    Started there, the solver repairs conflicts near direct routes instead of wandering (plans without detours)."""
    out: list[np.ndarray] = []
    for a, d in enumerate(formula.diagrams):
        fs, tg = from_start[a], to_goal[a]
        direct = tg[d.vertex[d.start]]
        on = (np.abs(d.time - fs[d.vertex]) < 1e-6) & (np.abs(d.time + tg[d.vertex] - direct) < 1e-6)
        arcs = on[d.tail] & on[d.head] & (d.vertex[d.tail] != d.vertex[d.head])
        out += [np.where(on, 1, -1) * formula.node_var[a], np.where(arcs, 1, -1) * formula.arc_var[a],
                np.where(on[d.goal_nodes], 1, -1) * formula.stay_var[a]]
    return np.concatenate(out).tolist() if out else []


@dataclass(frozen=True)
class _Decoded:
    """One agent's decoded plan: its actions and their edges, and per action (and the final stay) its variable."""

    actions: tuple[Action, ...]
    variables: tuple[int, ...]  # len(actions) + 1: the last is the stay at the goal


def _decode(formula: _Formula, model: np.ndarray, a: int) -> _Decoded:
    """Follow agent a's true arcs from its start node until a true stay."""
    d = formula.diagrams[a]
    x, e, s = formula.node_var[a], formula.arc_var[a], formula.stay_var[a]
    stay_of = formula.stay_of_node[a]
    node = d.start
    actions: list[Action] = []
    variables: list[int] = []
    while True:
        k = int(stay_of[node])
        if k >= 0 and model[s[k]]:
            variables.append(int(s[k]))
            return _Decoded(tuple(actions), tuple(variables))
        lo, hi = int(d.out_ptr[node]), int(d.out_ptr[node + 1])
        true_arcs = np.flatnonzero(model[e[lo:hi]])
        if not true_arcs.size or not model[x[node]]:
            raise PlanningError(f"SAT model breaks the diagram formula at agent {a}, node {node}")
        arc = lo + int(true_arcs[0])
        head = int(d.head[arc])
        actions.append(Action(int(d.vertex[node]), int(d.vertex[head]), float(d.time[node]), float(d.time[head])))
        variables.append(int(e[arc]))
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


class _Waits:
    """The wait times collisions give each agent (ends of conflict intervals, and when the other has passed).

    Wait times matter only once the formula is UNSAT, so they are worked out then, for all new collisions at once."""

    def __init__(self, problem: Problem, min_gap: float) -> None:
        self.problem = problem
        self.min_gap = min_gap
        self._times: dict[tuple[int, int], list[float]] = {}  # (agent, vertex) -> sorted wait times
        self.waits: list[dict[int, tuple[int, float]]] = [{} for _ in problem.agents]  # node key -> (vertex, t)
        self._radii = np.array([ag.body.radii for ag in problem.agents])
        # Delay requests (agent, other agent, vertex, p0, velocity, duration, t_from, other's p0, velocity, t0, t1).
        self._moves: list[tuple[int, int, int, np.ndarray, np.ndarray, float, float, np.ndarray, np.ndarray, float,
                                float]] = []
        self._direct: list[tuple[int, int, float, float]] = []  # (agent, vertex, t, after)
        # The same moves, to be cleared of the other's whole plan: (agent, other, vertex, p0, v, duration, t_from,
        # the other's actions).
        self._whole: list[tuple[int, int, int, np.ndarray, np.ndarray, float, float, tuple[Action, ...]]] = []

    def request(self, col: Collision, decoded: list[_Decoded]) -> None:
        """Record the delays a new collision asks of both agents (wait times, worked out on UNSAT)."""
        for me, k_me, other, k_other in ((col.agent_a, col.action_a, col.agent_b, col.action_b),
                                         (col.agent_b, col.action_b, col.agent_a, col.action_a)):
            self._request(me, decoded[me].actions, k_me, other, decoded[other].actions, k_other, col)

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


class _Forbidden:
    """The families of forbidden action pairs found so far (`mapf.unsafe`), as clauses on each build's variables."""

    def __init__(self, problem: Problem, unsafe: bool = True) -> None:
        self.problem = problem
        self.unsafe = unsafe
        self.intervals = UnsafeIntervals()
        self.families: dict[tuple[object, ...], Family] = {}
        self._pairs: list[list[int]] = []  # the colliding pairs themselves (variables keep their identity)
        self._added: set[int] = set()
        radii = np.array([ag.body.radii for ag in problem.agents])
        self._c = separation_radii(radii[:, None, :], radii[None, :, :])

    def _motion(self, agent: int, plan: tuple[Action, ...], k: int) -> tuple[tuple[int, int], Motion]:
        """Edge (u, v; (u, u) when stationary) and motion of action k of a plan (k == len: staying forever)."""
        pos = self.problem.roadmap.positions
        if k >= len(plan):
            v = plan[-1].v if plan else self.problem.agents[agent].start
            t0 = plan[-1].t1 if plan else 0.0
            return (v, v), Motion(pos[v], np.zeros(3), t0, np.inf, False)
        act = plan[k]
        if act.is_wait:
            return (act.u, act.u), Motion(pos[act.u], np.zeros(3), act.t0, act.t1, False)
        vel = (pos[act.v] - pos[act.u]) / (act.t1 - act.t0)
        return (act.u, act.v), Motion(pos[act.u], vel, act.t0, act.t1, True)

    def _clauses(self, pairs_a: np.ndarray, pairs_b: np.ndarray) -> list[list[int]]:
        """Clauses forbidding the pairs, each pair once."""
        lo, hi = np.minimum(pairs_a, pairs_b), np.maximum(pairs_a, pairs_b)
        out = []
        for va, vb, code in zip(lo.tolist(), hi.tolist(), ((lo << np.int64(32)) | hi).tolist(), strict=True):
            if code not in self._added:
                self._added.add(code)
                out.append([-va, -vb])
        return out

    def _pairs_of(self, f: Family, formula: _Formula) -> tuple[np.ndarray, np.ndarray]:
        va, sa, ea = formula.actions_on(f.a, f.ea)
        vb, sb, eb = formula.actions_on(f.b, f.eb)
        if not len(va) or not len(vb):
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        i, j = family_pairs(f, (sa, ea), (sb, eb))
        return va[i], vb[j]

    def add(self, col: Collision, decoded: list[_Decoded], formula: _Formula) -> list[list[int]] | None:
        """Clauses for a new collision: its pair and its family on this build (None if the pair was forbidden)."""
        a, b = col.agent_a, col.agent_b
        pair = self._clauses(np.array([decoded[a].variables[col.action_a]]),
                             np.array([decoded[b].variables[col.action_b]]))
        if not pair:
            return None
        self._pairs += pair
        if not self.unsafe:
            return pair
        ea, ma = self._motion(a, decoded[a].actions, col.action_a)
        eb, mb = self._motion(b, decoded[b].actions, col.action_b)
        c = self._c[a, b]
        f = self.intervals.family(a, ea, ma, b, eb, mb, c * (1.0 - PLAN_TOL / float(c.min())))
        key = (f.kind, f.a, f.ea, f.b, f.eb)
        if key in self.families:
            return pair
        self.families[key] = f
        return pair + self._clauses(*self._pairs_of(f, formula))

    def rebuild(self, formula: _Formula, deadline: _Deadline) -> list[list[int]] | None:
        """Every family's clauses on a new build, and the colliding pairs seen (None if time runs out first).

        The newest families first, up to FAMILY_PAIRS_PER_BUILD pairs: leaving some out is sound (collisions are
        still checked exactly and forbidden again when they recur), and keeps waits that multiply the nodes at a
        vertex from multiplying the clauses by the square of that."""
        codes = [(-np.array(self._pairs, dtype=np.int64).reshape(-1, 2)) @ np.array([1 << 32, 1], dtype=np.int64)]
        total = 0
        for k, f in enumerate(reversed(list(self.families.values()))):
            if k % 256 == 0 and deadline.expired():
                return None
            va, vb = self._pairs_of(f, formula)
            codes.append((np.minimum(va, vb) << np.int64(32)) | np.maximum(va, vb))
            total += len(va)
            if total > FAMILY_PAIRS_PER_BUILD:
                log.debug("rebuild: %d of %d families applied (%d pairs)", k + 1, len(self.families), total)
                break
        code = np.unique(np.concatenate(codes))
        self._added = set(code.tolist())
        return (-np.stack([code >> np.int64(32), code & np.int64(0xFFFFFFFF)], axis=1)).tolist()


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

    def solve(self, solver: Solver, assumptions: list[int] | None = None) -> bool | None:
        """solver.solve(), or None when the budget runs out first. Short calls also let Ctrl-C through as a plain
        KeyboardInterrupt between them (inside one unlimited call pysat reports it as its own error)."""
        while not self.expired():
            solver.conf_budget(self.CONFLICTS_PER_CALL)
            res = solver.solve_limited(assumptions=assumptions or [])
            if res is not None:
                return res
            if self.tick is not None:
                self.tick()
        return None


def search(
    problem: Problem, timeout: float | None = None, progress: SearchProgress | None = None, sat: str = DEFAULT_SAT,
    incumbent: Schedule | None = None, max_iterations: int | None = None, unsafe_intervals: bool = True,
) -> SearchResult:
    """Makespan-optimal schedule by SMT-CBS^R; "unsolvable" only when no bound can ever be satisfied.

    incumbent: a valid schedule of `problem` (the prioritized plan); the search returns it, proven optimal, once
    the lower bound reaches its makespan, and unproven (status timeout, with the lower bound) when time runs out,
    after `max_iterations` SAT calls, or on Ctrl-C. unsafe_intervals=False forbids only the colliding pair of each
    collision (for comparison)."""
    stats = SearchStats()
    state = {"bound": 0.0, "lower": 0.0}

    def tick() -> None:
        if progress is not None:
            progress({"bound": state["bound"], "lower_bound": state["lower"], "clauses": stats.clauses,
                      "conflicts": stats.conflicts, "iterations": stats.iterations,
                      "incumbent": incumbent.makespan if incumbent is not None else np.inf})

    def stop(status: PlanStatus, interrupted: bool = False) -> SearchResult:
        return SearchResult(status, incumbent, stats, state["lower"], False, interrupted)

    deadline = _Deadline(timeout, tick)
    agents = problem.agents
    if not agents:
        return SearchResult(PlanStatus.SOLVED, Schedule(problem, ()), stats, 0.0, True)
    graph = RoadmapGraph.of(problem.roadmap)
    goals = goal_sets(problem)
    verts = np.unique(np.concatenate([[ag.start for ag in agents], *goals]))
    dist = graph.distances(verts)
    row = {int(v): i for i, v in enumerate(verts.tolist())}
    to_goal = [dist[[row[int(g)] for g in gs]].min(axis=0) / ag.speed for gs, ag in zip(goals, agents, strict=True)]
    from_start = [dist[row[ag.start]] / ag.speed for ag in agents]
    bound = max(float(tg[ag.start]) for tg, ag in zip(to_goal, agents, strict=True))
    if teams_of(problem):  # no assignment beats the bottleneck one's longest shortest path
        fixed = by_bottleneck(problem)
        bound = max([bound] + [float(dist[row[a.goal], a.start]) / a.speed for a in fixed.agents])
    state["bound"] = state["lower"] = bound
    step = float(np.median(problem.roadmap.edge_lengths)) / min(ag.speed for ag in agents) if len(
        problem.roadmap.edges) else 1.0
    waits = _Waits(problem, LADDER_GAP * step)
    forbidden = _Forbidden(problem, unsafe_intervals)
    vars_ = _Vars(len(agents))
    small = problem.roadmap.n_vertices * len(agents) < PARTIAL_FROM
    delays = ([] if small else [f * step for f in DELAY_STEPS]) + [np.inf]
    level = 0
    try:
        while True:
            if incumbent is not None and incumbent.makespan <= state["lower"] + BOUND_MERGE:
                return SearchResult(PlanStatus.SOLVED, incumbent, stats, state["lower"], True)
            if deadline.expired():  # building a large formula takes seconds: not once time is up
                return stop(PlanStatus.TIMEOUT)
            if not stats.bounds or stats.bounds[-1] != bound:
                stats.bounds.append(bound)
            diagrams = tuple(
                build_diagram(graph, ag.speed, ag.start, goals[i], to_goal[i], from_start[i], bound,
                              waits.wait_array(i), delays[level])
                for i, ag in enumerate(agents)
            )
            formula, clauses = _encode(vars_, diagrams, problem.roadmap.positions)
            clauses += _one_member_per_goal(formula, teams_of(problem))
            family_clauses = forbidden.rebuild(formula, deadline)
            if family_clauses is None:
                return stop(PlanStatus.TIMEOUT)
            clauses += family_clauses
            del family_clauses
            stats.builds += 1
            stats.nodes = sum(d.n_nodes for d in diagrams)
            stats.arcs = sum(d.n_arcs for d in diagrams)
            stats.variables = vars_.top
            stats.clauses = len(clauses)
            log.debug("bound %.3f: %d nodes, %d arcs, %d clauses", bound, stats.nodes, stats.arcs, stats.clauses)
            if deadline.expired():
                return stop(PlanStatus.TIMEOUT)
            with Solver(name=sat, bootstrap_with=clauses) as solver:
                del clauses
                solver.set_phases(_phases(formula, to_goal, from_start))
                while True:
                    tick()
                    if max_iterations is not None and stats.iterations >= max_iterations:
                        return stop(PlanStatus.TIMEOUT)
                    res = deadline.solve(solver)
                    stats.iterations += 1
                    if res is None:
                        return stop(PlanStatus.TIMEOUT)
                    if not res:
                        break
                    model = np.zeros(vars_.top + 1, dtype=bool)
                    lits = np.array(solver.get_model(), dtype=np.int64)
                    model[lits[lits > 0]] = True
                    decoded = [_decode(formula, model, a) for a in range(len(agents))]
                    ends = {a: d.actions[-1].v for a, d in enumerate(decoded) if d.actions}
                    assigned = assign(problem, ends) if teams_of(problem) else problem
                    schedule = Schedule(assigned, tuple(d.actions for d in decoded))
                    collisions, _ = find_collisions(schedule, PLAN_TOL)
                    if not collisions:
                        makespan = schedule.makespan
                        final = Schedule(assigned, tuple(_merge_waits(d.actions, makespan) for d in decoded))
                        stats.families = len(forbidden.families)
                        if incumbent is not None and incumbent.makespan <= makespan:
                            final = incumbent
                        return SearchResult(PlanStatus.SOLVED, final, stats, min(state["lower"], final.makespan),
                                            True)
                    added = 0
                    for col in collisions:
                        new = forbidden.add(col, decoded, formula)
                        if new is None:
                            continue
                        added += 1
                        waits.request(col, decoded)
                        solver.append_formula(new)
                        stats.clauses += len(new)
                    stats.conflicts += added
                    stats.families = len(forbidden.families)
                    if added == 0:
                        raise PlanningError("SMT-CBS^R: a collision repeats an already forbidden pair of actions")
            if level + 1 < len(delays):
                level += 1  # the partial diagrams are UNSAT: allow later nodes before any conclusion
                continue
            fresh = waits.new_waits()
            if any(t >= from_start[a][v] - BOUND_EPS and t + to_goal[a][v] <= bound + BOUND_EPS
                   for a, v, t in fresh):
                continue
            above = [t + to_goal[a][v] for a, v, t in fresh if t >= from_start[a][v] - BOUND_EPS]
            nxt = min([d.next_bound for d in diagrams] + above)
            if not np.isfinite(nxt):
                return SearchResult(PlanStatus.UNSOLVABLE, None, stats, np.inf)
            state["lower"] = float(nxt)  # every makespan below the next candidate is refuted
            bound = float(nxt) + BOUND_MERGE  # candidates within BOUND_MERGE above the next one join it
            state["bound"] = bound
            level = 0
    except KeyboardInterrupt:
        return stop(PlanStatus.TIMEOUT, interrupted=True)
