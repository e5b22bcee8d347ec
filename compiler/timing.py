"""The time stages: step durations for the smoothing QPs, shared by all drones (one warp), as functions over typed
values.

A `Candidate` is a solve and the step durations it was solved at; a `Stage` names each step of the pipeline (the
timer's and the progress' names). The steps: `base` solves at the schedule's step durations (with toppra's joint
time-optimal durations of that motion, `Base.fast`, computed at once only for cheap QPs, else when a stage needs
them); `stretch` lengthens just the steps over the limits, overshooting (several stretches solved in one batch);
`final` re-solves at a uniform stretch of the best candidate, in whole milliseconds, so the flown pieces are C³ in
flight time exactly (the stretch corrected by the re-solved peaks; a candidate that already meets the limits is
flown as solved unless the stretch would save squeeze of its flight); `predicted` ranks candidates by the flight a
uniform stretch to the limits would give. `timed` composes them into the default pipeline: the plan's pace when it
meets the limits, else `pace` stretches, then `retime` (re-solve at toppra's durations) only when the pace stays
far off (with `fastest` always; `refine` then stretches the steps still over the limits), then `final`. By default
the flight is never shorter than the makespan; compiler.fastest composes the same steps into `--fastest`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np

from compiler import knobs
from compiler.constraints import Relative
from compiler.diagnostics import Recorder
from compiler.errors import InfeasibleError
from compiler.flight import Swarm, Timed
from compiler.grid import StepGrid, quantise_ms
from compiler.smoother import Smoother, Solved, full_ctrl, reseparate
from core import bezier
from core.model import Limits
from core.trajectory import Trajectory

log = logging.getLogger(__name__)



_P = bezier.SIZE
_U = np.linspace(0, 1, 33)
_BASIS1 = bezier.derivative_weights(_U, 1)
_BASIS2 = bezier.derivative_weights(_U, 2)


class Stage(StrEnum):
    """A step of the time pipeline; `label(round)` is its name in the timer and the progress."""

    SCHEDULE = "schedule"
    PACE = "pace"
    RETIME = "retime"
    ITERATION = "iteration"
    REFINE = "refine"
    FINAL = "final"
    FINE = "fine"
    FINE_RETRACK = "fine_retrack"
    FINE_REFINE = "fine_refine"

    def label(self, round: int = 1) -> str:
        """"pace1", "refine2", …: every round of a stretch numbered; "retime", "final" numbered from round 2."""
        if self in (Stage.SCHEDULE, Stage.FINE) or (self in (Stage.RETIME, Stage.FINAL) and round == 1):
            return self.value
        return f"{self.value}{round}"


@dataclass(frozen=True, eq=False)
class Candidate:
    """A solve and the step durations (whole ms) it was solved at."""

    sol: Solved
    durations: np.ndarray


@dataclass(eq=False)
class Base:
    """The schedule-timed solve both timings start from (solved once, shared by the default and `fastest`): its
    step durations, solution, the compressed drones' duration floor per step, the uniform stretch's flight, and
    `fast()`: toppra's joint time-optimal step durations of its motion (None if toppra failed), computed once when
    first asked for."""

    grid: StepGrid
    limits: Limits
    durations: np.ndarray
    sol: Solved
    floor: np.ndarray
    uniform_duration: float
    rec: Recorder
    _fast: tuple[np.ndarray | None] | None = None

    def fast(self) -> np.ndarray | None:
        if self._fast is None:
            from compiler import timewarp  # toppra (and what it imports) only where retiming is asked for

            t0 = time.perf_counter()
            fast = timewarp.toppra_durations(full_ctrl(self.grid, self.sol), self.durations, self.limits)
            self.rec.timings["toppra"] = time.perf_counter() - t0
            self.rec.report("toppra", 1.0)
            self._fast = (fast,)
        return self._fast[0]

    @property
    def optimal_duration(self) -> float | None:
        """toppra's optimum of the schedule-timed motion, if computed (and found)."""
        fast = None if self._fast is None else self._fast[0]
        return None if fast is None else float(fast.sum())

    def retimed_from(self, fast: np.ndarray) -> Base:
        """This start with toppra's durations replaced by `fast` (a retiming of another path)."""
        return replace(self, _fast=(fast,))


