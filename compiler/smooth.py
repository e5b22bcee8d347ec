"""Smoothing: one sparse QP per group of coupled drones in Bézier control points, then the shared time warp.

Variables: degree-7 pieces over each drone's window (first move to last move), 8 control points × (x, y, z); yaw
stays 0. Constraints (compiler.constraints): rest at both ends, C³ joints in flight time, every piece in its
corridor and obstacle halfspaces, and every nearby pair's relative motion in its relative safe corridor. The
relative rows couple two drones, so drones are solved together per connected component of the pair graph
(components in parallel). The layout starts with one piece per action and is refined only where the seed — every
piece rest-to-rest along its segment — breaks a relative row, so each QP has a feasible point by construction
and no step is ever flown rest-to-rest on purpose. A drone that refinement would push out of poly4d (more pieces
than its memory holds in that format) keeps one piece per action, as long as its QP keeps every row without the
seed (`Smoother.relax`); should a solve there fail, the timing starts again on the refined layout.
Cost: ∫‖a‖² + 5e-3 ∫‖snap‖² (Hönig et al. 2018).

With a whole-swarm QP a drone that arrives early settles into its goal: its window runs on SETTLE s into the hold.

Time (named stages, one warp shared by all drones): `schedule` solves at the schedule's step durations (with
toppra's joint time-optimal durations of that motion, both shared by the default and `fastest`; computed at once
only for cheap QPs, else when a stage needs them) and, when that meets the limits, flies it (the plan's pace); else
`pace` stretches just the steps over the limits, overshooting (several stretches solved in one batch, in parallel
for large QPs), and `retime` re-solves at toppra's durations only when the pace stays far off (with `fastest`
always; `refine` then stretches the steps still over the limits);
`final` re-solves at a uniform stretch of the best of these, in whole milliseconds, so the flown pieces are C³ in
flight time exactly; the stretch is corrected by the re-solved peaks, and a candidate that already meets the limits
is flown as solved unless the stretch would save SQUEEZE of its flight. A solve whose inputs did not change is
never repeated. By default the flight is never shorter than the makespan; `fastest` flies the shortest found.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TypeVar

import numpy as np
import scipy.sparse as sp

from compiler import qp
from compiler.constraints import Constraint, Continuity, Corridor, Halfspaces, Relative, Rest, Rows
from compiler.corridor import corridors, segment_clearance
from compiler.errors import InfeasibleError
from compiler.grid import StepGrid, quantise_ms
from compiler.layout import Frame, Layout, coarsest, frame, refine, to_ctrl
from compiler.relative import Units, margin_metres, pair_radii, relative_units, too_close
from core import bezier
from core.model import Limits, Scene, Schedule
from core.rounding import rounded
from core.trajectory import MAX_POLY4D_PIECES, Trajectory

log = logging.getLogger(__name__)

ACCEL_WEIGHT = 1.0
#: Snap weight (Hönig et al. 2018: 5e-3 in seconds) at a frame whose median piece lasts SNAP_REF_PIECE s.
SNAP_WEIGHT = 5e-3
SNAP_REF_PIECE = 0.5
#: Pieces shorter than this fraction of the frame's median piece are weighted as if that long in the cost
#: (constraints stay exact): keeps the 1/T⁷ snap term of millisecond pieces from swamping the QP's scaling.
COST_MIN_FRACTION = 0.25
#: Weight pulling the solution towards the seed (keeps the QP strictly convex where the cost is flat).
REG = 1e-6
#: The cost's unit: a piece flown at 1 m/s² costs ≈ COST_SCALE. Clarabel (its tolerances, equilibration bounds and
#: regularisation fixed) stops early on this QP at small objective scales — with the rest points substituted out
#: its own objective carries a constant ≈ 4e9 × the optimal cost (aviary_3d_8_margin) — and returned "almost
#: solved" points at up to twice the optimal cost, 5.7× over the limits at the plan's pace there. Measured on the
#: QPs of that scene, aviary_3d, hall_3d and 50 drones: within 0.1 % of the best objective, in the fewest
#: iterations, at 1e6–1e10; inaccurate at 1–1e4, failing at 1e12.
COST_SCALE = 1e8
#: Shortest piece (s) of a drone whose trajectory goes into the compressed format (int16 mm control points show
#: their rounding in |v| and |a| as 7·0.5 mm/T and 42·1 mm/T²).
MIN_STEP_COMPRESSED = 0.3
COMPRESSED_HEADROOM = 0.95
#: With a whole-swarm QP (more than CHEAP_VARS variables) each drone's window runs on this long (s) into its hold
#: at the goal (StepGrid.active), where the flight has the time and the extra piece keeps its format: it may come
#: to rest after the scheduled arrival, inside the goal's corridor and every relative row, instead of braking hard
#: into it (200 drones at the plan's pace: 45 pieces over the limits, up to 1.36 of them, most of them last pieces,
#: without it; none with it). Not for small QPs: there a pace stage is cheap, and foam_board_vertical flies 7.85 s
#: settled against 7.66 s.
SETTLE = 0.5
#: The fit aims this much below the limits (the verifier samples more densely than the fit).
FIT_MARGIN = 1.005
#: By default toppra's retiming is tried only when stretching the steps over the limits leaves the flight longer
#: than NEAR_PACE times the plan's pace — FAR_PACE when the largest QP has more than CHEAP_VARS variables (at 200
#: drones retiming saves 2 % of the flight for 3 more solves of the whole swarm's QP, +15 s; on aviary_3d_8 it
#: makes 7.12 s of 7.80 s for 1 s).
NEAR_PACE = 1.02
FAR_PACE = 1.15
CHEAP_VARS = 20_000
#: The final stage re-solves a candidate that already meets the limits only for a flight this much shorter.
SQUEEZE = 0.03
#: Rounds that stretch just the steps over the limits and solve again (after toppra's retiming; by default at the
#: plan's pace one round, then the final uniform stretch: at 200 drones a second round saves 2 % of the flight
#: for one more solve of the whole swarm, 4–5 s).
REFINE = 3
PACE_ROUNDS = 1
#: Those steps stretch by their demand to these powers, one candidate each. At the plan's pace an overshoot that
#: meets the limits at once (measured at 100 drones: power 1 takes 3 rounds to meet them, 2 one round at 1.04×
#: the makespan); after toppra's retiming, which is far over the limits, the power-2 overshoot is lost to the final
#: stretch (20 drones: 17.3 s against 15.9 s; power 1.5 meets the limits at once at 16.5 s), so power 1 there.
PACE_POWERS = (2.0, 3.0)
REFINE_POWERS = (1.0,)
#: Re-solves of the final stage at whole-millisecond durations (bisection on the uniform stretch).
FINAL_ROUNDS = 4
FINAL_SPREAD = 0.03
#: `fastest`: rounds of toppra on the retimed solution's own path.
RETIME_ROUNDS = 3
_P = bezier.SIZE
_U = np.linspace(0, 1, 33)
_T = TypeVar("_T")


def smooth_trajectories(
    grid: StepGrid,
    schedule: Schedule,
    limits: Limits,
    scene: Scene | None,
    tube: float | None,
    fastest: bool,
    iterations: int,
    workers: int | None,
    timings: dict[str, float],
    report: Callable[[str, float], None],
    margin: float = 0.0,
) -> tuple[list[Trajectory], np.ndarray, dict[str, float]]:
    """Smoothed trajectories, the flight times of the grid's boundaries, and reference durations.

    Raises InfeasibleError before any QP when the schedule itself does not keep `margin` (m) from another drone
    or an obstacle, naming the pair (or drone), the time and the room there."""
    pb = schedule.problem
    radii = np.array([a.body.radii for a in pb.agents]).reshape(-1, 3)
    r_obs = np.array([a.obstacle_radius for a in pb.agents])
    names = [a.name for a in pb.agents]

    def setup(g: StepGrid) -> tuple[Smoother, Units, Units]:
        cons, relative, units, holds = grid_constraints(g, r_obs, radii, margin, scene, tube, timings)
        return Smoother(g, cons, relative, coarsest(g), names, timings, report), units, holds

    smoother, units, holds = setup(grid)
    _check_room(grid, units, holds, radii, r_obs, scene, margin, names)
    report("corridors", 1.0)
    frs = smoother.frames(_steps(grid.durations, up=True))  # the refined layout tells which drones may settle
    settled = _settle(grid, smoother) if max(fr.n_vars for fr in frs) > CHEAP_VARS else grid
    if settled is not grid:
        cuts = smoother.layout.cuts
        grid = settled
        smoother, _, _ = setup(grid)
        smoother.layout = Layout(cuts | smoother.layout.cuts, grid.active)
    with qp.Pool(workers) as pool:
        smoother.pool = pool

        def timed(relax: bool) -> tuple[list[Trajectory], np.ndarray, dict[str, float]]:
            base = _base(grid, smoother, limits, timings, report, relax)
            result = _timed(grid, smoother, base, limits, False, iterations, radii, margin, timings)
            if fastest:  # the fastest flight found, never slower than the default's (same schedule-timed solve)
                result = _fastest(grid, smoother, base, result, limits, scene, tube, iterations, radii, r_obs,
                                  margin, names, pool, timings, report)
            return result

        return relaxed(smoother, timed, timings, "relax_failed")


def relaxed(sm: Smoother, run: Callable[[bool], _T], timings: dict[str, float], key: str) -> _T:
    """`run(True)`, which relaxes `sm`'s layout (Smoother.relax), or if a solve there fails (timings[key] = 1),
    `run(False)` on the refined layout, where every QP has its seed."""
    try:
        return run(True)
    except RelaxFailed as exc:
        log.info("%s: timing again on the refined layout", exc)
        timings[key] = 1.0
        sm.unrelax()
        return run(False)


def grid_constraints(
    g: StepGrid, r_obs: np.ndarray, radii: np.ndarray, margin: float, scene: Scene | None, tube: float | None,
    timings: dict[str, float] | None = None,
) -> tuple[list[Constraint], Relative, Units, Units]:
    """The QP's rows on grid `g` (rest, continuity, corridors, obstacle halfspaces; the relative rows of its units)
    and its units and holds; `timings` accumulates the corridors' and the units' seconds."""
    t0 = time.perf_counter()
    corr = corridors(g, r_obs + margin, scene, tube)
    t1 = time.perf_counter()
    units, holds = relative_units(g, corr, radii, margin)
    if timings is not None:
        timings["corridors"] = timings.get("corridors", 0.0) + t1 - t0
        timings["units"] = timings.get("units", 0.0) + time.perf_counter() - t1
    seg = np.stack([g.seg0, g.seg1])
    cons: list[Constraint] = [Rest(), Continuity(), Corridor(corr, seg.min(axis=0), seg.max(axis=0)),
                              Halfspaces(corr)]
    return cons, Relative(units, g.p0), units, holds


def _settle(grid: StepGrid, sm: Smoother) -> StepGrid:
    """The grid with each drone's window run on SETTLE s into its hold at the goal (whole steps), where the flight
    has that time left and the extra piece keeps the drone's format (poly4d stays within its pieces)."""
    act = grid.active.copy()
    n_pieces = sm.layout.n_pieces
    for i in np.flatnonzero(act.any(axis=1)).tolist():
        end = int(np.flatnonzero(act[i])[-1]) + 1
        first = int(np.argmax(act[i]))
        if grid.times[end] + SETTLE > grid.times[-1] + 1e-9:
            continue
        if not sm.compressed(i) and int(n_pieces[i]) + 1 + (first > 0) > MAX_POLY4D_PIECES:
            continue
        act[i, end:] = grid.times[end:-1] < grid.times[end] + SETTLE - 1e-9
    if np.array_equal(act, grid.active):
        return grid
    return dataclasses.replace(grid, active=act)


