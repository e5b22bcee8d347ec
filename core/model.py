"""The MAPF^R model: scene, roadmap, agents, problem and schedule — immutable, typed, validated on construction.

Units: metres, seconds, metres per second; world frame x, y, z with z up.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from core.errorbudget import DEFAULT_POSITIONING, Positioning
from core.errors import ModelError

#: boOX prints times with 3 decimals, so each printed instant is off by ≤ 0.5 ms and a duration by ≤ 1 ms.
#: Checks that compare times (speed limits, contiguity) allow this much slack.
TIME_TOL = 1.0e-3


def _frozen(values: object, shape: tuple[int | None, ...], name: str, dtype: type = float) -> np.ndarray:
    """A read-only array of the given shape (None = any length), or a ModelError naming `name`."""
    try:
        arr: np.ndarray = np.array(values, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name}: expected numbers of shape {shape}") from exc
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)):
        if not (arr.size == 0 and len(shape) == 2):
            raise ModelError(f"{name}: expected shape {shape}, got {arr.shape}")
        arr = arr.reshape(0, shape[1] or 0)
    if dtype is float and not np.all(np.isfinite(arr)):
        raise ModelError(f"{name}: expected finite numbers")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Box:
    """An axis-aligned box [lo, hi] in metres (an obstacle or the arena)."""

    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self) -> None:
        lo = _frozen(self.lo, (3,), "box lo")
        hi = _frozen(self.hi, (3,), "box hi")
        if np.any(hi <= lo):
            raise ModelError(f"box: expected lo < hi on every axis, got lo={lo.tolist()} hi={hi.tolist()}")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @property
    def size(self) -> np.ndarray:
        """Edge lengths (3,)."""
        return self.hi - self.lo

    @property
    def center(self) -> np.ndarray:
        """Centre point (3,)."""
        return (self.hi + self.lo) / 2

    def inflated(self, margin: float) -> Box:
        """The box grown by `margin` on every side (negative shrinks)."""
        return Box(self.lo - margin, self.hi + margin)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Euclidean distance from each point (…, 3) to the box; 0 inside."""
        d = np.maximum(np.maximum(self.lo - points, points - self.hi), 0.0)
        return np.linalg.norm(d, axis=-1)


@dataclass(frozen=True, eq=False)
class Pad:
    """A take-off and landing spot the scene names (x, y, z): for one drone (`drone`, its name) or for any (None)."""

    position: np.ndarray
    drone: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _frozen(self.position, (3,), "pad"))


