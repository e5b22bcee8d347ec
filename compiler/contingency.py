"""Contingencies for aborts: per abort instant on a grid over the trajectories, a brake-and-descend manoeuvre built
from the firmware's own go_to and land polynomials (`core.hlcommander`), verified like the nominal flight.

An abort at trajectory time τ lets the trajectories run on to the next instant τ_k ≥ τ of the contingency (safe:
the swarm stays on its shared, verified timeline), then every drone brakes with go_to(hold, T_b) to the point its
own trajectory reaches at τ_k + T_b / 2 (one common instant, so the holds are a verified configuration of the
swarm), rests, moves at its hold height to above a landing spot where the floor below it is not free (a drone
above another: the lowest drones keep theirs, the others take the nearest safe spot of a 0.3 m grid), rests, and
lands straight down. The instants are every `GRID_DT` s and the trajectories' end; an instant where no brake of
`BRAKES` verifies is left out (an abort then flies on to the next one), and a gap longer than `MAX_WAIT` is
refused. `check` samples each instant every 10 ms from the exact polynomials: every pair's separation with the
margin, every obstacle sphere plus the margin clear of the boxes, the arena's side walls and its ceiling (the
floor is where it lands), |v| and |a| within the limits during the brake and the move; the brake both received
on time and `JITTER` s late. The landing is timed by `Flight` (`FlightOptions.land_time`, 0.3 m/s on average)
and checked for separation and clearance like the nominal landing. What is not safe is named (instant, pair) in
`ContingencyCheck.unsafe`.

A drone whose link is lost cannot brake: it flies its trajectory on board and then hovers at its goal. The
others then fly on with it to the end and take the last instant's manoeuvre, which `check` also verifies
against every drone hovering at its goal instead (ordered pairs: a landing, b hovering; any set of lost drones is
covered, two lost drones flying the verified plan).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import NoReturn, Protocol

import numpy as np

from compiler.errors import InfeasibleError
from compiler.verify import FAR, LIMIT_TOL, POS_TOL, SAMPLE_DT, SEP_TOL
from core import hlcommander
from core.bodies import separation_radii
from core.model import Limits, Scene
from core.spots import offsets as spot_offsets
from core.trajectory import Trajectory, power_basis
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
#: Its peak speed is PEAK_SPEED · Δ / T (35/16).
PEAK_SPEED = 2.1875
#: m beyond the obstacle radius and margin within which a box is checked sample by sample.
FAR_M = 0.1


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
    instant to down (s), what is unsafe (refused), and the worst separation (with the margin) of the last instant's
    manoeuvre from drones hovering at their goals (a lost drone)."""

    instants: int
    min_separation: float
    min_clearance: float | None
    max_speed: float
    max_accel: float
    longest: float
    unsafe: tuple[Unsafe, ...]
    lost_separation: float
    #: what is checked, and the s subtracted from its instants when they are shown (the take-off's clock, since
    #: motors on, is shown as s since the synchronised start: negative before it)
    label: str = "abort contingency"
    shift: float = 0.0
    lost_where: str = "at its goal"  # where the lost drone the last figure is measured from flies

    @property
    def ok(self) -> bool:
        return not self.unsafe

    def to_json(self, names: Sequence[str]) -> dict[str, object]:
        """The summary `mapfly verify --json` and `mapfly compile --json` print."""
        def item(u: Unsafe) -> dict[str, object]:
            return {"instant": round(u.instant - self.shift, 4), "drone": names[u.a],
                    "other": None if u.b is None else names[u.b], "what": u.what}

        def num(x: float | None) -> float | None:
            return None if x is None or not np.isfinite(x) else round(float(x), 4)

        return {"label": self.label, "ok": self.ok, "instants": self.instants,
                "min_separation": num(self.min_separation), "min_clearance": num(self.min_clearance),
                "max_speed": num(self.max_speed),
                "max_accel": num(self.max_accel), "longest": num(self.longest),
                "unsafe": [item(u) for u in self.unsafe[:20]], "unsafe_count": len(self.unsafe),
                "lost_separation": num(self.lost_separation)}

    def describe(self, names: Sequence[str]) -> str:
        """One line: the figures, or the first unsafe instant and pair."""
        if self.unsafe:
            u = self.unsafe[0]
            other = f" and drone {names[u.b]}" if u.b is not None else ""
            return (f"{self.label} not safe at t = {u.instant - self.shift:.2f} s: drone {names[u.a]}{other}: {u.what}"
                    f" ({len(self.unsafe)} unsafe in all)")
        clear = "" if self.min_clearance is None else f", clearance {self.min_clearance:.3f} m"
        instants = f"{self.instants} instant{'s' if self.instants != 1 else ''}"
        return (f"{self.label} verified at {instants}: separation {self.min_separation:.2f}"
                f"{clear}, |v| {self.max_speed:.2f} m/s, |a| {self.max_accel:.2f} m/s², down within "
                f"{self.longest:.1f} s; from a lost drone {self.lost_where} {self.lost_separation:.2f}")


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
        out = [t.eval_orders(np.array([max(tau, t.duration + 1e-9) if tau >= t.duration - 1e-9 else tau]),
                             (0, 1, 2), axes=3) for t in self.trajectories]  # at rest from its end on
        return tuple(np.stack([o[d][0] for o in out]) for d in range(3))  # type: ignore[return-value]

    def positions(self, ts: np.ndarray) -> np.ndarray:
        """Nominal positions (n, T, 3) at trajectory times `ts` (held after the end)."""
        return np.stack([t.eval_orders(ts, (0,), axes=3)[0] for t in self.trajectories])


