"""Contingencies for aborts: per abort instant on a grid over the trajectories, a brake-and-descend manoeuvre built
from the firmware's own go_to and land polynomials (`core.hlcommander`), verified like the nominal flight.

An abort at trajectory time τ lets the trajectories run on to the next grid instant τ_k ≥ τ (safe: the swarm
stays on its shared, verified timeline), then every drone brakes with go_to(hold, T_b) to the point its own
trajectory reaches at τ_k + T_b / 2 (one common instant, so the holds are a verified configuration of the swarm),
rests, moves at its hold height to above a landing spot where the floor below it is not free (a drone above
another: lowest drones keep theirs first, the others take the nearest safe spot of a 0.3 m grid), rests, and
lands straight down. `check` samples each instant every 10 ms from the exact polynomials: every pair's
separation with the margin, every obstacle sphere plus the margin clear of the boxes, the arena's side walls
and its ceiling (the floor is where it lands), |v| and |a| within the limits; the brake both received on time
and `JITTER` s late. What no candidate makes safe is named (instant, pair) in `ContingencyCheck.unsafe`.

A drone whose link is lost does not brake: it flies its trajectory on board and then hovers at its goal.
`check` also measures every other drone's contingency against that continuation (ordered pairs: drone a
braking and landing, drone b on its nominal plan and hovering at its goal until a's landing ends), which covers
any set of lost drones (two lost drones fly the verified nominal plan); pairs that would come too close are
`ContingencyCheck.lost`, reported, not refused (a drone lost mid-air cannot be commanded away either way).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from compiler.errors import InfeasibleError
from compiler.verify import LIMIT_TOL, POS_TOL, SAMPLE_DT, SEP_TOL
from core import hlcommander
from core.bodies import separation_radii
from core.model import Limits, Scene
from core.trajectory import Trajectory
from formats.contingency import Contingency

#: s between two abort instants on the trajectory grid.
GRID_DT = 0.2
#: Brake durations tried, shortest first (s).
BRAKES = (1.0, 1.5, 2.0, 3.0)
#: s of rest after the brake and after the move; the brake is verified received up to JITTER s late.
SETTLE, JITTER = 0.5, 0.05
#: Average speeds (m/s) and shortest time (s) of the moves and the landing: `uploader.flight.FlightOptions`'s defaults.
MOVE_SPEED, LAND_SPEED, MIN_MOTION = 0.3, 0.3, 1.0
#: The longest an abort may fly on along the plan before its contingency begins (s).
MAX_WAIT = 2.0
#: Peak acceleration of the firmware's rest-to-rest profile over Δ m in T s is PEAK_ACCEL · Δ / T² (7.513…).
PEAK_ACCEL = 7.52
#: Landing-spot grid step (m) and the farthest (m) a spot may be from below the hold point.
STEP, REACH = 0.3, 1.8


@dataclass(frozen=True)
class Unsafe:
    """Instant `instant` (trajectory time, s) is not safe: drone `a` (index) with drone `b` (None: alone), what."""

    instant: float
    a: int
    b: int | None
    what: str


@dataclass(frozen=True)
class ContingencyCheck:
    """The contingency's verification: worst figures over every instant (separation normalised, 1 = touching, of
    the envelope not grown by the margin; clearance m beyond the obstacle radius), the longest manoeuvre from an
    instant to down (s), what is unsafe (refused) and the pairs a lost drone would come too close to (reported)."""

    instants: int
    min_separation: float
    min_clearance: float | None
    max_speed: float
    max_accel: float
    longest: float
    unsafe: tuple[Unsafe, ...]
    lost: tuple[Unsafe, ...]
    lost_separation: float

    @property
    def ok(self) -> bool:
        return not self.unsafe

    def to_json(self, names: Sequence[str]) -> dict[str, object]:
        """The summary `mapfly verify --json` and `mapfly compile --json` print."""
        def item(u: Unsafe) -> dict[str, object]:
            return {"instant": u.instant, "drone": names[u.a], "other": None if u.b is None else names[u.b],
                    "what": u.what}

        def num(x: float | None) -> float | None:
            return None if x is None or not np.isfinite(x) else round(float(x), 4)

        return {"ok": self.ok, "instants": self.instants, "min_separation": num(self.min_separation),
                "min_clearance": num(self.min_clearance), "max_speed": num(self.max_speed),
                "max_accel": num(self.max_accel), "longest": num(self.longest),
                "unsafe": [item(u) for u in self.unsafe[:20]], "unsafe_count": len(self.unsafe),
                "lost_separation": num(self.lost_separation), "lost": [item(u) for u in self.lost[:20]],
                "lost_count": len(self.lost)}

    def describe(self, names: Sequence[str]) -> str:
        """One line: the figures, or the first unsafe instant and pair."""
        if self.unsafe:
            u = self.unsafe[0]
            other = f" and drone {names[u.b]}" if u.b is not None else ""
            return (f"abort contingency not safe at t = {u.instant:.2f} s: drone {names[u.a]}{other}: {u.what}"
                    f" ({len(self.unsafe)} unsafe in all)")
        clear = "" if self.min_clearance is None else f", clearance {self.min_clearance:.3f} m"
        return (f"abort contingency verified at {self.instants} instants: separation {self.min_separation:.2f}"
                f"{clear}, |v| {self.max_speed:.2f} m/s, |a| {self.max_accel:.2f} m/s², down within "
                f"{self.longest:.1f} s; {len(self.lost)} instant-pairs come close to a lost drone's plan "
                f"(worst {self.lost_separation:.2f})")


@dataclass(frozen=True, eq=False)
class Fleet:
    """What the contingency is planned and checked against: the nominal trajectories (bundle order), bodies,
    limits, scene (None: free space unknown) and margin (m)."""

    trajectories: tuple[Trajectory, ...]
    radii: np.ndarray  # (n, 3)
    obstacle_radius: np.ndarray  # (n,)
    limits: Limits
    scene: Scene | None
    margin: float

    @property
    def duration(self) -> float:
        return max(t.duration for t in self.trajectories)

    def state(self, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nominal positions, velocities, accelerations (n, 3) at trajectory time `tau` (held after the end)."""
        out = [t.eval_orders(np.array([tau]), (0, 1, 2), axes=3) for t in self.trajectories]
        return tuple(np.stack([o[d][0] for o in out]) for d in range(3))  # type: ignore[return-value]

    def positions(self, ts: np.ndarray) -> np.ndarray:
        """Nominal positions (n, T, 3) at trajectory times `ts` (held after the end)."""
        return np.stack([t.eval_orders(ts, (0,), axes=3)[0] for t in self.trajectories])