def _fastest(
    grid: StepGrid, sm: Smoother, base: Base, default: tuple[list[Trajectory], np.ndarray, dict[str, float]],
    limits: Limits, scene: Scene | None, tube: float | None, iterations: int, radii: np.ndarray, r_obs: np.ndarray,
    margin: float, names: list[str], pool: qp.Pool, timings: dict[str, float], report: Callable[[str, float], None],
) -> tuple[list[Trajectory], np.ndarray, dict[str, float]]:
    """The shortest of: the default's flight; the time pipeline from toppra's optimum along the retimed solution's
    own path (a re-solve at shorter durations straightens corners, so its path's optimum is shorter: up to
    RETIME_ROUNDS re-solves while it shortens, on QPs up to fastest.MAX_VARS; beyond, from toppra's seed); and,
    when the best so far flies more than fastest.FINE_RATIO × its own optimum, the finer-grid candidate
    (compiler.fastest; on QPs up to MAX_VARS). The result reports toppra's optimum along its own flown paths."""
    from compiler import fastest, timewarp  # fastest builds on this module; toppra only where retiming is asked for

    found = [default]
    largest = max(fr.n_vars for fr in base.sol.frames)
    seed = None
    fast = base.fast()
    if largest <= fastest.MAX_VARS and fast is not None:
        # re-solve at toppra's optimum of the last solve's own path while that optimum shortens
        d = _floored(fast, base.floor)
        for r in range(RETIME_ROUNDS):
            sol = sm.solve(d, "retime" if r == 0 else f"retime{r + 1}")  # the first: the default's, if it retimed
            again = timewarp.optimal_durations(full_ctrl(grid, sol), d, limits)
            if again is None or (seed is not None and again.sum() >= (1 - SQUEEZE) * seed.sum()):
                break
            seed = again
            d = _floored(again, base.floor)
    try:  # the time pipeline from the last retiming (else from toppra's seed of the schedule-timed solve)
        found.append(_timed(grid, sm, base if seed is None else replace(base, _fast=(seed,)), limits, True, iterations,
                            radii, margin, timings))
    except InfeasibleError as exc:
        log.info("fastest: %s; flying the default timing", exc)
    best = min(found, key=lambda c: c[1][-1])
    optimum = fastest.flown_optimum(best[0], limits)
    far = optimum is None or best[1][-1] > fastest.FINE_RATIO * optimum
    if far and largest <= fastest.MAX_VARS:
        try:
            fine = fastest.fine_timed(grid, sm, base.sol, limits, scene, tube, radii, r_obs, margin, names, pool,
                                      timings, report)
        except InfeasibleError as exc:
            log.info("fastest, finer grid: %s", exc)
        else:
            if fine is not None and fine[1][-1] < best[1][-1]:
                found.append((*fine, base.extra))
                best = found[-1]
                optimum = fastest.flown_optimum(best[0], limits)
    log.debug("fastest candidates: %s s", ", ".join(f"{c[1][-1]:.3f}" for c in found))
    return best[0], best[1], {**best[2], "optimal_duration": optimum} if optimum is not None else best[2]