@dataclass(frozen=True, eq=False)
class Scene:
    """The space: an arena box, the obstacle boxes inside it and the pads the drones take off from and land on."""

    arena: Box
    obstacles: tuple[Box, ...] = ()
    name: str = ""
    pads: tuple[Pad, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        object.__setattr__(self, "pads", tuple(self.pads))

    @cached_property
    def obstacle_lo(self) -> np.ndarray:
        """Lower corners of all obstacles, (k, 3)."""
        return np.array([b.lo for b in self.obstacles]).reshape(-1, 3)

    @cached_property
    def obstacle_hi(self) -> np.ndarray:
        """Upper corners of all obstacles, (k, 3)."""
        return np.array([b.hi for b in self.obstacles]).reshape(-1, 3)

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point (…, 3) to the nearest obstacle or arena wall; negative outside the arena."""
        pts = np.asarray(points, dtype=float)
        to_wall = np.minimum(pts - self.arena.lo, self.arena.hi - pts).min(axis=-1)
        if not self.obstacles:
            return to_wall
        d = np.maximum(np.maximum(self.obstacle_lo - pts[..., None, :], pts[..., None, :] - self.obstacle_hi), 0.0)
        to_box = np.linalg.norm(d, axis=-1).min(axis=-1)
        return np.minimum(to_wall, to_box)


@dataclass(frozen=True, eq=False)
class Roadmap:
    """Vertices with positions (n, 3) in metres and undirected straight edges (m, 2), stored with i < j."""

    positions: np.ndarray
    edges: np.ndarray

    def __post_init__(self) -> None:
        pos = _frozen(self.positions, (None, 3), "roadmap positions")
        e = np.array(self.edges, dtype=np.int64).reshape(-1, 2)
        n = len(pos)
        if e.size and (e.min() < 0 or e.max() >= n):
            raise ModelError(f"roadmap edge: vertex id out of range 0..{n - 1}")
        if np.any(e[:, 0] == e[:, 1]):
            raise ModelError(f"roadmap edge: self-loop at vertex {int(e[e[:, 0] == e[:, 1]][0, 0])}")
        e = np.unique(np.sort(e, axis=1), axis=0) if e.size else e
        lengths = np.linalg.norm(pos[e[:, 1]] - pos[e[:, 0]], axis=1)
        if np.any(lengths == 0):
            raise ModelError("roadmap edge: joins two vertices at the same position")
        e.setflags(write=False)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "edges", e)

    @property
    def n_vertices(self) -> int:
        return len(self.positions)

    @cached_property
    def _adjacency(self) -> tuple[frozenset[int], ...]:
        adj: list[set[int]] = [set() for _ in range(self.n_vertices)]
        for i, j in self.edges.tolist():
            adj[i].add(j)
            adj[j].add(i)
        return tuple(frozenset(a) for a in adj)

    def neighbours(self, v: int) -> frozenset[int]:
        """Vertices joined to `v` by an edge."""
        return self._adjacency[v]

    def has_edge(self, u: int, v: int) -> bool:
        return v in self._adjacency[u]

    def distance(self, u: int, v: int) -> float:
        """Straight-line distance between two vertices (the length of edge {u, v})."""
        return float(np.linalg.norm(self.positions[v] - self.positions[u]))

    @cached_property
    def edge_lengths(self) -> np.ndarray:
        """Length of each edge, (m,)."""
        return np.linalg.norm(self.positions[self.edges[:, 1]] - self.positions[self.edges[:, 0]], axis=1)


@dataclass(frozen=True, eq=False)
class Body:
    """Drone–drone separation body: an axis-aligned ellipsoid with radii (rx, ry, rz); a sphere when all equal.

    Two bodies a, b collide when centres come within the summed radii on each axis (ellipsoid (ra + rb))."""

    radii: np.ndarray

    def __post_init__(self) -> None:
        r = _frozen(self.radii, (3,), "body radii")
        if np.any(r <= 0):
            raise ModelError(f"body radii: expected positive numbers, got {r.tolist()}")
        object.__setattr__(self, "radii", r)

    @classmethod
    def sphere(cls, radius: float) -> Body:
        return cls(np.full(3, float(radius)))

    @classmethod
    def ellipsoid(cls, rx: float, ry: float, rz: float) -> Body:
        return cls(np.array([rx, ry, rz], dtype=float))

    @property
    def is_sphere(self) -> bool:
        return bool(np.all(self.radii == self.radii[0]))


#: Largest margin (m) a plan or a flight may ask for: beyond it a value is a typing mistake.
MAX_MARGIN = 10.0

#: Crazyflie 2.1 downwash ellipsoid (Hönig et al. 2018) and obstacle sphere, metres.
CRAZYFLIE_BODY = Body.ellipsoid(0.12, 0.12, 0.30)
CRAZYFLIE_OBSTACLE_RADIUS = 0.15


#: Agent speeds and speed limits (m/s) accepted: slower or faster is a typing mistake, not a drone (and gives times
#: below boOX's 1 ms, bounds that never converge or time warps of terabytes).
MIN_SPEED = 1e-3
MAX_SPEED = 20.0
#: Largest acceleration limit (m/s², about 10 g) a flight accepts.
MAX_ACCEL = 100.0


@dataclass(frozen=True, eq=False)
class Agent:
    """One drone of the problem: start and goal vertex, constant speed (m/s), separation body, obstacle radius."""

    name: str
    start: int
    goal: int
    speed: float
    body: Body
    obstacle_radius: float
    uri: str | None = None

    def __post_init__(self) -> None:
        if not self.name:
            raise ModelError("agent: expected a non-empty name")
        if not (np.isfinite(self.speed) and MIN_SPEED <= self.speed <= MAX_SPEED):
            raise ModelError(f"agent {self.name}: expected a speed in {MIN_SPEED:g}..{MAX_SPEED:g} m/s, got "
                             f"{self.speed:g}")
        if not (np.isfinite(self.obstacle_radius) and self.obstacle_radius >= 0):
            raise ModelError(f"agent {self.name}: expected obstacle radius >= 0, got {self.obstacle_radius}")


@dataclass(frozen=True)
class Limits:
    """Dynamic limits a compiled trajectory must respect: speed (m/s) and acceleration (m/s²) norms."""

    vmax: float = 1.0
    amax: float = 2.0

    def __post_init__(self) -> None:
        if not (MIN_SPEED <= self.vmax <= MAX_SPEED and MIN_SPEED <= self.amax <= MAX_ACCEL):
            raise ModelError(f"limits: expected vmax in {MIN_SPEED:g}..{MAX_SPEED:g} m/s and amax in "
                             f"{MIN_SPEED:g}..{MAX_ACCEL:g} m/s², got {self.vmax:g}, {self.amax:g}")


@dataclass(frozen=True, eq=False)
class Problem:
    """A MAPF^R instance: roadmap, agents and (optionally) the scene it lives in.

    Without a scene (a bare `.mapR`), the free space is unknown: missing vertices and edges may stand for obstacles.
    `limits` is None unless the scene file sets them (the compiler then uses its defaults); `margin` (m) is what
    the compiled flight keeps beyond the bodies' envelopes and the obstacle radii (0 for boOX files);
    `localisation` the positioning system the drones fly with (`core.errorbudget`: what the margin must cover)."""

    roadmap: Roadmap
    agents: tuple[Agent, ...]
    scene: Scene | None = None
    limits: Limits | None = None
    margin: float = 0.0
    localisation: Positioning = DEFAULT_POSITIONING

    def __post_init__(self) -> None:
        agents = tuple(self.agents)
        object.__setattr__(self, "agents", agents)
        if not (np.isfinite(self.margin) and 0 <= self.margin <= MAX_MARGIN):
            raise ModelError(f"margin: expected metres in 0..{MAX_MARGIN:g}, got {self.margin}")
        n = self.roadmap.n_vertices
        names = [a.name for a in agents]
        if len(set(names)) != len(names):
            raise ModelError("agents: expected unique names")
        for a in agents:
            for what, v in (("start", a.start), ("goal", a.goal)):
                if not 0 <= v < n:
                    raise ModelError(f"agent {a.name}: {what} vertex {v} not in the roadmap (0..{n - 1})")

    @property
    def n_agents(self) -> int:
        return len(self.agents)

    def start_positions(self) -> np.ndarray:
        """(n_agents, 3) start positions."""
        return self.roadmap.positions[[a.start for a in self.agents]].reshape(-1, 3)

    def goal_positions(self) -> np.ndarray:
        """(n_agents, 3) goal positions."""
        return self.roadmap.positions[[a.goal for a in self.agents]].reshape(-1, 3)


@dataclass(frozen=True)
class Action:
    """Move from vertex `u` to `v` during [t0, t1] at constant velocity; a wait when u == v."""

    u: int
    v: int
    t0: float
    t1: float

    @property
    def is_wait(self) -> bool:
        return self.u == self.v


@dataclass(frozen=True, eq=False)
class Schedule:
    """Per agent (in problem order) a contiguous list of actions from time 0, from its start to its goal.

    Validated against its problem on construction: edges exist, times are contiguous and increasing,
    no move is faster than the agent's speed (within TIME_TOL). After its last action an agent stays at its goal."""

    problem: Problem
    plans: tuple[tuple[Action, ...], ...]

    def __post_init__(self) -> None:
        plans = tuple(tuple(p) for p in self.plans)
        object.__setattr__(self, "plans", plans)
        pb = self.problem
        if len(plans) != pb.n_agents:
            raise ModelError(f"schedule: expected a plan for each of {pb.n_agents} agents, got {len(plans)}")
        rm = pb.roadmap
        for agent, plan in zip(pb.agents, plans, strict=True):
            _check_plan(agent, plan, rm)

    @cached_property
    def arrays(self) -> ScheduleArrays:
        """All actions flattened into arrays, for vectorised checks."""
        return ScheduleArrays.of(self)

    @property
    def makespan(self) -> float:
        """Latest end of any agent's last action."""
        return max((p[-1].t1 for p in self.plans if p), default=0.0)

    def arrival_times(self) -> np.ndarray:
        """Per agent the time it reaches its goal for good (trailing waits excluded), as boOX counts cost."""
        out = np.zeros(self.problem.n_agents)
        for i, plan in enumerate(self.plans):
            moves = [a for a in plan if not a.is_wait]
            out[i] = moves[-1].t1 if moves else 0.0
        return out

    @property
    def sum_of_costs(self) -> float:
        return float(self.arrival_times().sum())

    def positions(self, t: float | np.ndarray) -> np.ndarray:
        """Scheduled centre of every agent at time(s) t: (n_agents, 3), or (n_agents, len(t), 3) for an array."""
        ts = np.atleast_1d(np.asarray(t, dtype=float))
        a = self.arrays
        out = np.empty((self.problem.n_agents, len(ts), 3))
        for i in range(self.problem.n_agents):
            sl = slice(a.offsets[i], a.offsets[i + 1])
            if sl.start == sl.stop:
                out[i] = self.problem.roadmap.positions[self.problem.agents[i].start]
                continue
            t0, t1, p0, p1 = a.t0[sl], a.t1[sl], a.p0[sl], a.p1[sl]
            k = np.clip(np.searchsorted(t1, ts, side="left"), 0, len(t1) - 1)
            dur = t1[k] - t0[k]
            s = np.clip(np.divide(ts - t0[k], dur, out=np.ones_like(ts), where=dur > 0), 0.0, 1.0)
            out[i] = p0[k] + s[:, None] * (p1[k] - p0[k])
        return out[:, 0] if np.ndim(t) == 0 else out


@dataclass(frozen=True, eq=False)
class ScheduleArrays:
    """A schedule's actions flattened (k actions in all): agent index, vertices, times, end positions.

    Agent i's actions are rows offsets[i]:offsets[i + 1]."""

    agent: np.ndarray  # (k,) int
    u: np.ndarray  # (k,) int
    v: np.ndarray  # (k,) int
    t0: np.ndarray  # (k,) s
    t1: np.ndarray  # (k,) s
    p0: np.ndarray  # (k, 3) m, position at t0
    p1: np.ndarray  # (k, 3) m, position at t1
    offsets: np.ndarray = field(repr=False)  # (n_agents + 1,)

    @classmethod
    def of(cls, schedule: Schedule) -> ScheduleArrays:
        rows = [(i, a.u, a.v, a.t0, a.t1) for i, plan in enumerate(schedule.plans) for a in plan]
        arr = np.array(rows, dtype=float).reshape(-1, 5)
        agent, u, v = (arr[:, j].astype(np.int64) for j in range(3))
        pos = schedule.problem.roadmap.positions
        counts = np.array([len(p) for p in schedule.plans], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(counts)])
        return cls(agent, u, v, arr[:, 3].copy(), arr[:, 4].copy(), pos[u], pos[v], offsets)