def plan(fleet: Fleet, dt: float = GRID_DT) -> tuple[Contingency, tuple[Unsafe, ...]]:
    """A contingency for abort instants every `dt` s over the trajectories and at their end: per instant the
    shortest brake that verifies. Instants where none does are left out (an abort then flies on to the next one:
    the swarm stays on its verified plan meanwhile) and returned with why the shortest brake failed."""
    duration = fleet.duration
    times = np.unique(np.round(np.append(np.arange(0.0, duration, dt), duration), 4))
    kept: list[tuple[float, float, np.ndarray, np.ndarray, float, float]] = []
    rejected: list[Unsafe] = []
    for tau in times.tolist():
        first: tuple[Unsafe, ...] = ()
        for brake in BRAKES:
            hold = np.round(fleet.state(min(tau + brake / 2, duration))[0], 4)
            spot = np.round(_spots(hold, fleet), 4)
            move, land = _durations(hold, spot, fleet.limits.amax)
            unsafe = _measure(fleet, tau, brake, hold, spot, move, land, SETTLE, JITTER, lost=False).unsafe
            if not unsafe:
                kept.append((tau, brake, hold, spot, move, land))
                break
            first = first or unsafe
        else:
            rejected += first
    if not kept:
        kept.append((duration, BRAKES[0], fleet.state(duration)[0], _spots(fleet.state(duration)[0], fleet),
                     *_durations(fleet.state(duration)[0], _spots(fleet.state(duration)[0], fleet), fleet.limits.amax)))
    cols = list(zip(*kept, strict=True))
    return Contingency(times=np.array(cols[0]), brake=np.array(cols[1]), hold=np.array(cols[2]),
                       spot=np.array(cols[3]), move=np.array(cols[4]), land=np.array(cols[5]), settle=SETTLE,
                       jitter=JITTER), tuple(rejected)