def _check_room(
    grid: StepGrid, units: Units, holds: Units, radii: np.ndarray, r_obs: np.ndarray, scene: Scene | None,
    margin: float, names: list[str],
) -> None:
    """Refuse a schedule whose own motion comes closer than the margin allows (pairs first, then obstacles)."""
    for u in (units, holds):
        bad = too_close(u, radii, margin)
        if len(bad):
            k = int(bad[np.argmin(u.t_closest[bad])])
            i, j = int(u.i[k]), int(u.j[k])
            c = pair_radii(radii, np.array([i]), np.array([j]), 0.0)[0]
            sch_r = _relative_at(grid, i, j, float(u.t_closest[k]))
            room = float(margin_metres(sch_r[None], c[None])[0])
            raise InfeasibleError(
                f"drones {names[i]} and {names[j]} come within {max(room, 0.0):.3f} m of each other's envelope at "
                f"t = {u.t_closest[k]:.3f} s; the margin asks {margin:.3f} m ({len(bad)} such moments) — plan with "
                f"`mapfly plan --margin {margin:g}` or compile with a smaller --margin",
                names[i], int(u.s0[k]),
            )
    if scene is None:
        return
    gap = segment_clearance(grid, scene) - r_obs[:, None]  # (n, m) m beyond the obstacle sphere
    short = gap < margin - 1e-3
    if np.any(short):
        i, s = (int(x[0]) for x in np.nonzero(short))
        raise InfeasibleError(
            f"its scheduled path keeps {rounded(gap[i, s], 3):.3f} m beyond its obstacle radius from a box "
            f"or wall at "
            f"t = {grid.times[s]:.3f}–{grid.times[s + 1]:.3f} s; the margin asks {margin:.3f} m — plan with "
            f"`mapfly plan --margin {margin:g}` or compile with a smaller --margin",
            names[i], s,
        )