def plan(fleet: Fleet, dt: float = GRID_DT, spots: Callable[[np.ndarray], np.ndarray] | None = None,
         lost: Sequence[Lost] | None = None) -> tuple[Contingency, tuple[Unsafe, ...], tuple[_Figures, ...]]:
    """A contingency for abort instants every `dt` s over the trajectories and at their end: per instant the
    shortest brake that verifies. Instants where none does are left out (an abort then flies on to the next one:
    the swarm stays on its verified plan meanwhile) and returned with why the shortest brake failed; and each
    kept instant's figures, as `check` measures them. `spots` gives the landing spots (n, 3) of drones holding
    at (n, 3) (default: the nearest free ones below), `lost` what a lost drone flies (as `check`'s)."""
    duration = fleet.duration
    times = np.unique(np.append(np.round(np.arange(0.0, duration, dt), 4), np.ceil(duration * 1e4) / 1e4))  # the end
    kept: list[tuple[float, float, np.ndarray, np.ndarray, float, float]] = []
    rejected: list[Unsafe] = []
    figures: list[_Figures] = []
    for tau in times.tolist():
        first: tuple[Unsafe, ...] = ()
        last = tau == times[-1]  # kept even if unsafe (`check` names it): an abort after the end needs one
        for brake in BRAKES:
            hold = np.round(fleet.state(min(tau + brake / 2, duration))[0], 4)
            spot = np.round(spots(hold) if spots is not None else _spots(hold, fleet), 4)
            move, land = _durations(hold, spot, fleet.limits)
            measured = _measure(fleet, tau, _Manoeuvre(brake, hold, spot, move, land, SETTLE), JITTER,
                                lost=lost if lost is not None else at_goal(fleet) if last else ())
            unsafe = measured.unsafe
            if not unsafe or (last and brake == BRAKES[-1]):
                kept.append((tau, brake, hold, spot, move, land))
                figures.append(measured)
                break
            first = first or unsafe
        else:
            rejected += first
    cols = list(zip(*kept, strict=True))
    return Contingency(times=np.array(cols[0]), brake=np.array(cols[1]), hold=np.array(cols[2]),
                       spot=np.array(cols[3]), move=np.array(cols[4]), land=np.array(cols[5]), settle=SETTLE,
                       jitter=JITTER), tuple(rejected), tuple(figures)