def check(fleet: Fleet, contingency: Contingency) -> ContingencyCheck:
    """Verify every instant of `contingency` against `fleet` (see the module docstring)."""
    if contingency.hold.shape[1] != len(fleet.trajectories) or contingency.settle <= contingency.jitter:
        return ContingencyCheck(contingency.n_instants, np.nan, None, np.nan, np.nan, np.nan,
                                (Unsafe(0.0, 0, None, "the contingency does not match the drones or its timing"),),
                                (), np.nan)
    unsafe: list[Unsafe] = []
    lost: list[Unsafe] = []
    sep, clear, speed, accel, lost_sep, longest = np.inf, np.inf, 0.0, 0.0, np.inf, 0.0
    edges = np.concatenate([[0.0], contingency.times])
    for k in np.flatnonzero(np.diff(edges) > MAX_WAIT + 1e-6).tolist():
        unsafe.append(Unsafe(float(edges[k]), 0, None, f"no verified contingency from t = {edges[k]:.2f} to "
                             f"{edges[k + 1]:.2f} s (an abort may wait at most {MAX_WAIT:g} s on the plan)"))
    if contingency.times[-1] < fleet.duration - 1e-3:
        unsafe.append(Unsafe(float(contingency.times[-1]), 0, None, f"no verified contingency after t = "
                             f"{contingency.times[-1]:.2f} s (the trajectories end at {fleet.duration:.2f} s)"))
    for k, tau in enumerate(contingency.times.tolist()):
        row = (float(contingency.brake[k]), contingency.hold[k], contingency.spot[k], float(contingency.move[k]),
               float(contingency.land[k]))
        figures = _measure(fleet, tau, *row, contingency.settle, contingency.jitter)
        unsafe += figures.unsafe
        lost += figures.lost
        sep, speed, accel = min(sep, figures.separation), max(speed, figures.speed), max(accel, figures.accel)
        clear, lost_sep = min(clear, figures.clearance), min(lost_sep, figures.lost_separation)
        longest = max(longest, contingency.end(k) + tau - (contingency.times[k - 1] if k else 0.0))
    return ContingencyCheck(contingency.n_instants, sep, None if fleet.scene is None else clear, speed, accel,
                            longest, tuple(unsafe), tuple(lost), lost_sep)


@dataclass(frozen=True)
class _Figures:
    unsafe: tuple[Unsafe, ...]
    lost: tuple[Unsafe, ...]
    separation: float
    clearance: float
    speed: float
    accel: float
    lost_separation: float