def _relative_at(grid: StepGrid, i: int, j: int, t: float) -> np.ndarray:
    s = int(np.clip(np.searchsorted(grid.times, t, side="right") - 1, 0, grid.n_steps - 1))
    f = (t - grid.times[s]) / max(grid.times[s + 1] - grid.times[s], 1e-12)
    pos = grid.p0[:, s] + f * (grid.p1[:, s] - grid.p0[:, s])
    return pos[j] - pos[i]


@dataclass
class Solved:
    """One solve of every moving drone: control points per drone (K_i, 4, 8), their frames, the durations (and,
    once measured, its pieces' peaks: _piece_peaks)."""

    ctrl: dict[int, np.ndarray]
    frames: list[Frame]
    durations: np.ndarray
    cost: float
    peaks: tuple[Layout, dict[int, tuple[np.ndarray, np.ndarray]]] | None = None

    def piece_durations(self, i: int) -> np.ndarray:
        fr = self.frame_of(i)
        return fr.T[fr.piece_drone == i]

    def frame_of(self, i: int) -> Frame:
        for fr in self.frames:
            if i in fr.drones:
                return fr
        raise KeyError(i)


class RelaxFailed(Exception):
    """A QP of the relaxed layout (Smoother.relax) failed: the seed is no fallback there."""


class Smoother:
    """Solves the coupled QPs at given step durations, refining the layout wherever the seed breaks a row."""

    def __init__(self, grid: StepGrid, cons: list[Constraint], relative: Relative, layout: Layout,
                 names: list[str], timings: dict[str, float], report: Callable[[str, float], None]) -> None:
        self.grid, self.cons, self.relative, self.layout = grid, cons, relative, layout
        self.names, self.timings, self.report = names, timings, report
        self.pool: qp.Pool | None = None
        #: drones whose relative refinement is withheld (relax), and the refined layout to go back to
        self.unrefined = np.zeros(grid.active.shape[0], dtype=bool)
        self._refined: Layout | None = None
        self._cache: dict[bytes, tuple[Relative, np.ndarray, Solved]] = {}
        self.components = components(grid, relative.units)

    def compressed(self, i: int) -> bool:
        """Whether drone i's pieces (with a hold before its window) overflow poly4d (stored as int16 mm)."""
        first = int(np.argmax(self.grid.active[i]))
        return int(self.layout.n_pieces[i]) + (first > 0) > MAX_POLY4D_PIECES

    def relax(self) -> int:
        """Withhold the relative refinement from the drones it made compressed; how many. Their units' rows lose
        the seed as a feasible point, but the QP has kept them anyway in every case measured (hall_3d: both its
        compressed drones, 181 rows the seed breaks; 200 drones: 33). With one piece per action a drone often fits
        poly4d again (exact joints), and otherwise has fewer of the short pieces whose MIN_STEP_COMPRESSED floor
        slows the whole shared warp. A failed solve raises RelaxFailed (the caller times again after `unrelax`)."""
        drones = [i for i in range(self.grid.active.shape[0]) if self.grid.active[i].any() and self.compressed(i)]
        if not drones:
            return 0
        self._refined = self.layout
        cuts = self.layout.cuts.copy()
        cuts[drones] = coarsest(self.grid).cuts[drones]
        self.layout = Layout(cuts, self.layout.active)
        self.unrefined[drones] = True
        return len(drones)

    def unrelax(self) -> None:
        """Back to the refined layout, where every QP has its seed."""
        if self._refined is not None:
            self.layout, self._refined = self._refined, None
        self.unrefined[:] = False

    def frames(self, durations: np.ndarray) -> list[Frame]:
        """Frames of every component, the layout refined until the seed satisfies every relative row (but those
        of the drones `relax` left unrefined)."""
        t0 = time.perf_counter()
        units = self.relative.units
        kept = self.unrefined[units.i] | self.unrefined[units.j]
        for _ in range(self.grid.n_steps + 1):
            frs = [frame(self.grid, self.layout, c, durations) for c in self.components]
            bad = np.zeros(len(units), dtype=bool)
            for fr in frs:
                rows = self.relative.rows(fr)
                bad[rows.tag[rows.violated(fr.seed())]] = True
            bad &= ~kept
            if not bad.any():
                break
            self.layout = refine(self.layout, self.relative.units, bad)
            self.timings["refined_units"] = self.timings.get("refined_units", 0.0) + float(bad.sum())
        self.timings["layout"] = self.timings.get("layout", 0.0) + time.perf_counter() - t0
        return frs

    def solve(self, durations: np.ndarray, stage: str) -> Solved:
        return self.solve_many([durations], stage)[0]

    def solve_many(self, durations: list[np.ndarray], stage: str) -> list[Solved]:
        """Solve at several step durations in one batch (a pool of two processes solves two whole-swarm QPs at
        once: speculative candidates cost one solve's wall time). A solve whose inputs are unchanged (durations,
        relative rows, layout) is not repeated: the default and `fastest` share toppra's retiming and its rounds."""
        found: dict[int, Solved] = {}
        for k, d in enumerate(durations):
            hit = self._cache.get(d.tobytes())
            if hit is not None and hit[0] is self.relative and np.array_equal(hit[1], self.layout.cuts):
                found[k] = hit[2]
        todo = [k for k in range(len(durations)) if k not in found]
        self.timings["reused_solves"] = self.timings.get("reused_solves", 0.0) + len(found)
        if todo:
            for k, sol in zip(todo, self._solve_batch([durations[k] for k in todo], stage), strict=True):
                found[k] = sol
                self._cache[durations[k].tobytes()] = (self.relative, self.layout.cuts, sol)
        return [found[k] for k in range(len(durations))]

    def assemble(self, fr: Frame) -> tuple[Assembled, np.ndarray]:
        """The frame's QP with every constraint's rows, and its seed (compiler.fastest adds a cost term)."""
        return assemble(fr, [*self.cons, self.relative])

    def _solve_batch(self, durations: list[np.ndarray], stage: str) -> list[Solved]:
        t0 = time.perf_counter()
        while True:  # one layout for every candidate: refining for one may cut pieces another was framed with
            layout = self.layout
            frs_all = [self.frames(d) for d in durations]
            if np.array_equal(self.layout.cuts, layout.cuts):
                break
        problems = [[self.assemble(fr) for fr in frs] for frs in frs_all]
        self.timings[f"{stage}_build"] = self.timings.get(f"{stage}_build", 0.0) + time.perf_counter() - t0
        t0 = time.perf_counter()
        assert self.pool is not None
        sols = iter(self.pool.solve_many([p.qp for probs in problems for p, _ in probs]))
        self.timings[f"{stage}_solve"] = self.timings.get(f"{stage}_solve", 0.0) + time.perf_counter() - t0
        self.report(stage, 1.0)
        out = []
        for d, frs, probs in zip(durations, frs_all, problems, strict=True):
            ctrl: dict[int, np.ndarray] = {}
            cost = 0.0
            for fr, (prob, x_seed) in zip(frs, probs, strict=True):
                sol = next(sols)
                x = sol.x
                if x is None or np.any(prob.violated(x, 1e-6)):
                    if self.unrefined[fr.drones].any():
                        raise RelaxFailed(f"the relaxed layout's QP {sol.status} at stage {stage}")
                    # Numerically failed (the QP is feasible by construction): fly the feasible seed, and say so.
                    who = ", ".join(self.names[i] for i in fr.drones[:5])
                    log.warning("smoothing QP %s for drones %s…: flying their seed (rest-to-rest pieces)", sol.status,
                                who)
                    self.timings["seed_fallbacks"] = self.timings.get("seed_fallbacks", 0.0) + 1
                    x = x_seed
                cost += float(0.5 * x @ (prob.qp.P @ x) + prob.qp.q @ x)
                ctrl.update(to_ctrl(fr, x))
            out.append(Solved(ctrl, frs, d, cost))
        return out


