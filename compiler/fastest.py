"""`--fastest` on a finer grid: more pieces per action, timed by toppra's profile and pulled towards it.

One degree-7 piece per action cannot follow a time-optimal profile (cruise at vmax, bang-bang acceleration): the
best single rest-to-rest piece needs 1.18× the bang-bang time when acceleration binds and up to 1.38× the cruise
time when speed binds, and the ∫‖a‖² cost alone picks a profile 1.22× slower than bang-bang. Here every schedule
step is split into substeps equal steps (the same actions, so corridors and relative units keep their meaning),
each drone's pieces are cut at those steps as far as its poly4d memory allows, the steps get the flight times of
toppra's time-optimal profile of the schedule-timed smoothing, and the QP's cost adds a pull of every piece
towards that profile (positions along the coarse path at toppra's times). Corners held inside their corridors
cannot follow a profile made for another path, so toppra then runs on the fine solution's own path and the QP
tracks that (retrack rounds). The result is one more `--fastest` candidate, stretched like the others until it
meets the limits; the shortest flight wins. Drones the relative refinement would make compressed keep their fine
layout unrefined while the QP keeps every row (smoother.Smoother.relaxed; if a solve fails, the stages run again on
the refined layout). substeps, track_weight and retrack were chosen by a sweep over the small shipped scenes and
the 2–20-drone lattice missions (2–4 substeps, weights 0.25–3000 in that sweep's cost unit, where 0.25 equals
today's track_weight, 0–3 rounds).
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from compiler import knobs, timewarp, timing
from compiler.errors import InfeasibleError
from compiler.flight import Swarm, Timed
from compiler.grid import StepGrid
from compiler.layout import Frame, Layout, coarsest
from compiler.smoother import Smoother, Smoothing, Solved, full_ctrl, grid_problem, relaxed
from compiler.timing import (
    Base,
    Candidate,
    Stage,
    final,
    floored,
    largest,
    peaks,
    predicted,
    short_piece_floor,
    steps,
    stretch,
    trajectories,
    uniform_alpha,
)
from core import bezier
from core.model import Limits
from core.trajectory import MAX_POLY4D_PIECES, Trajectory

log = logging.getLogger(__name__)

_P = bezier.SIZE
_U = (np.arange(knobs.KNOBS.samples) + 0.5) / knobs.KNOBS.samples
_W0 = bezier.derivative_weights(_U, 0)


def subdivide(grid: StepGrid, k: int) -> StepGrid:
    """The grid with every step split into k equal steps (positions linear in time inside a step)."""
    n, m = grid.active.shape
    f = np.arange(k + 1) / k
    times = np.concatenate([(grid.times[:-1, None] + grid.durations[:, None] * f[None, :-1]).reshape(-1),
                            [grid.times[-1]]])
    p = grid.p0[:, :, None, :] + (grid.p1 - grid.p0)[:, :, None, :] * f[None, None, :, None]  # (n, m, k + 1, 3)

    def rep(a: np.ndarray) -> np.ndarray:
        return np.repeat(a, k, axis=1)

    return StepGrid(times, p[:, :, :-1].reshape(n, m * k, 3), p[:, :, 1:].reshape(n, m * k, 3), rep(grid.seg0),
                    rep(grid.seg1), rep(grid.action), rep(grid.active))


def fine_layout(grid: StepGrid, keep: np.ndarray) -> Layout:
    """One piece per action, then the longest pieces halved (at step boundaries) while drone i's pieces, with a
    hold before its window, stay keep[i] below the poly4d limit."""
    lay = coarsest(grid)
    cuts = lay.cuts.copy()
    d = grid.durations
    for i in np.flatnonzero(grid.active.any(axis=1)).tolist():
        first = int(np.argmax(grid.active[i]))
        budget = MAX_POLY4D_PIECES - int(keep[i]) - (first > 0) - int(cuts[i].sum())
        win = np.flatnonzero(grid.active[i])
        for _ in range(max(budget, 0)):
            starts = win[cuts[i, win]]
            ends = np.concatenate([starts[1:], [win[-1] + 1]])
            length = np.array([d[a:b].sum() for a, b in zip(starts, ends, strict=True)])
            length[ends - starts < 2] = 0.0
            if not np.any(length > 0):
                break
            p = int(np.argmax(length))
            cuts[i, (starts[p] + ends[p]) // 2] = True
    return Layout(cuts, lay.active)


def _fitting(problem: Smoothing, coarse: Smoother, durations: np.ndarray) -> Smoother:
    """A smoother of `problem` on the finest layout whose relative refinement keeps poly4d every drone that is
    poly4d on the coarse grid (a compressed drone's pieces last ≥ 0.3 s: extra pieces would slow the flight)."""
    grid = problem.grid
    keep = np.full(grid.active.shape[0], knobs.KNOBS.reserve)
    for _ in range(knobs.KNOBS.layout_tries):
        sm = Smoother(problem, fine_layout(grid, keep), coarse.solver, coarse.names)
        sm.frames(durations)
        over = np.array([sm.compressed(i) and not coarse.compressed(i) for i in range(len(keep))], dtype=bool)
        if not over.any():
            return sm
        first = np.argmax(grid.active, axis=1) > 0
        keep = np.where(over, keep + sm.layout.n_pieces + first - MAX_POLY4D_PIECES + knobs.KNOBS.reserve, keep)
    sm = Smoother(problem, coarsest(grid), coarse.solver, coarse.names)  # no extra pieces at all
    sm.frames(durations)
    return sm


@dataclass(frozen=True, eq=False)
class Pull:
    """A cost term pulling every piece towards `target` (drone, flight time) → position, track_weight per sample."""

    target: Warped

    @cached_property
    def key(self) -> bytes:
        h = hashlib.sha256()
        for a in (self.target.ctrl, self.target.durations, self.target.tau):
            h.update(np.ascontiguousarray(a).tobytes())
        return h.digest()

    def terms(self, fr: Frame) -> tuple[sp.csc_matrix, np.ndarray]:
        k, K = fr.n_pieces, knobs.KNOBS
        t = fr.t0[:, None] + fr.T[:, None] * _U[None, :]  # (K, S)
        y = self.target(np.repeat(fr.piece_drone, K.samples), t.reshape(-1), fr.times).reshape(k, K.samples, 3)
        w = K.cost_scale * K.track_weight / K.samples / float(np.median(fr.T)) ** 4  # e costs as an accel e / T²
        h = w * (_W0.T @ _W0)  # (8, 8) per axis
        g = -w * np.einsum("sl,ksa->kla", _W0, y)  # (K, 8, 3)
        var = np.arange(fr.n_vars).reshape(k, _P, 3)
        rows = np.broadcast_to(var[:, :, None, :], (k, _P, _P, 3)).reshape(-1)
        cols = np.broadcast_to(var[:, None, :, :], (k, _P, _P, 3)).reshape(-1)
        vals = np.broadcast_to(h[None, :, :, None], (k, _P, _P, 3)).reshape(-1)
        return sp.csc_matrix((vals, (rows, cols)), shape=(fr.n_vars, fr.n_vars)), g.reshape(-1)


@dataclass(frozen=True, eq=False)
class Warped:
    """A path (control points ctrl (n, m, 3, 8) over steps of `durations`) flown on toppra's profile `prof`, with
    `tau` (m·k + 1,): toppra's flight time at the boundaries of the fine steps it is tracked on."""

    ctrl: np.ndarray
    durations: np.ndarray
    prof: timewarp.Profile
    tau: np.ndarray

    @classmethod
    def of(cls, ctrl: np.ndarray, durations: np.ndarray, limits: Limits, k: int) -> Warped | None:
        """toppra on the path (fine boundaries: every step of `durations` split into k; None if toppra fails)."""
        prof = timewarp.toppra_profile(ctrl, durations, limits)
        if prof is None:
            return None
        t = np.concatenate([[0.0], np.cumsum(durations)])
        f = np.arange(k) / k
        s = np.concatenate([(t[:-1, None] + durations[:, None] * f[None, :]).reshape(-1), [t[-1]]])
        return cls(ctrl, durations, prof, prof.at(s))

    def __call__(self, drone: np.ndarray, t: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Positions (N, 3) of drones `drone` at flight times t of fine steps `times` (each step on its own part of
        the profile: stretching a step slows the path there)."""
        k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
        f = np.clip((t - times[k]) / np.maximum(times[k + 1] - times[k], 1e-12), 0.0, 1.0)
        s = self.prof.position(self.tau[k] + f * (self.tau[k + 1] - self.tau[k]))
        bounds = np.concatenate([[0.0], np.cumsum(self.durations)])
        b = np.clip(np.searchsorted(bounds, s, side="right") - 1, 0, len(self.durations) - 1)
        u = np.clip((s - bounds[b]) / self.durations[b], 0.0, 1.0)
        return np.einsum("saj,sj->sa", self.ctrl[drone, b], bezier.derivative_weights(u, 0))


def fastest(sm: Smoother, start: Base, default: Timed, iterations: int, swarm: Swarm) -> Timed:
    """The shortest of: the default's flight; the time pipeline from toppra's optimum along the retimed solution's
    own path (a re-solve at shorter durations straightens corners, so its path's optimum is shorter: up to
    retime_rounds re-solves while it shortens, on QPs up to max_vars; beyond, from toppra's seed); and, when the
    best so far flies more than fine_ratio × its own optimum, the finer-grid candidate (on QPs up to max_vars).
    On QPs of more than fine_first_vars variables the finer grid goes first (it won on every such case measured),
    and the retimed pipeline runs only if the best is still that far from its optimum.
    The result reports toppra's optimum along its own flown paths."""
    big = largest(start.sol)

    def fine() -> Timed | None:
        return fine_timed(sm, start.sol, start.limits, swarm) if big <= knobs.KNOBS.max_vars else None

    def retimed() -> Timed:
        return _retimed(sm, start, iterations, swarm)

    first, second = (fine, retimed) if knobs.KNOBS.fine_first_vars < big <= knobs.KNOBS.max_vars else (retimed, fine)
    best = _shorter(default, _tried(first))
    optimum = flown_optimum(best.trajectories, start.limits)
    if _far(best, optimum):
        other = _shorter(best, _tried(second))
        if other is not best:
            best, optimum = other, flown_optimum(other.trajectories, start.limits)
    log.debug("fastest: %.3f s (optimum %s)", best.duration, optimum)
    return replace(best, optimal_duration=optimum)


def _retimed(sm: Smoother, start: Base, iterations: int, swarm: Swarm) -> Timed:
    """The time pipeline from the last retiming of the path (else from toppra's seed of the schedule-timed solve)."""
    fast = start.fast()
    big = largest(start.sol)
    seed = _retimed_seed(sm, start, fast) if big <= knobs.KNOBS.max_vars and fast is not None else None
    return timing.timed(sm, start if seed is None else start.retimed_from(seed), True, iterations, swarm)


def _tried(run: Callable[[], Timed | None]) -> Timed | None:
    """A candidate, or None if it has none (InfeasibleError: logged)."""
    try:
        return run()
    except InfeasibleError as exc:
        log.info("fastest: %s", exc)
        return None


def _shorter(best: Timed, other: Timed | None) -> Timed:
    """`other` if it flies shorter than `best`, else `best`."""
    return other if other is not None and other.duration < best.duration else best


def _far(best: Timed, optimum: float | None) -> bool:
    """Whether a flight is more than fine_ratio × its own optimum (or that is unknown)."""
    return optimum is None or best.duration > knobs.KNOBS.fine_ratio * optimum


def _retimed_seed(sm: Smoother, start: Base, fast: np.ndarray) -> np.ndarray | None:
    """toppra's optimum along the path re-solved at toppra's optimum `fast`, while that shortens (None: never)."""
    seed = None
    d = floored(fast, start.floor)
    for r in range(knobs.KNOBS.retime_rounds):
        sol = sm.solve(d, Stage.RETIME.label(r + 1))  # the first: the default's, if it retimed
        again = timewarp.optimal_durations(full_ctrl(sm.grid, sol), d, start.limits)
        if again is None or (seed is not None and again.sum() >= (1 - knobs.KNOBS.squeeze) * seed.sum()):
            break
        seed = again
        d = floored(again, start.floor)
    return seed


def fine_timed(coarse: Smoother, start: Solved, limits: Limits, swarm: Swarm) -> Timed | None:
    """The fine-grid candidate from the path of `start` (a solve on `coarse`'s grid): trajectories and the flight
    times of that grid's boundaries (None if toppra fails)."""
    t0 = time.perf_counter()
    grid, rec = coarse.grid, coarse.rec
    fit = Limits(limits.vmax * knobs.KNOBS.headroom, limits.amax * knobs.KNOBS.headroom)
    warped = Warped.of(full_ctrl(grid, start), start.durations, limits, knobs.KNOBS.substeps)
    if warped is None:
        return None
    problem, _, _ = grid_problem(subdivide(grid, knobs.KNOBS.substeps), swarm)
    d0 = steps(np.diff(warped.tau))
    sm = _fitting(problem, coarse, d0)
    rec.timings["fine_setup"] = time.perf_counter() - t0

    out = relaxed(sm, d0, lambda s: _fine_flight(s, warped, fit, limits, d0))
    rec.diagnostics.fine_relaxed_drones, rec.diagnostics.fine_relax_failed = out.drones, out.failed
    best = out.value
    flight = np.concatenate([[0.0], np.cumsum(best.durations)])
    return Timed(trajectories(sm, best.sol, flight), flight[::knobs.KNOBS.substeps])


def _fine_flight(sm: Smoother, warped: Warped, fit: Limits, limits: Limits, d0: np.ndarray) -> Candidate:
    """The fine grid's time stages from toppra's profile `warped` (step durations d0): track it (its cost pulled
    towards that profile), retrack toppra on the solution's own path, refine, final."""
    plain = sm.problem
    sm.use(replace(plain, costs=(Pull(warped),)))
    floor = np.maximum(short_piece_floor(sm, d0), 1e-3)
    durations = floored(d0, floor)
    sol = sm.solve(durations, Stage.FINE.label())
    candidates = [Candidate(sol, durations)]
    for it in range(knobs.KNOBS.retrack):
        # toppra again, on the fine solution's own path: a profile its pieces can follow (corners within the tubes)
        again = Warped.of(full_ctrl(sm.grid, sol), durations, limits, 1)
        if again is None:
            break
        sm.use(replace(plain, costs=(Pull(again),)))
        durations = floored(np.diff(again.tau), floor)
        sol = sm.solve(durations, Stage.FINE_RETRACK.label(it + 1))
        candidates.append(Candidate(sol, durations))
    candidates += stretch(sm, candidates[-1], fit, floor, Stage.FINE_REFINE, knobs.KNOBS.refine)
    for c in candidates:
        log.debug("fine candidate: %.3f s at peaks %.3f of the fit (v %.3f, a %.3f)", c.durations.sum(),
                  uniform_alpha(sm, c.sol, fit, 1.0), *peaks(sm, c.sol))
    best = min(candidates, key=lambda c: predicted(sm, c, fit))
    lo_alpha = float(np.max(floor / best.durations))
    return final(sm, best, fit, max(uniform_alpha(sm, best.sol, fit), lo_alpha), lo_alpha, False)


def flown_optimum(trajs: list[Trajectory], limits: Limits) -> float | None:
    """toppra's joint time-optimal flight time along the paths of `trajs` (timewarp.toppra_profile, the
    verifier's |v| and |a| limits), the drones' pieces split at the union of their boundaries."""
    # whole µs: the boundaries are whole ms, and float noise between drones must not leave steps of 1e-9 s (their
    # split control points would show rounding as huge derivatives)
    bounds = np.unique(np.rint(np.concatenate([t.starts for t in trajs]) * 1e6)) / 1e6
    durations = np.diff(bounds)
    mid = (bounds[:-1] + bounds[1:]) / 2
    ctrl = np.empty((len(trajs), len(durations), 3, _P))
    for i, t in enumerate(trajs):
        pts = t.to_bezier()[:, :3]  # (k, 3, 8)
        starts = t.starts
        k = np.clip(np.searchsorted(starts, mid, side="right") - 1, 0, t.n_pieces - 1)
        inside = mid < starts[-1]
        f0 = np.clip((bounds[:-1] - starts[k]) / t.durations[k], 0.0, 1.0)
        f1 = np.clip((bounds[1:] - starts[k]) / t.durations[k], 0.0, 1.0)
        split = np.einsum("sjl,sal->saj", bezier.split_matrices(f0, f1), pts[k])
        ctrl[i] = np.where(inside[:, None, None], split, t.end[None, :, None])  # the last point is held after
    d = timewarp.optimal_durations(ctrl, durations, limits)
    return None if d is None else float(d.sum())