def at_goal(fleet: Fleet) -> tuple[Lost, ...]:
    """A lost drone during the trajectories: it flies its trajectory on board, then hovers at its goal."""
    return (Lost(fleet, "hovering at its goal"),)


def check(fleet: Fleet, contingency: Contingency, measured: Sequence[_Figures] | None = None,
          lost: Sequence[Lost] | None = None, shift: float = 0.0) -> ContingencyCheck:
    """Verify every instant of `contingency` against `fleet` (see the module docstring); `measured` are its
    instants' figures when `plan` has just measured them; `lost`: what a lost drone flies, checked at every
    instant (default: the trajectories' `at_goal`, at the last instant only); `shift`: s subtracted from the
    instants when shown."""
    if contingency.hold.shape[1] != len(fleet.trajectories) or contingency.settle <= contingency.jitter:
        return ContingencyCheck(contingency.n_instants, np.nan, None, np.nan, np.nan, np.nan,
                                (Unsafe(0.0, 0, None, "the contingency does not match the drones or its timing"),),
                                np.nan)
    unsafe: list[Unsafe] = []
    sep, clear, speed, accel, lost_sep, longest = np.inf, np.inf, 0.0, 0.0, np.inf, 0.0
    edges = np.concatenate([[0.0], contingency.times])
    for k in np.flatnonzero(np.diff(edges) > MAX_WAIT + 1e-6).tolist():
        unsafe.append(Unsafe(float(edges[k]), 0, None, f"no verified contingency from t = {edges[k] - shift:.2f} to "
                             f"{edges[k + 1] - shift:.2f} s (an abort may wait at most {MAX_WAIT:g} s on the plan)"))
    if contingency.times[-1] < fleet.duration - 1e-3:
        unsafe.append(Unsafe(float(contingency.times[-1]), 0, None, f"no verified contingency after t = "
                             f"{contingency.times[-1]:.2f} s (the trajectories end at {fleet.duration:.2f} s)"))
    for k, tau in enumerate(contingency.times.tolist()):
        row = _Manoeuvre(float(contingency.brake[k]), contingency.hold[k], contingency.spot[k],
                         float(contingency.move[k]), float(contingency.land[k]), contingency.settle)
        figures = measured[k] if measured is not None else _measure(
            fleet, tau, row, contingency.jitter,
            lost=lost if lost is not None else at_goal(fleet) if k == contingency.n_instants - 1 else ())
        unsafe += figures.unsafe
        sep, speed, accel = min(sep, figures.separation), max(speed, figures.speed), max(accel, figures.accel)
        clear, lost_sep = min(clear, figures.clearance), min(lost_sep, figures.lost_separation)
        longest = max(longest, contingency.end(k) + tau - (contingency.times[k - 1] if k else 0.0))
    return ContingencyCheck(contingency.n_instants, sep, None if fleet.scene is None else clear, speed, accel,
                            longest, tuple(unsafe), lost_sep, shift=shift)


@dataclass(frozen=True, eq=False)
class Lost:
    """What a lost drone flies on board: its motion in `fleet` (positions held after the end), and what it does
    (for the message)."""

    fleet: Fleet
    what: str


@dataclass(frozen=True)
class _Figures:
    unsafe: tuple[Unsafe, ...]
    separation: float
    clearance: float
    speed: float
    accel: float
    lost_separation: float


@dataclass(frozen=True)
class _Manoeuvre:
    """One instant's manoeuvre: brake duration (s) to the hold points (n, 3), the landing spots (n, 3), the move
    and landing durations (s), and the rest after the brake (s)."""

    brake: float
    hold: np.ndarray
    spot: np.ndarray
    move: float
    land: float
    settle: float