def _measure(fleet: Fleet, tau: float, brake: float, hold: np.ndarray, spot: np.ndarray, move: float, land: float,
             settle: float, jitter: float, lost: bool = True) -> _Figures:
    """Sample instant `tau`'s manoeuvre, received on time and `jitter` s late, and check it."""
    n = len(fleet.trajectories)
    radii = np.asarray(fleet.radii, float)
    r_obs = np.asarray(fleet.obstacle_radius, float)
    unsafe: list[Unsafe] = []
    sep, clear, speed, accel, lost_sep = np.inf, np.inf, 0.0, 0.0, np.inf
    lost_found: list[Unsafe] = []
    for late in (0.0, jitter) if jitter > 0 else (0.0,):
        start = min(tau + late, fleet.duration)
        trajs = _manoeuvre(fleet.state(start), hold, spot, brake, move, land, settle - late)
        end = max(t.duration for t in trajs)
        ts = np.linspace(0.0, end, int(np.ceil(end / SAMPLE_DT)) + 1)
        samples = [t.eval_orders(ts, (0, 1, 2), axes=3) for t in trajs]
        pos = np.stack([s[0] for s in samples])  # (n, T, 3)
        v = np.linalg.norm(np.stack([s[1] for s in samples]), axis=2)
        a = np.linalg.norm(np.stack([s[2] for s in samples]), axis=2)
        speed, accel = max(speed, float(v.max())), max(accel, float(a.max()))
        for i in np.flatnonzero(v.max(axis=1) > fleet.limits.vmax * (1 + LIMIT_TOL)).tolist():
            unsafe.append(Unsafe(tau, i, None, f"speed {v[i].max():.2f} m/s exceeds the limit {fleet.limits.vmax:g}"))
        for i in np.flatnonzero(a.max(axis=1) > fleet.limits.amax * (1 + LIMIT_TOL)).tolist():
            unsafe.append(Unsafe(tau, i, None, f"acceleration {a[i].max():.2f} m/s² exceeds the limit "
                                 f"{fleet.limits.amax:g}"))
        if fleet.scene is not None:
            gaps = _clearance(pos, fleet.scene) - r_obs[:, None]
            clear = min(clear, float(gaps.min()))
            for i in np.flatnonzero(gaps.min(axis=1) < fleet.margin - POS_TOL).tolist():
                g = float(gaps[i].min())
                unsafe.append(Unsafe(tau, i, None, f"obstacle sphere {g:.3f} m from a box or the arena wall (margin "
                                     f"{fleet.margin:g} m)"))
        if n > 1:
            ii, jj = np.triu_indices(n, 1)
            dist = _pair_distance(pos[ii], pos[jj], radii[ii], radii[jj], fleet.margin)  # (p,)
            sep = min(sep, float(_pair_distance(pos[ii], pos[jj], radii[ii], radii[jj], 0.0).min()))
            for q in np.flatnonzero(dist < 1 - SEP_TOL).tolist():
                unsafe.append(Unsafe(tau, int(ii[q]), int(jj[q]), f"separation {dist[q]:.3f} (envelope grown by the "
                                     f"{fleet.margin:g} m margin)"))
            if lost and late == 0.0:
                lost_sep, lost_found = _lost(fleet, tau, pos, ts, radii)
    return _Figures(tuple(unsafe), tuple(lost_found), sep, clear, speed, accel, lost_sep)


def _lost(fleet: Fleet, tau: float, pos: np.ndarray, ts: np.ndarray, radii: np.ndarray
          ) -> tuple[float, list[Unsafe]]:
    """Drone a flying its contingency from `tau` (pos (n, T, 3) at `ts` s after it) against drone b flying its
    nominal plan on from `tau` and hovering at its goal: the worst normalised separation with the margin, and
    the ordered pairs below 1."""
    n = len(pos)
    nominal = fleet.positions(tau + ts)  # (n, T, 3)
    a, b = np.nonzero(~np.eye(n, dtype=bool))
    dist = _pair_distance(pos[a], nominal[b], radii[a], radii[b], fleet.margin)
    bad = np.flatnonzero(dist < 1 - SEP_TOL)
    return float(dist.min()), [Unsafe(tau, int(a[q]), int(b[q]), f"separation {dist[q]:.3f} from drone b flying on "
                                      "lost") for q in bad.tolist()]


def _pair_distance(pa: np.ndarray, pb: np.ndarray, ra: np.ndarray, rb: np.ndarray, grow: float) -> np.ndarray:
    """Smallest ellipsoid-normalised distance (p,) of pairs sampled at positions pa, pb (p, T, 3)."""
    c = separation_radii(ra, rb) + grow  # (p, 3)
    d = (pa - pb) / c[:, None, :]
    return np.sqrt(np.einsum("ptk,ptk->pt", d, d).min(axis=1))


