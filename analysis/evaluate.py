"""How well a swarm flew: per drone tracking error, path deviation, arrival, clearance; per run separation.

Tracking (error, path deviation, arrival) is judged over flight time [0, duration] (the synchronised start to the
end of the plan), against the intent at the logged instants. Safety is judged over the whole flight as logged,
motors on to motors off — take-off, move to start, trajectory, move to the landing spots, landing: separation
between every pair everywhere (the tracks resampled on a common grid), and clearance everywhere except one
surface where a drone is meant to be on it: the arena's floor is not an obstacle to a drone inside the column
above its own pad or landing spot (within PAD_COLUMN m of it horizontally), nor once the flight's landing has
begun (the run's timeline: an aborted flight lands where it is), since it sits there and the floor lies inside
its obstacle sphere (or below the arena's lower bound); boxes, side walls and the ceiling always count.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from analysis.metrics import (
    ErrorStats,
    HoverStats,
    Separation,
    deviations,
    error_stats,
    hover_stats,
    min_separation,
    peak_acceleration,
    polyline_distance,
)
from analysis.reference import Intent

# Shortfalls not counted as violations are the compiler's verification tolerances (owned there): normalised
# separation (≈ 1 mm on the 0.24 m horizontal radius) and clearance (m; a plan may touch the limit exactly).
from compiler.verify import POS_TOL as CLEARANCE_TOL
from compiler.verify import SEP_TOL as SEPARATION_TOL
from core.errors import ModelError
from core.model import Scene
from uploader.stages import FlightStage

#: Common time grid step (s) for inter-drone separation: 100 Hz, the firmware planner's rate.
GRID_DT = 0.01
#: A drone has arrived once it stays within this distance (m) of its goal until ARRIVAL_HOLD s after the plan's
#: end (the uploader holds 0.5 s, then lands).
SETTLE_RADIUS = 0.1
ARRIVAL_HOLD = 0.5
#: The timeline's stage from which the drones come down (runs record when it began in run.json).
LANDING = FlightStage.LANDING
#: Horizontal reach (m) of the column above a pad in which the floor is not an obstacle: a landing may end a
#: few cm off its spot (tracking error), well under a body's width.
PAD_COLUMN = 0.15


@dataclass(frozen=True, eq=False)
class FlownTrack:
    """One drone's flown track: times t (n,) in seconds since the synchronised start, positions and velocities."""

    name: str
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float).reshape(-1)
        p = np.asarray(self.position, dtype=float).reshape(-1, 3)
        if len(t) != len(p) or (self.velocity is not None and np.shape(self.velocity) != p.shape):
            raise ModelError(f"flight {self.name}: expected as many times, positions and velocities")
        if len(t) < 2 or np.any(np.diff(t) <= 0):
            raise ModelError(f"flight {self.name}: expected ≥ 2 samples with increasing times")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "position", p)
        if self.velocity is not None:
            object.__setattr__(self, "velocity", np.asarray(self.velocity, dtype=float))

    def at(self, t: np.ndarray) -> np.ndarray:
        """Positions (n, 3) linearly interpolated at times t (held at the ends)."""
        return np.stack([np.interp(t, self.t, self.position[:, a]) for a in range(3)], axis=-1)


@dataclass(frozen=True, eq=False)
class Mission:
    """What one drone was meant to do: its intent over time, scheduled path (polyline), goal and bodies."""

    name: str
    intent: Intent
    path: np.ndarray
    goal: np.ndarray
    body_radii: np.ndarray
    obstacle_radius: float
    #: (k, 3) its pad and landing spot; empty: its first and last logged positions
    pads: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


@dataclass(frozen=True)
class DroneMetrics:
    """One drone's figures (metres, seconds); `hover` only for a drone whose plan never moves."""

    name: str
    tracking: ErrorStats
    path_deviation: ErrorStats
    arrival_error: float
    settle_time: float | None
    min_clearance: float
    peak_acceleration: float
    hover: HoverStats | None

    def to_json(self) -> dict[str, object]:
        return {
            "name": self.name,
            **{k: v for k, v in self.tracking.to_json().items() if k != "samples"},
            "samples": self.tracking.samples,
            "path_deviation": self.path_deviation.to_json(),
            "arrival_error": _num(self.arrival_error),
            "settle_time": None if self.settle_time is None else _num(self.settle_time),
            "min_clearance": _num(self.min_clearance),
            "peak_acceleration": _num(self.peak_acceleration),
            "hover": None if self.hover is None else self.hover.to_json(),
        }