def _measure(fleet: Fleet, tau: float, man: _Manoeuvre, jitter: float, lost: Sequence[Lost] = ()) -> _Figures:
    """Sample instant `tau`'s manoeuvre, received on time and `jitter` s late, and check it (and, received on
    time, against each drone flying one of `lost` instead)."""
    n = len(fleet.trajectories)
    radii = np.asarray(fleet.radii, float)
    r_obs = np.asarray(fleet.obstacle_radius, float)
    unsafe: list[Unsafe] = []
    sep, clear, speed, accel, lost_sep = np.inf, np.inf, 0.0, 0.0, np.inf
    for late in (0.0, jitter) if jitter > 0 else (0.0,):
        start = min(tau + late, fleet.duration)
        coeffs, durations = _manoeuvre(fleet.state(start), replace(man, settle=man.settle - late))
        starts = np.concatenate([[0.0], np.cumsum(durations)])
        ts = np.linspace(0.0, starts[-1], int(np.ceil(starts[-1] / SAMPLE_DT)) + 1)
        pos, vel, acc = _sample(coeffs, starts, ts)  # (n, T, 3) each
        flying = ts <= starts[-2] + 1e-9  # the landing is Flight's own (its speeds), like the nominal one
        v = np.linalg.norm(vel[:, flying], axis=2)
        a = np.linalg.norm(acc[:, flying], axis=2)
        speed, accel = max(speed, float(v.max())), max(accel, float(a.max()))
        for i in np.flatnonzero(v.max(axis=1) > fleet.limits.vmax * (1 + LIMIT_TOL)).tolist():
            unsafe.append(Unsafe(tau, i, None, f"speed {v[i].max():.2f} m/s exceeds the limit {fleet.limits.vmax:g}"))
        for i in np.flatnonzero(a.max(axis=1) > fleet.limits.amax * (1 + LIMIT_TOL)).tolist():
            unsafe.append(Unsafe(tau, i, None, f"acceleration {a[i].max():.2f} m/s² exceeds the limit "
                                 f"{fleet.limits.amax:g}"))
        if fleet.scene is not None:
            gaps = _clearance_min(pos, fleet.scene, r_obs + fleet.margin + FAR_M) - r_obs
            clear = min(clear, float(gaps.min()))
            for i in np.flatnonzero(gaps < fleet.margin - POS_TOL).tolist():
                unsafe.append(Unsafe(tau, i, None, f"obstacle sphere {gaps[i]:.3f} m from a box or the arena wall "
                                     f"(margin {fleet.margin:g} m)"))
        if n > 1:
            ii, jj = np.triu_indices(n, 1)
            dist, raw = _pair_distance(pos, pos, ii, jj, radii, fleet.margin)  # (p,)
            sep = min(sep, float(raw.min()))
            for q in np.flatnonzero(dist < 1 - SEP_TOL).tolist():
                unsafe.append(Unsafe(tau, int(ii[q]), int(jj[q]), f"separation {dist[q]:.3f} (envelope grown by the "
                                     f"{fleet.margin:g} m margin)"))
            for other in lost if late == 0.0 else ():
                worst, lost_found = _lost(other, tau, pos, ts, radii)
                lost_sep = min(lost_sep, worst)
                unsafe += lost_found
    return _Figures(tuple(unsafe), sep, clear, speed, accel, lost_sep)


def _lost(lost: Lost, tau: float, pos: np.ndarray, ts: np.ndarray, radii: np.ndarray
          ) -> tuple[float, list[Unsafe]]:
    """Drone a flying its contingency from `tau` (pos (n, T, 3) at `ts` s after it) against drone b lost, flying
    `lost.fleet` on from `tau`: the worst normalised separation with the margin, and the ordered pairs below 1
    (named at `tau`)."""
    n = len(pos)
    nominal = lost.fleet.positions(tau + ts)  # (n, T, 3)
    a, b = np.nonzero(~np.eye(n, dtype=bool))
    dist = _pair_distance(pos, nominal, a, b, radii, lost.fleet.margin)[0]
    bad = np.flatnonzero(dist < 1 - SEP_TOL)
    return float(dist.min()), [Unsafe(tau, int(a[q]), int(b[q]), f"separation {dist[q]:.3f} (envelope grown by the "
                                      f"{lost.fleet.margin:g} m margin) with the other drone "
                                      f"lost, {lost.what}") for q in bad.tolist()]


