"""Hypothesis strategies for random roadmaps, problems and schedules (shared by the mapf tests)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st

from core.model import Action, Agent, Body, Problem, Roadmap, Schedule

coord = st.integers(-3000, 3000).map(lambda k: k / 1000)


@st.composite
def roadmaps(draw: st.DrawFn, min_vertices: int = 2, max_vertices: int = 7, two_d: bool = False) -> Roadmap:
    """A connected roadmap (a random spanning tree plus extra edges) on distinct mm-grid points."""
    n = draw(st.integers(min_vertices, max_vertices))
    z = draw(coord)
    pts = draw(st.lists(st.tuples(coord, coord, st.just(z) if two_d else coord), min_size=n, max_size=n,
                        unique=True))
    edges = [(draw(st.integers(0, i - 1)), i) for i in range(1, n)]
    extra = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), max_size=n))
    edges += [(u, v) for u, v in extra if u != v]
    return Roadmap(np.array(pts, dtype=float), np.array(edges).reshape(-1, 2))


bodies = st.one_of(
    st.integers(50, 600).map(lambda k: Body.sphere(k / 1000)),
    st.tuples(*(st.integers(50, 600),) * 3).map(lambda r: Body(np.array(r) / 1000)),
)


@st.composite
def schedules(draw: st.DrawFn, max_agents: int = 3, max_actions: int = 5, ellipsoids: bool = True) -> Schedule:
    """A random schedule on a random roadmap: per agent a walk of waits and moves, times on a 1 ms grid."""
    rm = draw(roadmaps())
    n_agents = draw(st.integers(1, max_agents))
    agents, plans = [], []
    for i in range(n_agents):
        speed = draw(st.integers(200, 2000)) / 1000
        v = draw(st.integers(0, rm.n_vertices - 1))
        start, t, plan = v, 0, []
        for _ in range(draw(st.integers(0, max_actions))):
            nb = sorted(rm.neighbours(v))
            if draw(st.booleans()):
                w = draw(st.sampled_from(nb))
                dt = math.ceil(rm.distance(v, w) / speed * 1000) + draw(st.integers(0, 500))
            else:
                w, dt = v, draw(st.integers(1, 2000))
            plan.append(Action(v, w, t / 1000, (t + dt) / 1000))
            v, t = w, t + dt
        body = draw(bodies if ellipsoids else bodies.filter(lambda b: b.is_sphere))
        agents.append(Agent(str(i + 1), start, v, speed, body, float(body.radii.max())))
        plans.append(tuple(plan))
    return Schedule(Problem(rm, tuple(agents)), tuple(plans))