@dataclass(frozen=True)
class Approach:
    """Where a closest approach happened: what came close (a drone pair, or a drone and a box or wall), when
    (flight time, s) and how far apart in metres (centre to centre for a pair, sphere to surface for a box)."""

    what: str
    time: float
    distance: float
    contact: float  # m: the distance at which they touch (a pair's summed radii along that line; 0 for a box)
    stage: str = ""  # the stage of the flight it happened in (take-off, trajectory, landing, …)
    box: int | None = None  # for an obstacle approach to a box: its index in the scene's order (None for a wall)

    def to_json(self) -> dict[str, object]:
        return {"what": self.what, "time": _num(self.time), "distance": _num(self.distance),
                "contact": _num(self.contact), "stage": self.stage}


@dataclass(frozen=True)
class RunMetrics:
    """A whole flight: per drone figures, pooled tracking error, closest drone pair and obstacle approach.

    `uncertainty` (m) is how far each logged position may be from the truth: the safety judgement asks whether
    the bodies overlapped (the obstacle sphere entered a box) even if every drone was that much further from
    the other (from the box) — `separation_beyond_uncertainty` is the separation with every body shrunk by it.
    0 judges the logged positions as they are (for the simulator's truth)."""

    drones: tuple[DroneMetrics, ...]
    tracking: ErrorStats
    min_separation: float
    separation_pair: tuple[str, str] | None
    separation_time: float | None
    min_clearance: float
    duration: float
    closest_pair: Approach | None = None
    closest_obstacle: Approach | None = None
    uncertainty: float = 0.0
    separation_beyond_uncertainty: float = float("inf")

    @property
    def separation_crossed(self) -> bool:
        """Two bodies overlapped as logged (within the verification tolerance)."""
        return self.min_separation < 1.0 - SEPARATION_TOL

    @property
    def clearance_crossed(self) -> bool:
        """An obstacle sphere entered a box or wall as logged."""
        return self.min_clearance < -CLEARANCE_TOL

    @property
    def safe(self) -> bool:
        """No two bodies overlapped and no obstacle sphere entered a box or a wall, beyond the logged positions'
        uncertainty (and the compiler's tolerances)."""
        return (self.separation_beyond_uncertainty >= 1.0 - SEPARATION_TOL
                and self.min_clearance + self.uncertainty >= -CLEARANCE_TOL)

    def to_json(self) -> dict[str, object]:
        return {
            "drones": [d.to_json() for d in self.drones],
            **{k: v for k, v in self.tracking.to_json().items() if k != "samples"},
            "min_separation": _num(self.min_separation),
            "separation_pair": None if self.separation_pair is None else list(self.separation_pair),
            "separation_time": None if self.separation_time is None else _num(self.separation_time),
            "closest_pair": None if self.closest_pair is None else self.closest_pair.to_json(),
            "min_clearance": _num(self.min_clearance),
            "closest_obstacle": None if self.closest_obstacle is None else self.closest_obstacle.to_json(),
            "uncertainty": self.uncertainty,
            "separation_beyond_uncertainty": _num(self.separation_beyond_uncertainty),
            "duration": _num(self.duration),
            "safe": self.safe,
        }


def _num(x: float) -> float | None:
    """JSON-safe rounded number (None for inf/NaN: no pair, no obstacle)."""
    return round(float(x), 6) if np.isfinite(x) else None


def settle_time(flight: FlownTrack, goal: np.ndarray, until: float, radius: float = SETTLE_RADIUS) -> float | None:
    """First time ≥ 0 from which the flight stays within `radius` of `goal` up to time `until` (or the end of its
    log); None when it is not there by then."""
    keep = (flight.t >= 0) & (flight.t <= until)
    t, far = flight.t[keep], np.linalg.norm(flight.position[keep] - goal, axis=1) > radius
    if len(t) == 0 or far[-1]:
        return None
    last_far = np.flatnonzero(far)
    return float(t[last_far[-1] + 1]) if len(last_far) else float(t[0])