@dataclass(frozen=True, eq=False)
class Assembled:
    """A frame's QP and the stacked rows it came from (for checking a solution against them)."""

    qp: qp.QP
    rows: Rows

    def violated(self, x: np.ndarray, tol: float) -> np.ndarray:
        return self.rows.violated(x, tol)


def assemble(fr: Frame, cons: list[Constraint]) -> tuple[Assembled, np.ndarray]:
    """The frame's canonical QP (cost per piece, every constraint's rows stacked) and its seed."""
    k, n = fr.n_pieces, fr.n_vars
    var = np.arange(n).reshape(k, _P, 3)
    t_med = float(np.median(fr.T))
    t_cost = np.maximum(fr.T, COST_MIN_FRACTION * t_med)[:, None, None]
    # snap weighed at the frame's own time scale: a uniform stretch scales every term alike, so it leaves the
    # minimiser unchanged and the peaks scale exactly (|v| by 1/α, |a| by 1/α²) — the final stretch is predictable
    snap = SNAP_WEIGHT * (t_med / SNAP_REF_PIECE) ** 4
    h = (ACCEL_WEIGHT / t_cost**3) * bezier.cost_hessian(2) + (snap / t_cost**7) * bezier.cost_hessian(4)
    h = COST_SCALE * h / t_med  # ∫‖a‖² dt over a median piece: ≈ 1 at 1 m/s², then scaled for the solver
    rows = np.broadcast_to(var[:, :, None, :], (k, _P, _P, 3))
    cols = np.broadcast_to(var[:, None, :, :], (k, _P, _P, 3))
    vals = np.broadcast_to(h[..., None], (k, _P, _P, 3))
    diag = np.arange(n)
    P = sp.csc_matrix(
        (np.concatenate([vals.reshape(-1), np.full(n, REG)]),
         (np.concatenate([rows.reshape(-1), diag]), np.concatenate([cols.reshape(-1), diag]))),
        shape=(n, n),
    )
    seed = fr.seed()
    q = -REG * seed
    blocks = [c.rows(fr) for c in cons]
    offs = np.cumsum([0] + [b.n_rows for b in blocks])
    stacked = Rows(
        np.concatenate([b.row + o for b, o in zip(blocks, offs[:-1], strict=True)]),
        np.concatenate([b.col for b in blocks]),
        np.concatenate([b.val for b in blocks]),
        np.concatenate([b.lo for b in blocks]),
        np.concatenate([b.hi for b in blocks]),
        np.concatenate([b.tag for b in blocks]),
    )
    A = sp.csc_matrix((stacked.val, (stacked.row, stacked.col)), shape=(int(offs[-1]), n))
    return Assembled(qp.QP(P, q, A, stacked.lo, stacked.hi), stacked), seed