def _check_plan(agent: Agent, plan: Sequence[Action], rm: Roadmap) -> None:
    """Raise ModelError where a plan breaks the model: non-edges, time gaps/overlaps, too fast, wrong ends."""
    name = f"schedule of agent {agent.name}"
    if not plan:
        if agent.start != agent.goal:
            raise ModelError(f"{name}: empty, but start {agent.start} != goal {agent.goal}")
        return
    if plan[0].u != agent.start:
        raise ModelError(f"{name}: starts at vertex {plan[0].u}, expected its start {agent.start}")
    if plan[-1].v != agent.goal:
        raise ModelError(f"{name}: ends at vertex {plan[-1].v}, expected its goal {agent.goal}")
    if abs(plan[0].t0) > 1e-9:
        raise ModelError(f"{name}: starts at t={plan[0].t0}, expected 0")
    n = rm.n_vertices
    for k, a in enumerate(plan):
        where = f"{name}, action {k + 1} ({a.u} --> {a.v} [{a.t0:.3f}, {a.t1:.3f}])"
        if not (0 <= a.u < n and 0 <= a.v < n):
            raise ModelError(f"{where}: vertex not in the roadmap (0..{n - 1})")
        if not (np.isfinite(a.t0) and np.isfinite(a.t1)) or a.t1 < a.t0:
            raise ModelError(f"{where}: expected t0 <= t1")
        if k and abs(a.t0 - plan[k - 1].t1) > 1e-9:
            kind = "gap" if a.t0 > plan[k - 1].t1 else "overlap"
            raise ModelError(f"{where}: {kind} after the previous action ending at {plan[k - 1].t1:.3f}")
        if k and a.u != plan[k - 1].v:
            raise ModelError(f"{where}: starts at {a.u} but the previous action ended at {plan[k - 1].v}")
        if a.is_wait:
            continue
        if not rm.has_edge(a.u, a.v):
            raise ModelError(f"{where}: {{{a.u},{a.v}}} is not an edge of the roadmap")
        need = rm.distance(a.u, a.v) / agent.speed
        if a.t1 - a.t0 < need - TIME_TOL:
            dt = a.t1 - a.t0
            raise ModelError(f"{where}: takes {dt:.3f} s, faster than speed {agent.speed} allows ({need:.3f} s)")