def stage_at(t: float, timeline: Mapping[FlightStage, float] | None, duration: float) -> str:
    """The stage of the flight at time t (its name): the last one of the run's timeline (stage → s it began) begun
    by then, or without a timeline, before, on or after the trajectory."""
    if timeline:
        begun = [(float(v), k) for k, v in timeline.items() if float(v) <= t + 1e-9]
        return str(max(begun)[1]) if begun else "before take-off"
    if t < 0:
        return "before the start (take-off, move to start)"
    return "trajectory" if t <= duration else "after the trajectory (landing)"


def clearance_flown(scene: Scene, points: np.ndarray, radius: float, pads: np.ndarray,
                    landing: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Gap (m) of an obstacle sphere of `radius` at each point (T, 3) to the nearest box or arena wall, the floor
    left out inside the columns above `pads` (k, 3) and where `landing` (T,) is set (module docstring); and at
    which points the floor was left out (T,)."""
    pts = np.asarray(points, dtype=float)
    walls = np.concatenate([pts - scene.arena.lo, scene.arena.hi - pts], axis=1)  # (T, 6): x, y, z lo, then hi
    on_pad = np.zeros(len(pts), bool) if landing is None else np.asarray(landing, bool).copy()
    if len(pads):
        reach = np.linalg.norm(pts[:, None, :2] - np.asarray(pads, float)[None, :, :2], axis=2).min(axis=1)
        on_pad |= reach <= PAD_COLUMN
    walls[on_pad, 2] = np.inf
    gap = walls.min(axis=1)
    if scene.obstacles:
        d = np.maximum(np.maximum(scene.obstacle_lo - pts[:, None], pts[:, None] - scene.obstacle_hi), 0.0)
        gap = np.minimum(gap, np.linalg.norm(d, axis=-1).min(axis=1))
    return gap - radius, on_pad


def evaluate_flights(
    flights: Sequence[FlownTrack], missions: Sequence[Mission], scene: Scene | None, duration: float,
    arrival_hold: float = ARRIVAL_HOLD, uncertainty: float = 0.0, timeline: Mapping[FlightStage, float] | None = None,
) -> RunMetrics:
    """Compare each flight with its mission: tracking over [0, duration], safety over the whole log (module
    docstring); flights and missions are matched by name. A drone's settle time counts if it stays at its goal
    until `arrival_hold` s after the end; `uncertainty` (m) is how far a logged position may be from the truth
    (RunMetrics says how it enters the safety judgement); `timeline` (stage → s it began) names the stage of
    each closest approach.

    Clearance is the compiler's: gap between a drone's obstacle sphere and the nearest box or arena wall (m)."""
    if not uncertainty >= 0:
        raise ModelError(f"evaluation: uncertainty must be ≥ 0 m, got {uncertainty}")
    by_name = {f.name: f for f in flights}
    missing = [m.name for m in missions if m.name not in by_name]
    if missing:
        raise ModelError(f"evaluation: no flight log for drone(s) {', '.join(missing)}")
    drones, pooled = [], []
    obstacle: Approach | None = None
    landed_from = float((timeline or {}).get(LANDING, np.inf))  # the floor is where a landing ends
    for m in missions:
        f = by_name[m.name]
        w = (f.t >= 0) & (f.t <= duration)
        t, p = f.t[w], f.position[w]
        err = deviations(p, m.intent.position(t))
        pooled.append(err)
        still = bool(np.all(np.ptp(np.asarray(m.path).reshape(-1, 3), axis=0) == 0))
        if f.velocity is not None:
            accel = peak_acceleration(t, f.velocity[w])
        else:
            accel = peak_acceleration(t, np.gradient(p, t, axis=0)) if len(t) > 1 else 0.0
        clearance = float("inf")
        if scene is not None:
            pads = m.pads if len(m.pads) else f.position[[0, -1]]
            gaps, on_pad = clearance_flown(scene, f.position, m.obstacle_radius, pads, f.t >= landed_from)
            k = int(np.argmin(gaps))
            clearance = float(gaps[k])
            if obstacle is None or clearance < obstacle.distance:
                surface, box = _nearest_surface(scene, f.position[k], floor=not on_pad[k])
                obstacle = Approach(f"{m.name} and {surface}", float(f.t[k]), clearance, 0.0,
                                    stage_at(float(f.t[k]), timeline, duration), box)
        drones.append(
            DroneMetrics(
                name=m.name,
                tracking=error_stats(err),
                path_deviation=error_stats(polyline_distance(p, m.path)),
                arrival_error=float(np.linalg.norm(f.at(np.array([duration]))[0] - m.goal)),
                settle_time=settle_time(f, m.goal, duration + arrival_hold),
                min_clearance=clearance,
                peak_acceleration=accel,
                hover=hover_stats(p) if still else None,
            )
        )
    first = min(min(float(by_name[m.name].t[0]) for m in missions), 0.0)
    last = max(max(float(by_name[m.name].t[-1]) for m in missions), duration)
    grid = np.append(np.arange(first, last, GRID_DT), last)
    positions = np.stack([by_name[m.name].at(grid) for m in missions])
    radii = np.array([m.body_radii for m in missions])
    sep: Separation = min_separation(grid, positions, radii)
    beyond = min_separation(grid, positions, np.maximum(radii - uncertainty, 1e-3 * radii)) if uncertainty else sep
    pair, closest = None, None
    if sep.pair is not None and sep.time is not None:
        i, j = sep.pair
        pair = (missions[i].name, missions[j].name)
        k = int(np.argmin(np.abs(grid - sep.time)))
        apart = float(np.linalg.norm(positions[i, k] - positions[j, k]))
        closest = Approach(f"{pair[0]} and {pair[1]}", sep.time, apart, apart / sep.value if sep.value > 0 else 0.0,
                           stage_at(sep.time, timeline, duration))
    return RunMetrics(
        drones=tuple(drones),
        tracking=error_stats(np.concatenate(pooled) if pooled else np.zeros(0)),
        min_separation=sep.value,
        separation_pair=pair,
        separation_time=sep.time,
        min_clearance=min((d.min_clearance for d in drones), default=float("inf")),
        duration=float(duration),
        closest_pair=closest,
        closest_obstacle=obstacle,
        uncertainty=float(uncertainty),
        separation_beyond_uncertainty=beyond.value,
    )


def _nearest_surface(scene: Scene, point: np.ndarray, floor: bool = True) -> tuple[str, int | None]:
    """Which box (numbered from 1 in the scene's order, with its corners) or arena wall (the floor, the z min
    wall, left out without `floor`) is nearest a point, in words, and the box's index (None for a wall)."""
    walls = np.concatenate([point - scene.arena.lo, scene.arena.hi - point])
    if not floor:
        walls[2] = np.inf
    wall = int(np.argmin(walls))
    to_wall = float(walls[wall])
    if scene.obstacles:
        d = np.maximum(np.maximum(scene.obstacle_lo - point, point - scene.obstacle_hi), 0.0)
        gaps = np.linalg.norm(d, axis=1)
        b = int(np.argmin(gaps))
        if gaps[b] <= to_wall:
            box = scene.obstacles[b]
            return f"box {b + 1} ({_corner(box.lo)}–{_corner(box.hi)})", b
    return f"the arena's {'xyz'[wall % 3]} {'min' if wall < 3 else 'max'} wall", None


def _corner(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:g}" for v in p) + ")"


@dataclass(frozen=True)
class Ranked:
    """One flight (run label, drone) with its tracking error, for best/worst tables across runs."""

    run: str
    drone: str
    tracking: ErrorStats


def best_and_worst(runs: Sequence[tuple[str, RunMetrics]]) -> dict[str, Ranked]:
    """The seed's experiment summary: best and worst flight by AVG and by MSE across all runs' drones."""
    flights = [Ranked(label, d.name, d.tracking) for label, rm in runs for d in rm.drones if d.tracking.samples]
    if not flights:
        return {}
    return {
        "best_avg": min(flights, key=lambda r: r.tracking.avg),
        "worst_avg": max(flights, key=lambda r: r.tracking.avg),
        "best_mse": min(flights, key=lambda r: r.tracking.mse),
        "worst_mse": max(flights, key=lambda r: r.tracking.mse),
    }