def check_landing(fleet: Fleet, spot: np.ndarray, move: float, land: float, lost: Sequence[Lost], label: str
                  ) -> ContingencyCheck:
    """Verify the nominal landing after the trajectories: every drone at rest at its goal moves at its goal height
    to above its landing spot (n, 3) in `move` s (none when 0), rests, and lands onto it in `land` s; checked like
    an instant's manoeuvre (one instant, at the trajectories' end), and against each drone flying `lost`."""
    hold = fleet.state(fleet.duration)[0]
    f = _measure(fleet, fleet.duration, _Manoeuvre(SETTLE, hold, spot, move, land, SETTLE), 0.0, lost)
    return ContingencyCheck(1, f.separation, None if fleet.scene is None else f.clearance, f.speed, f.accel,
                            move + SETTLE + land, f.unsafe, f.lost_separation, label)


def _pair_distance(pa: np.ndarray, pb: np.ndarray, ia: np.ndarray, ib: np.ndarray, radii: np.ndarray,
                   grow: float) -> tuple[np.ndarray, np.ndarray]:
    """Smallest ellipsoid-normalised distance (p,) of the pairs (pa[ia[q]], pb[ib[q]]) of drones sampled at
    positions pa, pb (n, T, 3) with `radii` (n, 3), with the envelope grown by `grow` m and not. A pair
    whose sample boxes are FAR apart (grown) gets that bound, as `compiler.verify` skips them (its distance is at
    least that)."""
    raw_c = separation_radii(radii[ia], radii[ib])  # (p, 3)
    c = raw_c + grow
    alo, ahi, blo, bhi = pa.min(axis=1), pa.max(axis=1), pb.min(axis=1), pb.max(axis=1)
    gap = np.maximum(np.maximum(blo[ib] - ahi[ia], alo[ia] - bhi[ib]), 0.0)
    grown = np.linalg.norm(gap / c, axis=1)
    raw = np.linalg.norm(gap / raw_c, axis=1)
    for q in np.flatnonzero(grown < FAR).tolist():
        d = pa[ia[q]] - pb[ib[q]]  # (T, 3)
        grown[q] = np.sqrt(np.einsum("tk,tk->t", d / c[q], d / c[q]).min())
        raw[q] = np.sqrt(np.einsum("tk,tk->t", d / raw_c[q], d / raw_c[q]).min())
    return grown, raw


def _clearance_min(pos: np.ndarray, scene: Scene, reach: np.ndarray) -> np.ndarray:
    """Per drone (n,) the smallest distance of its samples (n, T, 3) to a box, a side wall or the ceiling (not the
    floor: it lands there); boxes farther than `reach` (n,) m from a drone's sample box count as that far."""
    lo, hi = scene.arena.lo, scene.arena.hi
    out = np.minimum(np.minimum(pos[..., :2].min(axis=1) - lo[:2], hi[:2] - pos[..., :2].max(axis=1)).min(axis=1),
                     hi[2] - pos[..., 2].max(axis=1))
    if not scene.obstacles:
        return out
    blo, bhi = pos.min(axis=1), pos.max(axis=1)  # (n, 3)
    box_gap = np.linalg.norm(np.maximum(np.maximum(scene.obstacle_lo[None] - bhi[:, None],
                                                   blo[:, None] - scene.obstacle_hi[None]), 0.0), axis=-1)  # (n, B)
    out = np.minimum(out, np.where(box_gap >= reach[:, None], box_gap, np.inf).min(axis=1))
    for i, b in zip(*np.nonzero(box_gap < reach[:, None]), strict=True):
        g = np.maximum(np.maximum(scene.obstacle_lo[b] - pos[i], pos[i] - scene.obstacle_hi[b]), 0.0)
        out[i] = min(out[i], float(np.linalg.norm(g, axis=1).min()))
    return out