def base(sm: Smoother, limits: Limits) -> Base:
    """Solve at the schedule's own step durations (whole ms, the compressed drones' floor applied), on `sm`'s layout
    as refined at them (smoother.relaxed refines it first); retime it at once only when its QP is cheap (reported
    beside the flight), else when a timing stage asks for it."""
    sched_d = schedule_steps(sm.grid)
    sched_d = floored(sched_d, short_piece_floor(sm, sched_d))
    sol = sm.solve(sched_d, Stage.SCHEDULE.label())
    uniform = float(uniform_alpha(sm, sol, limits) * sched_d.sum())
    out = Base(sm.grid, limits, sched_d, sol, np.maximum(short_piece_floor(sm, sched_d), 1e-3), uniform, sm.rec)
    if largest(sol) <= knobs.KNOBS.cheap_vars:
        out.fast()
    return out


def schedule_steps(grid: StepGrid) -> np.ndarray:
    """The schedule's own step durations, their boundaries rounded up to whole ms."""
    return steps(grid.durations, up=True)


def largest(sol: Solved) -> int:
    """Variables of the solve's largest QP."""
    return max(fr.n_vars for fr in sol.frames)


def timed(sm: Smoother, start: Base, fastest: bool, iterations: int, swarm: Swarm) -> Timed:
    """The default time pipeline (module docstring) from the schedule-timed solve: pace, retime, (iterations),
    refine, final. `fastest`: retime always and no floor at the plan's pace."""
    sched = Candidate(start.sol, start.durations)
    limits = start.limits
    candidates = [sched]
    retime = True
    if not fastest and iterations == 0:
        if uniform_alpha(sm, sched.sol, limits, margin=1.0) <= 1.0:
            # the plan's pace already meets the limits: fly the schedule's own timing
            return flown(sm, sched)
        # stretch just the steps over the limits; toppra's retiming only if that stays far from the plan's pace
        candidates += stretch(sm, sched, limits, start.floor, Stage.PACE, knobs.KNOBS.pace)
        near = knobs.KNOBS.near_pace if largest(sched.sol) <= knobs.KNOBS.cheap_vars else knobs.KNOBS.far_pace
        retime = min(predicted(sm, c, limits) for c in candidates) > near * sched.durations.sum()
    fast = start.fast() if retime else None
    if fast is not None:
        retimed = _retimed(sm, floored(fast, start.floor), iterations, swarm)
        candidates.append(retimed)
        candidates += stretch(sm, retimed, limits, start.floor, Stage.REFINE, knobs.KNOBS.refine)
    for c in candidates:
        log.debug("candidate: %.3f s at peaks %.3f of the limits", c.durations.sum(),
                  uniform_alpha(sm, c.sol, limits, 1.0))
    best = min(candidates, key=lambda c: predicted(sm, c, limits))
    # by default the plan's pace: no shorter than its makespan (steps may differ: one warp shared by all drones)
    pace = 0.0 if fastest else float(sched.durations.sum() / best.durations.sum())
    lo_alpha = max(float(np.max(start.floor / best.durations)), pace)
    alpha = max(uniform_alpha(sm, best.sol, limits), lo_alpha)
    return flown(sm, final(sm, best, limits, alpha, lo_alpha, largest(best.sol) > knobs.KNOBS.cheap_vars))


def _retimed(sm: Smoother, durations: np.ndarray, iterations: int, swarm: Swarm) -> Candidate:
    """The solve at toppra's durations, after `iterations` re-separations of the relative rows."""
    sol = sm.solve(durations, Stage.RETIME.label())
    for it in range(iterations):
        t0 = time.perf_counter()
        sm.use(replace(sm.problem, relative=Relative(reseparate(sm, sol, swarm), sm.grid.p0)))
        sm.rec.timings[f"reseparate{it + 1}"] = time.perf_counter() - t0
        sol = sm.solve(durations, Stage.ITERATION.label(it + 1))
    return Candidate(sol, durations)


def flown(sm: Smoother, c: Candidate) -> Timed:
    """The candidate as flown: its trajectories and flight times (its cost recorded)."""
    sm.rec.diagnostics.cost = c.sol.cost
    flight = np.concatenate([[0.0], np.cumsum(c.durations)])
    return Timed(trajectories(sm, c.sol, flight), flight)


def predicted(sm: Smoother, candidate: Candidate, limits: Limits) -> float:
    """The flight a candidate would give stretched uniformly to the limits (its geometry held)."""
    return uniform_alpha(sm, candidate.sol, limits) * float(candidate.durations.sum())


