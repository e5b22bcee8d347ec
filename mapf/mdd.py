"""Continuous-time decision diagrams (MDD^R): per agent, the (vertex, time) nodes it can reach within a makespan bound.

From the start at t = 0 a move along an edge arrives at t + length/speed; waits start only at given times (ends of
known conflict intervals). A node (v, t) is kept when the goal is still reachable in time: t + h(v) ≤ bound, with
h the agent's shortest time to its goal. Nodes at one vertex are chained by waits, so an agent can wait from any
of its times at a vertex to the next. Built generation by generation with numpy (no per-node Python loop).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from core.model import Roadmap

#: Times closer than this (s) are the same node; far below the 1 ms resolution of printed schedules.
TIME_QUANTUM = 1.0e-6
#: Slack (s) when comparing a node's time with the makespan bound (float sums of edge times).
BOUND_EPS = 1.0e-9
_KEY_SHIFT = np.int64(1) << np.int64(40)  # node key = vertex · 2⁴⁰ + time in µs: up to ~1.1e6 s, 8e6 vertices


@dataclass(frozen=True, eq=False)
class RoadmapGraph:
    """The roadmap as a CSR adjacency (both directions) with edge lengths, for vectorised expansion."""

    indptr: np.ndarray  # (n + 1,)
    indices: np.ndarray  # (2m,) neighbour vertex
    length: np.ndarray  # (2m,) m

    @classmethod
    def of(cls, roadmap: Roadmap) -> RoadmapGraph:
        e, n = roadmap.edges, roadmap.n_vertices
        src = np.concatenate([e[:, 0], e[:, 1]])
        dst = np.concatenate([e[:, 1], e[:, 0]])
        lengths = np.concatenate([roadmap.edge_lengths, roadmap.edge_lengths])
        order = np.lexsort((dst, src))
        indptr = np.concatenate([[0], np.cumsum(np.bincount(src, minlength=n))]).astype(np.int64)
        return cls(indptr, dst[order].astype(np.int64), lengths[order])

    @property
    def n_vertices(self) -> int:
        return len(self.indptr) - 1

    def distances(self, sources: np.ndarray) -> np.ndarray:
        """Shortest path lengths (len(sources), n) in metres; inf where unreachable."""
        n = self.n_vertices
        rows = np.repeat(np.arange(n), np.diff(self.indptr))
        mat = csr_matrix((self.length, (rows, self.indices)), shape=(n, n))
        return np.atleast_2d(dijkstra(mat, directed=False, indices=np.asarray(sources, dtype=np.int64)))

    def expand(self, vertex: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For each vertex in `vertex` (k,), all its edges: (index into `vertex`, neighbour, edge length)."""
        counts = self.indptr[vertex + 1] - self.indptr[vertex]
        which = np.repeat(np.arange(len(vertex)), counts)
        first = np.repeat(self.indptr[vertex] - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
        entry = np.arange(int(counts.sum())) + first
        return which, self.indices[entry], self.length[entry]


def node_keys(vertex: np.ndarray, time: np.ndarray) -> np.ndarray:
    """Integer identity of (vertex, time) nodes, ordered by vertex then time."""
    return np.asarray(vertex, dtype=np.int64) * _KEY_SHIFT + np.rint(np.asarray(time) / TIME_QUANTUM).astype(np.int64)


@dataclass(frozen=True, eq=False)
class DecisionDiagram:
    """Nodes sorted by (vertex, time); arcs sorted by tail, out-arcs of node i are arcs out_ptr[i]:out_ptr[i + 1].

    `next_bound` is the smallest makespan above the bound at which a new node would enter (inf if none)."""

    vertex: np.ndarray  # (n,)
    time: np.ndarray  # (n,) s
    key: np.ndarray  # (n,) sorted
    start: int  # node index of (start, 0)
    tail: np.ndarray  # (m,) node index
    head: np.ndarray  # (m,) node index
    out_ptr: np.ndarray  # (n + 1,)
    goal_nodes: np.ndarray  # node indices at the goal vertex
    next_bound: float

    @property
    def n_nodes(self) -> int:
        return len(self.vertex)

    @property
    def n_arcs(self) -> int:
        return len(self.tail)

    def find_node(self, key: int) -> int:
        """Index of the node with this key, or -1."""
        i = int(np.searchsorted(self.key, key))
        return i if i < len(self.key) and self.key[i] == key else -1

    def find_arc(self, tail: int, head: int) -> int:
        """Index of the arc tail → head, or -1."""
        lo, hi = int(self.out_ptr[tail]), int(self.out_ptr[tail + 1])
        hit = np.flatnonzero(self.head[lo:hi] == head)
        return lo + int(hit[0]) if hit.size else -1


def build_diagram(
    graph: RoadmapGraph, speed: float, start: int, goal: int | np.ndarray, to_goal: np.ndarray,
    from_start: np.ndarray, bound: float, waits: np.ndarray, max_delay: float = np.inf,
) -> DecisionDiagram:
    """The decision diagram of one agent within `bound` (s); `goal` one vertex or the several a team member may
    end at (to_goal then the shortest time to the nearest of them).

    to_goal, from_start (n,) are shortest times (s) to the goal and from the start; waits (k, 2) rows of
    (vertex, time) where the agent may end a wait (conflict interval ends). With a finite `max_delay` (s) only
    nodes at most that late against the earliest arrival at their vertex are kept (a smaller, partial diagram;
    `next_bound` then only counts what the full diagram would)."""
    limit = bound + BOUND_EPS
    late = max_delay + BOUND_EPS
    next_bound = np.inf
    wv = waits[:, 0].astype(np.int64) if len(waits) else np.zeros(0, np.int64)
    wt = waits[:, 1] if len(waits) else np.zeros(0)
    reach = wt >= from_start[wv] - BOUND_EPS
    wv, wt = wv[reach], wt[reach]
    slack = wt + to_goal[wv]
    if np.any(slack > limit):
        next_bound = float(slack[slack > limit].min())
    keep = (slack <= limit) & (wt - from_start[wv] <= late)
    wv, wt = wv[keep], wt[keep]

    fv = np.concatenate([[start], wv]).astype(np.int64)
    ft = np.concatenate([[0.0], wt])
    fk, first = np.unique(node_keys(fv, ft), return_index=True)
    fv, ft = fv[first], ft[first]
    seen_k, seen_v, seen_t = [fk], [fv], [ft]
    known = fk
    while len(fv):
        which, nv, length = graph.expand(fv)
        nt = ft[which] + length / speed
        slack = nt + to_goal[nv]
        over = slack > limit
        if np.any(over):
            next_bound = min(next_bound, float(slack[over].min()))
        keep = ~over & (nt - from_start[nv] <= late)
        nv, nt = nv[keep], nt[keep]
        nk, first = np.unique(node_keys(nv, nt), return_index=True)
        fresh = ~np.isin(nk, known, assume_unique=True)
        fk, fv, ft = nk[fresh], nv[first][fresh], nt[first][fresh]
        if len(fk):
            seen_k.append(fk)
            seen_v.append(fv)
            seen_t.append(ft)
            known = np.union1d(known, fk)

    keys = np.concatenate(seen_k)
    order = np.argsort(keys, kind="stable")
    key = keys[order]
    vertex = np.concatenate(seen_v)[order]
    time = np.concatenate(seen_t)[order]
    n = len(key)

    # Moves: every node to each neighbour's node at the arrival time, where that node exists.
    which, nv, length = graph.expand(vertex)
    target = node_keys(nv, time[which] + length / speed)
    pos = np.minimum(np.searchsorted(key, target), n - 1)
    ok = key[pos] == target
    move_tail, move_head = which[ok], pos[ok]
    # Waits: each node to the next time at the same vertex.
    same = np.flatnonzero(vertex[1:] == vertex[:-1])
    tail = np.concatenate([move_tail, same])
    head = np.concatenate([move_head, same + 1])
    order = np.lexsort((head, tail))
    tail, head = tail[order], head[order]
    out_ptr = np.concatenate([[0], np.cumsum(np.bincount(tail, minlength=n))]).astype(np.int64)
    start_node = int(np.searchsorted(key, node_keys(np.array([start]), np.array([0.0]))[0]))
    return DecisionDiagram(
        vertex, time, key, start_node, tail, head, out_ptr, np.flatnonzero(np.isin(vertex, goal)), float(next_bound)
    )