def _manoeuvre(state: tuple[np.ndarray, np.ndarray, np.ndarray], man: _Manoeuvre) -> tuple[np.ndarray, np.ndarray]:
    """The firmware's polynomials (n, k, 4, 8) of every drone from `state` (n, 3 each), all with the same piece
    durations (k,): brake (go_to to hold), rest `man.settle` s, the move at the hold height to above the spot (when
    move > 0), rest, land onto the spot."""
    zero = np.zeros(3)
    brake, move, land, settle = man.brake, man.move, man.land, man.settle
    durations = [brake] + ([settle] if settle > 0 else []) + ([move, SETTLE] if move > 0 else []) + [land]
    out = []
    for p, v, a, h, s in zip(*state, man.hold, man.spot, strict=True):
        pieces = [hlcommander.go_to(p, v, a, 0.0, 0.0, h, 0.0, brake)]
        if settle > 0:
            pieces.append(hlcommander.go_to(h, zero, zero, 0.0, 0.0, h, 0.0, settle))
        top = h
        if move > 0:
            top = np.array([s[0], s[1], h[2]])
            pieces += [hlcommander.go_to(h, zero, zero, 0.0, 0.0, top, 0.0, move),
                       hlcommander.go_to(top, zero, zero, 0.0, 0.0, top, 0.0, SETTLE)]
        pieces.append(hlcommander.vertical(top, 0.0, float(s[2]), 0.0, False, land))
        out.append(np.stack(pieces))
    return np.stack(out), np.array(durations)