def _clearance(pos: np.ndarray, scene: Scene) -> np.ndarray:
    """Distance (n, T) of each sample to the nearest box, side wall or the ceiling (not the floor: it lands there)."""
    lo, hi = scene.arena.lo, scene.arena.hi
    walls = np.minimum(np.minimum(pos[..., :2] - lo[:2], hi[:2] - pos[..., :2]).min(axis=-1), hi[2] - pos[..., 2])
    if not scene.obstacles:
        return walls
    gap = np.maximum(np.maximum(scene.obstacle_lo - pos[..., None, :], pos[..., None, :] - scene.obstacle_hi), 0.0)
    return np.minimum(walls, np.linalg.norm(gap, axis=-1).min(axis=-1))


def _manoeuvre(state: tuple[np.ndarray, np.ndarray, np.ndarray], hold: np.ndarray, spot: np.ndarray, brake: float,
               move: float, land: float, settle: float) -> list[Trajectory]:
    """Per drone, the firmware's polynomials from `state` (n, 3 each): brake (go_to to hold), rest `settle` s,
    the move at the hold height to above the spot (when move > 0), rest, land onto the spot."""
    out = []
    zero = np.zeros(3)
    for p, v, a, h, s in zip(*state, hold, spot, strict=True):
        pieces = [(hlcommander.go_to(p, v, a, 0.0, 0.0, h, 0.0, brake), brake)]
        if settle > 0:
            pieces.append((hlcommander.go_to(h, zero, zero, 0.0, 0.0, h, 0.0, settle), settle))
        top = h
        if move > 0:
            top = np.array([s[0], s[1], h[2]])
            pieces += [(hlcommander.go_to(h, zero, zero, 0.0, 0.0, top, 0.0, move), move),
                       (hlcommander.go_to(top, zero, zero, 0.0, 0.0, top, 0.0, SETTLE), SETTLE)]
        pieces.append((hlcommander.vertical(top, 0.0, float(s[2]), 0.0, False, land), land))
        out.append(Trajectory(np.stack([c for c, _ in pieces]), np.array([d for _, d in pieces])))
    return out


def _durations(hold: np.ndarray, spot: np.ndarray, amax: float) -> tuple[float, float]:
    """The move's duration (0 when every spot is below its hold) and the landing's (s): `Flight`'s timing, made
    long enough for the rest-to-rest profile (peak acceleration 7.5 Δ / T²) to keep within `amax`."""
    reach = float(np.linalg.norm(spot[:, :2] - hold[:, :2], axis=1).max())
    move = max(MIN_MOTION, reach / MOVE_SPEED, np.sqrt(PEAK_ACCEL * reach / amax)) if reach > 1e-4 else 0.0
    drop = float((hold[:, 2] - spot[:, 2]).max())
    land = max(MIN_MOTION, drop / LAND_SPEED, np.sqrt(PEAK_ACCEL * drop / amax))
    return round(float(move) * 1.01, 3), round(float(land) * 1.01, 3)


def _offsets() -> np.ndarray:
    """Candidate horizontal offsets (k, 2) of a landing spot, nearest first: (0, 0) first."""
    r = round(REACH / STEP)
    g = np.arange(-r, r + 1) * STEP
    xy = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    xy = xy[np.linalg.norm(xy, axis=1) <= REACH + 1e-9]
    return xy[np.lexsort((np.arctan2(xy[:, 1], xy[:, 0]), np.round(np.linalg.norm(xy, axis=1), 9)))]