def stretch(
    sm: Smoother, start: Candidate, limits: Limits, floor: np.ndarray, stage: Stage, how: knobs.Stretch
) -> list[Candidate]:
    """Up to `how.rounds` rounds, each stretching only the steps whose pieces exceed the limits, by their own ratio
    to each of `how.powers` (solved together: the re-solve moves some of the peak into the neighbouring
    steps, and the overshoot lands under the limits); a round goes on from its best predicted candidate, and the
    rounds stop once that meets the limits (more rounds only lengthen)."""
    out: list[Candidate] = []
    at = start
    for r in range(how.rounds):
        if uniform_alpha(sm, at.sol, limits, margin=1.0) <= 1.0:
            break
        demand = np.maximum(step_demand(sm, at.sol, limits) * knobs.KNOBS.fit_margin, 1.0)
        tries = [floored(at.durations * demand**k, floor) for k in how.powers]
        found = [Candidate(s, d) for s, d in zip(sm.solve_many(tries, stage.label(r + 1)), tries, strict=True)]
        out += found
        at = min(found, key=lambda c: predicted(sm, c, limits))
    return out


def final(
    sm: Smoother, best: Candidate, limits: Limits, alpha: float, lo_alpha: float, spread: bool
) -> Candidate:
    """Re-solve at exactly the durations flown (whole ms: C³ in flight time): the uniform stretch α ≥ lo_alpha of
    `best`, corrected by the re-solved peaks (they move with α) until the smallest α tried that meets the limits.
    When `best` meets the limits it counts as α = 1 (flown unless α is squeeze shorter, and only if α = 1 is
    allowed: lo_alpha ≤ 1, else it would fly short of the pace or the compressed floor).
    With `spread` (a large QP: each solve counts) each round also tries α·(1 − final_spread) in the same batch (the
    re-solved peaks often fall faster than 1/α), and the rounds stop once less than squeeze is left to gain."""
    good: tuple[float, Candidate, float] | None = None
    ratio = uniform_alpha(sm, best.sol, limits, margin=1.0)
    if ratio <= 1.0 and lo_alpha <= 1.0:
        good = (1.0, best, ratio)
    bad, bad_ratio = 0.0, np.inf
    K = knobs.KNOBS
    for r in range(K.final_rounds):
        if good is not None and (alpha >= good[0] * (1 - K.squeeze if r == 0 or spread else 0.99) or alpha <= bad):
            break
        alphas = [alpha, alpha * (1 - K.final_spread)] if spread else [alpha]
        tries = [_final_steps(sm, best.durations * a) for a in alphas]
        sols = sm.solve_many(tries, Stage.FINAL.label(r + 1))
        for a, durations, sol in zip(alphas, tries, sols, strict=True):
            ratio = uniform_alpha(sm, sol, limits, margin=1.0)
            log.debug("final round %d: %.3f s, peaks at %.4f of the limits", r + 1, durations.sum(), ratio)
            if ratio <= 1.0:
                if good is None or a < good[0]:
                    good = (a, Candidate(sol, durations), ratio)
            elif a > bad:
                bad, bad_ratio = a, ratio
        if good is None:
            alpha = bad * bad_ratio * K.fit_margin
        else:
            alpha = max(lo_alpha, good[0] * good[2] * K.fit_margin, (good[0] + bad) / 2)
    if good is None:
        raise InfeasibleError(f"the smoothed plan stays {bad_ratio:.3f}× over the limits after {K.final_rounds} "
                              "stretches")
    return good[1]


def _final_steps(sm: Smoother, durations: np.ndarray) -> np.ndarray:
    """Step boundaries to the nearest ms (each step rounded up added 40 ms to aviary_3d_8_margin's 4.83 s
    `--fastest` flight of 473 steps), the compressed drones' floor applied."""
    d = steps(durations)
    return floored(d, short_piece_floor(sm, d))


def uniform_alpha(sm: Smoother, sol: Solved, limits: Limits, margin: float = knobs.KNOBS.fit_margin) -> float:
    """The uniform stretch (≥ 1 only if needed, < 1 allowed) that brings the peaks to the limits."""
    v, a = peaks(sm, sol)
    return max(v / limits.vmax, np.sqrt(a / limits.amax)) * margin