def components(grid: StepGrid, units: Units) -> list[np.ndarray]:
    """Moving drones grouped by coupling: two drones share a QP when a unit has pieces of both."""
    n = grid.active.shape[0]
    parent = np.arange(n)

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = int(parent[a])
        return a

    both = grid.active[units.i, units.s0] & grid.active[units.j, units.s0]
    for a, b in zip(units.i[both].tolist(), units.j[both].tolist(), strict=True):
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    movers = np.flatnonzero(grid.active.any(axis=1))
    roots = np.array([find(int(i)) for i in movers], dtype=np.int64)
    return [movers[roots == r] for r in np.unique(roots)]


@dataclass(eq=False)
class Base:
    """The schedule-timed solve both timings start from (solved once, shared by the default and `fastest`): its
    step durations, solution, the compressed drones' duration floor per step, and `fast()`: toppra's joint
    time-optimal step durations of its motion (None if toppra failed), computed once when first asked for."""

    grid: StepGrid
    limits: Limits
    durations: np.ndarray
    sol: Solved
    floor: np.ndarray
    extra: dict[str, float]
    timings: dict[str, float]
    report: Callable[[str, float], None]
    _fast: tuple[np.ndarray | None] | None = None

    def fast(self) -> np.ndarray | None:
        if self._fast is None:
            from compiler import timewarp  # toppra (and what it imports) only where retiming is asked for

            t0 = time.perf_counter()
            fast = timewarp.toppra_durations(full_ctrl(self.grid, self.sol), self.durations, self.limits)
            self.timings["toppra"] = time.perf_counter() - t0
            self.report("toppra", 1.0)
            if fast is not None:
                self.extra["optimal_duration"] = float(fast.sum())
            self._fast = (fast,)
        return self._fast[0]


def _base(grid: StepGrid, sm: Smoother, limits: Limits, timings: dict[str, float],
          report: Callable[[str, float], None], relax: bool) -> Base:
    """Solve at the schedule's own step durations (whole ms, the compressed drones' floor applied; with `relax`
    on Smoother.relax's layout); retime it at once only when its QP is cheap (reported beside the flight), else
    when a timing stage asks for it."""
    sched_d = _steps(grid.durations, up=True)
    sm.frames(sched_d)  # refine the layout first: whether a drone is compressed depends on it
    if relax:
        timings["relaxed_drones"] = float(sm.relax())
    sched_d = _floored(sched_d, _short_piece_floor(sm, sched_d))
    sol = sm.solve(sched_d, "schedule")
    extra = {"uniform_duration": float(_uniform_alpha(sm, sol, limits) * sched_d.sum())}
    base = Base(grid, limits, sched_d, sol, np.maximum(_short_piece_floor(sm, sched_d), 1e-3), extra, timings,
                report)
    if max(fr.n_vars for fr in sol.frames) <= CHEAP_VARS:
        base.fast()
    return base


def _timed(
    grid: StepGrid, sm: Smoother, base: Base, limits: Limits, fastest: bool, iterations: int, radii: np.ndarray,
    margin: float, timings: dict[str, float],
) -> tuple[list[Trajectory], np.ndarray, dict[str, float]]:
    """The time pipeline (module docstring) from the schedule-timed solve: pace, retime, (iterations), refine,
    final."""
    sched_d, sol, floor = base.durations, base.sol, base.floor
    candidates = [(sol, sched_d)]
    retime = True
    pace = sched_d.sum()
    if not fastest and iterations == 0:
        if _uniform_alpha(sm, sol, limits, margin=1.0) <= 1.0:
            # the plan's pace already meets the limits: fly the schedule's own timing
            flight = np.concatenate([[0.0], np.cumsum(sched_d)])
            timings["cost"] = sol.cost
            return _trajectories(grid, sm, sol, flight), flight, base.extra
        # stretch just the steps over the limits; toppra's retiming only if that stays far from the plan's pace
        candidates += _refine(grid, sm, limits, sol, sched_d, floor, "pace", PACE_ROUNDS, PACE_POWERS)
        near = NEAR_PACE if max(fr.n_vars for fr in sol.frames) <= CHEAP_VARS else FAR_PACE
        retime = min(_predicted(sm, c, limits) for c in candidates) > near * pace
    fast = base.fast() if retime else None
    if fast is not None:
        durations = _floored(fast, floor)
        sol = sm.solve(durations, "retime")
        for it in range(iterations):
            t0 = time.perf_counter()
            sm.relative = Relative(reseparate(sm, sol, radii, margin), grid.p0)
            timings[f"reseparate{it + 1}"] = time.perf_counter() - t0
            sol = sm.solve(durations, f"iteration{it + 1}")
        candidates.append((sol, durations))
        candidates += _refine(grid, sm, limits, sol, durations, floor, "refine", REFINE, REFINE_POWERS)
    for c in candidates:
        log.debug("candidate: %.3f s at peaks %.3f of the limits", c[1].sum(), _uniform_alpha(sm, c[0], limits, 1.0))
    best = min(candidates, key=lambda c: _predicted(sm, c, limits))
    sol, durations = best
    known = sol if _uniform_alpha(sm, sol, limits, margin=1.0) <= 1.0 else None
    # by default the plan's pace: no shorter than its makespan (steps may differ: one warp shared by all drones)
    lo_alpha = max(float(np.max(floor / durations)), 0.0 if fastest else float(pace / durations.sum()))
    big = max(fr.n_vars for fr in sol.frames) > CHEAP_VARS
    sol, durations = _final(sm, limits, durations, max(_uniform_alpha(sm, sol, limits), lo_alpha), lo_alpha, known, big)
    timings["cost"] = sol.cost
    flight = np.concatenate([[0.0], np.cumsum(durations)])
    return _trajectories(grid, sm, sol, flight), flight, base.extra