def _sample(coeffs: np.ndarray, starts: np.ndarray, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, velocities, accelerations (n, T, 3) of pieces (n, k, 4, 8) starting at `starts` (k + 1,) at
    times `ts` (T,), every drone on the same pieces' clock (the last piece held at its end)."""
    k = np.clip(np.searchsorted(starts, ts, side="right") - 1, 0, len(starts) - 2)
    tau = np.clip(ts - starts[k], 0.0, np.diff(starts)[k])
    c = coeffs[:, k, :3]  # (n, T, 3, 8)
    out = []
    for order in (0, 1, 2):
        basis = power_basis(tau, order)  # (T, 8)
        out.append(np.einsum("ntak,tk->nta", c, basis))
    return out[0], out[1], out[2]


def _durations(hold: np.ndarray, spot: np.ndarray, limits: Limits) -> tuple[float, float]:
    """The move's duration (0 when every spot is below its hold), long enough for the rest-to-rest profile to keep
    within the limits (peak speed 2.1875 Δ / T, acceleration 7.52 Δ / T²), and the landing's (s), as
    `Flight.land_time` times it (average 0.3 m/s)."""
    reach = float(np.linalg.norm(spot[:, :2] - hold[:, :2], axis=1).max())
    move = max(MIN_MOTION, reach / MOVE_SPEED, np.sqrt(PEAK_ACCEL * reach / limits.amax),
               PEAK_SPEED * reach / limits.vmax) * 1.01 if reach > 1e-4 else 0.0
    land = max(MIN_MOTION, float(hold[:, 2].max()) / LAND_SPEED)
    return round(float(move), 3), round(land, 3)


def _spots(hold: np.ndarray, fleet: Fleet) -> np.ndarray:
    """Landing spots (n, 3) on the floor for drones holding at `hold` (n, 3): lowest drone first, each the
    nearest of the grid around below it whose move and descent keep it clear of the boxes and walls and apart
    from the drones placed so far in both stages (exactly: common rest-to-rest profiles); a drone with no such
    spot keeps the one below it (and `check` names it)."""
    n = len(hold)
    floor = 0.0 if fleet.scene is None else float(fleet.scene.arena.lo[2])
    spots = np.column_stack([hold[:, :2], np.full(n, floor)])
    placed: list[int] = []
    offsets = spot_offsets()
    for i in np.argsort(hold[:, 2], kind="stable").tolist():
        cand = np.column_stack([hold[i, :2] + offsets, np.full(len(offsets), floor)])  # (K, 3)
        over = np.column_stack([cand[:, :2], np.full(len(cand), hold[i, 2])])
        ok = np.ones(len(cand), bool)
        if placed:
            p = np.array(placed)
            p_over = np.column_stack([spots[p, :2], hold[p, 2]])
            c = separation_radii(np.broadcast_to(fleet.radii[i], (len(p), 3)), fleet.radii[p]) + fleet.margin
            ok = (_segments_apart(np.broadcast_to(hold[i], over.shape), over, hold[p], p_over, c)
                  & _segments_apart(over, cand, p_over, spots[p], c))
        radius = float(fleet.obstacle_radius[i]) + fleet.margin
        spots[i] = next((spot for spot in cand[ok] if _path_clear(hold[i], spot, radius, fleet.scene)),
                        np.array([hold[i, 0], hold[i, 1], floor]))
        placed.append(i)
    return spots


def _segments_apart(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Per candidate k (a0, a1: (K, 3)), whether a drone moving straight from a0[k] to a1[k] keeps apart from every
    drone j moving from b0[j] to b1[j] (m, 3) on the same monotone profile, envelope radii c (m, 3) (exact: the
    relative motion is a straight segment)."""
    r0 = (a0[:, None] - b0[None]) / c[None]  # (K, m, 3)
    d = (a1[:, None] - b1[None]) / c[None] - r0
    dd = np.einsum("kmx,kmx->km", d, d)
    u = np.clip(np.divide(-np.einsum("kmx,kmx->km", r0, d), dd, out=np.zeros_like(dd), where=dd > 0), 0.0, 1.0)
    return np.linalg.norm(r0 + u[..., None] * d, axis=2).min(axis=1) >= 1 + SEP_TOL


def _path_clear(hold: np.ndarray, spot: np.ndarray, radius: float, scene: Scene | None) -> bool:
    """Whether the move from `hold` to above `spot` and the descent onto it keep a sphere of `radius` off every
    box, the side walls and the ceiling (sampled every 1 cm)."""
    if scene is None:
        return True
    above = np.array([spot[0], spot[1], hold[2]])
    path = [np.linspace(a, b, max(2, int(np.ceil(np.linalg.norm(b - a) / 0.01)) + 1))
            for a, b in ((hold, above), (above, spot))]
    return bool(_clearance_min(np.concatenate(path)[None], scene, np.array([radius + FAR_M]))[0] >= radius)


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
    contingency, rejected, measured = plan(fleet)
    result = check(fleet, contingency, measured)
    if not result.ok and not allow_unsafe:
        refuse(result, rejected, names)
    return contingency, result


def refuse(result: ContingencyCheck, rejected: Sequence[Unsafe], names: Sequence[str]) -> NoReturn:
    """InfeasibleError naming `result`'s first unsafe instant and pair and, for a gap, why the brake of its first
    left-out instant (of `plan`'s `rejected`) failed."""
    why = result.describe(names)
    gap = result.unsafe[0]
    cause = next((u for u in rejected if u.instant >= gap.instant - 1e-9), None)
    if cause is not None:
        other = f" and drone {names[cause.b]}" if cause.b is not None else ""
        why += (f"; at t = {cause.instant - result.shift:.2f} s the brake of drone {names[cause.a]}{other}: "
                f"{cause.what}")
    raise InfeasibleError(why + " (compile with --unsafe-aborts to write it anyway)", names[gap.a])