def _spots(hold: np.ndarray, fleet: Fleet) -> np.ndarray:
    """Landing spots (n, 3) on the floor for drones holding at `hold` (n, 3): lowest drone first, each the
    nearest of the grid around below it whose move and descent keep it clear of the boxes and walls and apart
    from the drones placed so far in both stages (exactly: common rest-to-rest profiles); a drone with no such
    spot keeps the one below it (and `check` names it)."""
    n = len(hold)
    floor = 0.0 if fleet.scene is None else float(fleet.scene.arena.lo[2])
    spots = np.column_stack([hold[:, :2], np.full(n, floor)])
    placed: list[int] = []
    offsets = _offsets()
    for i in np.argsort(hold[:, 2], kind="stable").tolist():
        cand = np.column_stack([hold[i, :2] + offsets, np.full(len(offsets), floor)])
        radius = float(fleet.obstacle_radius[i]) + fleet.margin
        for spot in cand:
            spots[i] = spot
            idx = [*placed, i]
            over = np.column_stack([spots[idx, :2], hold[idx, 2]])
            if _stage_ok(hold[idx], over, fleet.radii[idx], fleet.margin) and \
                    _stage_ok(over, spots[idx], fleet.radii[idx], fleet.margin) and \
                    _path_clear(hold[i], spot, radius, fleet.scene):
                break
        else:
            spots[i] = np.array([hold[i, 0], hold[i, 1], floor])
        placed.append(i)
    return spots


def _stage_ok(frm: np.ndarray, to: np.ndarray, radii: np.ndarray, grow: float) -> bool:
    """Whether drones moving straight from frm to to (n, 3) on one shared monotone profile keep every pair apart,
    the envelopes grown by `grow` m (exact: each pair's relative motion is a straight segment)."""
    n = len(frm)
    if n < 2:
        return True
    ii, jj = np.triu_indices(n, 1)
    c = separation_radii(radii[ii], radii[jj]) + grow
    r0, r1 = (frm[ii] - frm[jj]) / c, (to[ii] - to[jj]) / c
    d = r1 - r0
    dd = np.einsum("pk,pk->p", d, d)
    u = np.clip(np.divide(-np.einsum("pk,pk->p", r0, d), dd, out=np.zeros_like(dd), where=dd > 0), 0.0, 1.0)
    return bool(np.linalg.norm(r0 + u[:, None] * d, axis=1).min() >= 1 + SEP_TOL)


def _path_clear(hold: np.ndarray, spot: np.ndarray, radius: float, scene: Scene | None) -> bool:
    """Whether the move from `hold` to above `spot` and the descent onto it keep a sphere of `radius` off every
    box, the side walls and the ceiling (sampled every 1 cm)."""
    if scene is None:
        return True
    above = np.array([spot[0], spot[1], hold[2]])
    path = [np.linspace(a, b, max(2, int(np.ceil(np.linalg.norm(b - a) / 0.01)) + 1))
            for a, b in ((hold, above), (above, spot))]
    return bool(_clearance(np.concatenate(path)[None], scene).min() >= radius)


class DroneRecord(Protocol):
    """What a fleet needs of one drone (formats.bundle.BundleDrone)."""

    @property
    def trajectory(self) -> Trajectory: ...
    @property
    def body_radii(self) -> np.ndarray: ...
    @property
    def obstacle_radius(self) -> float: ...


def for_bundle(drones: Sequence[DroneRecord], limits: Limits, scene: Scene | None, margin: float) -> Fleet:
    """The fleet of a bundle's (or a compile's) drone records, in bundle order."""
    return Fleet(tuple(d.trajectory for d in drones), np.array([d.body_radii for d in drones], float).reshape(-1, 3),
                 np.array([d.obstacle_radius for d in drones], float), limits, scene, margin)


def planned(fleet: Fleet, names: Sequence[str], allow_unsafe: bool = False) -> tuple[Contingency, ContingencyCheck]:
    """Plan and check the fleet's contingency; InfeasibleError naming the instant and the pair (or drone) when it
    is not safe, unless `allow_unsafe` (the check then says what is not)."""
    contingency, rejected = plan(fleet)
    result = check(fleet, contingency)
    if not result.ok and not allow_unsafe:
        why = result.describe(names)
        gap = result.unsafe[0]
        cause = next((u for u in rejected if u.instant >= gap.instant - 1e-9), None)
        if cause is not None:
            other = f" and drone {names[cause.b]}" if cause.b is not None else ""
            why += f"; at t = {cause.instant:.2f} s the brake of drone {names[cause.a]}{other}: {cause.what}"
        raise InfeasibleError(why + " (compile with --unsafe-aborts to write it anyway)", names[gap.a])
    return contingency, result