def _predicted(sm: Smoother, candidate: tuple[Solved, np.ndarray], limits: Limits) -> float:
    """The flight a candidate would give stretched uniformly to the limits (its geometry held)."""
    return _uniform_alpha(sm, candidate[0], limits) * float(candidate[1].sum())


def _refine(
    grid: StepGrid, sm: Smoother, limits: Limits, sol: Solved, durations: np.ndarray, floor: np.ndarray, stage: str,
    rounds: int, powers: tuple[float, ...],
) -> list[tuple[Solved, np.ndarray]]:
    """Up to `rounds` rounds, each stretching only the steps whose pieces exceed the limits, by their own ratio to
    each of `powers` (solved together: the re-solve moves some of the peak into the neighbouring
    steps, and the overshoot lands under the limits); a round goes on from its best predicted candidate, and the
    rounds stop once that meets the limits (more rounds only lengthen)."""
    out = []
    for r in range(rounds):
        if _uniform_alpha(sm, sol, limits, margin=1.0) <= 1.0:
            break
        demand = np.maximum(_step_demand(grid, sm, sol, limits) * FIT_MARGIN, 1.0)
        tries = [_floored(durations * demand**k, floor) for k in powers]
        found = list(zip(sm.solve_many(tries, f"{stage}{r + 1}"), tries, strict=True))
        out += found
        sol, durations = min(found, key=lambda c: _predicted(sm, c, limits))
    return out


def _final(
    sm: Smoother, limits: Limits, base: np.ndarray, alpha: float, lo_alpha: float, known: Solved | None,
    spread: bool,
) -> tuple[Solved, np.ndarray]:
    """Re-solve at exactly the durations flown (whole ms: C³ in flight time): the uniform stretch α ≥ lo_alpha of
    `base`, corrected by the re-solved peaks (they move with α) until the smallest α tried that meets the limits.
    `known`: the solution at `base` itself when it meets the limits (α = 1; flown unless α is SQUEEZE shorter, and
    only if α = 1 is allowed: lo_alpha ≤ 1, else it would fly short of the pace or the compressed floor).
    With `spread` (a large QP: each solve counts) each round also tries α·(1 − FINAL_SPREAD) in the same batch (the
    re-solved peaks often fall faster than 1/α), and the rounds stop once less than SQUEEZE is left to gain."""
    good: tuple[float, Solved, np.ndarray, float] | None = None
    if known is not None and lo_alpha <= 1.0:
        good = (1.0, known, base, _uniform_alpha(sm, known, limits, margin=1.0))
    bad, bad_ratio = 0.0, np.inf
    for r in range(FINAL_ROUNDS):
        if good is not None and (alpha >= good[0] * (1 - SQUEEZE if r == 0 or spread else 0.99) or alpha <= bad):
            break
        alphas = [alpha, alpha * (1 - FINAL_SPREAD)] if spread else [alpha]
        tries = []
        for a in alphas:
            # boundaries to the nearest ms: each step rounded up added 40 ms to aviary_3d_8_margin's 4.83 s
            # `--fastest` flight of 473 steps
            durations = _steps(base * a)
            tries.append(_floored(durations, _short_piece_floor(sm, durations)))
        sols = sm.solve_many(tries, "final" if r == 0 else f"final{r + 1}")
        for a, durations, sol in zip(alphas, tries, sols, strict=True):
            ratio = _uniform_alpha(sm, sol, limits, margin=1.0)
            log.debug("final round %d: %.3f s, peaks at %.4f of the limits", r + 1, durations.sum(), ratio)
            if ratio <= 1.0:
                if good is None or a < good[0]:
                    good = (a, sol, durations, ratio)
            elif a > bad:
                bad, bad_ratio = a, ratio
        if good is None:
            alpha = bad * bad_ratio * FIT_MARGIN
        else:
            alpha = max(lo_alpha, good[0] * good[3] * FIT_MARGIN, (good[0] + bad) / 2)
    if good is None:
        raise InfeasibleError(f"the smoothed plan stays {bad_ratio:.3f}× over the limits after {FINAL_ROUNDS} "
                              "stretches")
    return good[1], good[2]


def _uniform_alpha(sm: Smoother, sol: Solved, limits: Limits, margin: float = FIT_MARGIN) -> float:
    """The uniform stretch (≥ 1 only if needed, < 1 allowed) that brings the peaks to the limits."""
    v, a = _peaks(sm, sol)
    return max(v / limits.vmax, np.sqrt(a / limits.amax)) * margin