def short_piece_floor(sm: Smoother, durations: np.ndarray) -> np.ndarray:
    """Per step the shortest duration at which every piece of a compressed drone still lasts min_step_compressed
    (its steps scaled alike): below `durations` where its pieces are longer, above where they are shorter."""
    floor = np.zeros_like(durations)
    piece_of = sm.layout.piece_of()
    for i in range(sm.grid.active.shape[0]):
        if not sm.grid.active[i].any() or not sm.compressed(i):
            continue
        steps = np.flatnonzero(piece_of[i] >= 0)
        k = piece_of[i, steps]
        pd = np.bincount(k, weights=durations[steps])
        scale = (knobs.KNOBS.min_step_compressed / pd)[k]
        floor[steps] = np.maximum(floor[steps], durations[steps] * scale)
    return floor


def steps(durations: np.ndarray, up: bool = False) -> np.ndarray:
    """Step durations whose boundaries are whole milliseconds (each step ≥ 1 ms; `up`: none gets shorter)."""
    return np.diff(quantise_ms(np.concatenate([[0.0], np.cumsum(durations)]), up=up))


def floored(durations: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """Whole-millisecond step durations, none shorter than `durations` or the compressed drones' `floor` (rounded
    up: to the nearest ms a step could fall short of its floor, and the final stage would then refuse it)."""
    return steps(np.maximum(durations, floor), up=True)


def piece_peaks(sm: Smoother, sol: Solved) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per drone its pieces' largest sampled |v| and |a| (K,) each (33 samples per piece).

    Compressed drones are sampled as stored: control points rounded to whole mm, which shows in |a| on short
    pieces (the rounding does not scale with a stretch, so a fit on it holds for the stored bytes), and their
    peaks count 1 / compressed_headroom higher: they are fitted with headroom, the poly4d drones to the limits.
    Measured once per solve and layout (which drones are compressed depends on it; the timing stages ask often)."""
    if sol.peaks is not None and sol.peaks[0] is sm.layout:
        return sol.peaks[1]
    out = {}
    for i, c in sol.ctrl.items():
        t = sol.piece_durations(i)[:, None, None]
        pts = c[:, :3]
        if sm.compressed(i):
            pts = np.rint(pts * 1000.0) / 1000.0
        v = np.einsum("kaj,uj->kua", pts, _BASIS1) / t
        a = np.einsum("kaj,uj->kua", pts, _BASIS2) / t**2
        scale = 1.0 / knobs.KNOBS.compressed_headroom if sm.compressed(i) else 1.0
        out[i] = scale * np.linalg.norm(v, axis=2).max(axis=1), scale * np.linalg.norm(a, axis=2).max(axis=1)
    sol.peaks = (sm.layout, out)
    return out


def peaks(sm: Smoother, sol: Solved) -> tuple[float, float]:
    """The solve's largest sampled |v| and |a| over all drones (as piece_peaks measures them)."""
    found = piece_peaks(sm, sol).values()
    return max((float(v.max()) for v, _ in found), default=0.0), max((float(a.max()) for _, a in found), default=0.0)


def step_demand(sm: Smoother, sol: Solved, limits: Limits) -> np.ndarray:
    """Per grid step the stretch its slowest piece needs to meet the limits: max(v / vmax, √(a / amax))."""
    out = np.zeros(sm.grid.n_steps)
    for i, (v, a) in piece_peaks(sm, sol).items():
        fr = sol.frame_of(i)
        steps = np.flatnonzero(fr.step_piece[i] >= 0)
        local = fr.step_piece[i, steps] - np.flatnonzero(fr.piece_drone == i)[0]
        need = np.maximum(v / limits.vmax, np.sqrt(a / limits.amax))[local]
        out[steps] = np.maximum(out[steps], need)
    return out


def trajectories(sm: Smoother, sol: Solved, flight: np.ndarray) -> list[Trajectory]:
    """Per drone: a hold before its window, its pieces, nothing after (the firmware holds the last point)."""
    grid = sm.grid
    n = grid.active.shape[0]
    out = []
    for i in range(n):
        if i not in sol.ctrl:
            c = np.zeros((1, 4, _P))
            c[0, :3] = grid.p0[i, 0][:, None]
            out.append(Trajectory.from_bezier(c, np.array([flight[-1]])))
            continue
        pieces = [sol.ctrl[i]]
        times = [sol.piece_durations(i)]
        first = int(np.argmax(grid.active[i]))
        if first > 0:
            c = np.zeros((1, 4, _P))
            c[0, :3] = grid.p0[i, first][:, None]
            pieces.insert(0, c)
            times.insert(0, np.array([flight[first]]))
        out.append(Trajectory.from_bezier(np.concatenate(pieces), np.concatenate(times)))
    return out