def _short_piece_floor(sm: Smoother, durations: np.ndarray) -> np.ndarray:
    """Per step the shortest duration at which every piece of a compressed drone still lasts MIN_STEP_COMPRESSED
    (its steps scaled alike): below `durations` where its pieces are longer, above where they are shorter."""
    floor = np.zeros_like(durations)
    piece_of = sm.layout.piece_of()
    for i in range(sm.grid.active.shape[0]):
        if not sm.grid.active[i].any() or not sm.compressed(i):
            continue
        steps = np.flatnonzero(piece_of[i] >= 0)
        k = piece_of[i, steps]
        pd = np.bincount(k, weights=durations[steps])
        scale = (MIN_STEP_COMPRESSED / pd)[k]
        floor[steps] = np.maximum(floor[steps], durations[steps] * scale)
    return floor


def _steps(durations: np.ndarray, up: bool = False) -> np.ndarray:
    """Step durations whose boundaries are whole milliseconds (each step ≥ 1 ms; `up`: none gets shorter)."""
    return np.diff(quantise_ms(np.concatenate([[0.0], np.cumsum(durations)]), up=up))


def _floored(durations: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """Whole-millisecond step durations, none shorter than `durations` or the compressed drones' `floor` (rounded
    up: to the nearest ms a step could fall short of its floor, and the final stage would then refuse it)."""
    return _steps(np.maximum(durations, floor), up=True)


def _piece_peaks(sm: Smoother, sol: Solved) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per drone its pieces' largest sampled |v| and |a| (K,) each (33 samples per piece).

    Compressed drones are sampled as stored: control points rounded to whole mm, which shows in |a| on short
    pieces (the rounding does not scale with a stretch, so a fit on it holds for the stored bytes), and their
    peaks count 1 / COMPRESSED_HEADROOM higher: they are fitted with headroom, the poly4d drones to the limits.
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
        scale = 1.0 / COMPRESSED_HEADROOM if sm.compressed(i) else 1.0
        out[i] = scale * np.linalg.norm(v, axis=2).max(axis=1), scale * np.linalg.norm(a, axis=2).max(axis=1)
    sol.peaks = (sm.layout, out)
    return out


def _peaks(sm: Smoother, sol: Solved) -> tuple[float, float]:
    peaks = _piece_peaks(sm, sol).values()
    return max((float(v.max()) for v, _ in peaks), default=0.0), max((float(a.max()) for _, a in peaks), default=0.0)


def _step_demand(grid: StepGrid, sm: Smoother, sol: Solved, limits: Limits) -> np.ndarray:
    """Per grid step the stretch its slowest piece needs to meet the limits: max(v / vmax, √(a / amax))."""
    out = np.zeros(grid.n_steps)
    for i, (v, a) in _piece_peaks(sm, sol).items():
        fr = sol.frame_of(i)
        steps = np.flatnonzero(fr.step_piece[i] >= 0)
        local = fr.step_piece[i, steps] - np.flatnonzero(fr.piece_drone == i)[0]
        need = np.maximum(v / limits.vmax, np.sqrt(a / limits.amax))[local]
        out[steps] = np.maximum(out[steps], need)
    return out


def full_ctrl(grid: StepGrid, sol: Solved) -> np.ndarray:
    """Control points (n, m, 3, 8) of every drone in every step: sub-curves of its pieces, holds elsewhere."""
    out = np.repeat(grid.p0[..., None], _P, axis=3)
    for fr in sol.frames:
        di, steps = np.nonzero(fr.step_piece >= 0)
        piece = fr.step_piece[di, steps]
        f0, f1 = fr.fractions(piece, steps, steps + 1)
        split = bezier.split_matrices(f0, f1)
        pts = np.concatenate([sol.ctrl[i][:, :3] for i in fr.drones.tolist()])  # frame piece order
        out[di, steps] = np.einsum("sjl,sal->saj", split, pts[piece])
    return out


def reseparate(sm: Smoother, sol: Solved, radii: np.ndarray, margin: float) -> Units:
    """Units with normals re-fitted to the smoothed relative curves where that keeps the solution feasible.

    Per unit the new normal points along the centroid of its relative control points (scaled); it replaces the old
    one only if every relative control point of the current solution keeps the unit's bound on its side, so the
    current solution stays feasible and the re-solved cost cannot rise."""
    u = sm.relative.units
    c = pair_radii(radii, u.i, u.j, margin)
    total = np.zeros((len(u), 3))
    count = np.zeros(len(u))
    lowest = np.full(len(u), np.inf)
    tags_all, pts_all = [], []
    for fr in sol.frames:
        x = np.concatenate([np.transpose(sol.ctrl[i][:, :3], (0, 2, 1)).reshape(-1) for i in fr.drones.tolist()])
        tags, pts = sm.relative.points(fr, x)
        tags_all.append(tags)
        pts_all.append(pts)
    tags = np.concatenate(tags_all)
    pts = np.concatenate(pts_all) / c[tags][:, None, :]  # scaled
    np.add.at(total, tags, pts.sum(axis=1))
    np.add.at(count, tags, _P)
    nrm = total / np.maximum(np.linalg.norm(total, axis=1), 1e-12)[:, None]
    proj = np.einsum("qla,qa->ql", pts, nrm[tags]).min(axis=1)
    np.minimum.at(lowest, tags, proj)
    ok = (count > 0) & (lowest >= u.rhs + 1e-6)
    return u.refit(nrm / c, ok)


_BASIS1 = bezier.derivative_weights(_U, 1)
_BASIS2 = bezier.derivative_weights(_U, 2)


def _trajectories(grid: StepGrid, sm: Smoother, sol: Solved, flight: np.ndarray) -> list[Trajectory]:
    """Per drone: a hold before its window, its pieces, nothing after (the firmware holds the last point)."""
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
