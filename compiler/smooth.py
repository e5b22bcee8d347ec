"""Smoothing: the schedule's step grid → timed, smoothed trajectories (the QPs: compiler.smoother; their timing:
compiler.timing, and for `fastest` compiler.fastest).

The schedule is refused before any QP when its own motion does not keep the margin. With a whole-swarm QP a drone
that arrives early settles into its goal: its window runs on settle s into the hold. The timing runs on the
relaxed layout (Smoother.relaxed), and again on the refined one should a relaxed solve fail.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from compiler import knobs, qp, timing
from compiler.corridor import segment_clearance
from compiler.diagnostics import Recorder
from compiler.errors import InfeasibleError
from compiler.flight import Swarm, Timed
from compiler.grid import StepGrid
from compiler.layout import Layout, coarsest
from compiler.options import CompileOptions
from compiler.relative import Units, margin_metres, pair_radii, too_close
from compiler.smoother import Smoother, Solver, grid_problem, relaxed
from core.model import Limits
from core.rounding import rounded
from core.trajectory import MAX_POLY4D_PIECES


def smooth_trajectories(
    grid: StepGrid, swarm: Swarm, limits: Limits, options: CompileOptions, rec: Recorder
) -> Timed:
    """Smoothed trajectories and the flight times of the grid's boundaries, with reference durations
    (`options.fastest`, `iterations` and `workers` are used here).

    Raises InfeasibleError before any QP when the schedule itself does not keep the margin (m) from another drone
    or an obstacle, naming the pair (or drone), the time and the room there."""

    problem, units, holds = grid_problem(grid, swarm, rec)
    _check_room(grid, units, holds, swarm)
    rec.report("corridors", 1.0)
    with qp.Pool(options.workers) as pool:
        solver = Solver(pool, rec)
        smoother = Smoother(problem, coarsest(grid), solver, swarm.names)
        frs = smoother.frames(timing.schedule_steps(grid))  # the refined layout: which drones may settle
        settled = _settle(grid, smoother) if max(fr.n_vars for fr in frs) > knobs.KNOBS.cheap_vars else grid
        if settled is not grid:
            problem, _, _ = grid_problem(settled, swarm, rec)
            layout = Layout(smoother.layout.cuts | coarsest(settled).cuts, settled.active)
            smoother = Smoother(problem, layout, solver, swarm.names)

        def timed(sm: Smoother) -> Timed:
            start = timing.base(sm, limits)
            result = timing.timed(sm, start, False, options.iterations, swarm)
            if options.fastest:  # the fastest flight found, never slower than the default's (same schedule solve)
                from compiler import fastest  # toppra (and what it imports) only where retiming is asked for

                result = fastest.fastest(sm, start, result, options.iterations, swarm)
            optimal = start.optimal_duration if result.optimal_duration is None else result.optimal_duration
            return dataclasses.replace(result, uniform_duration=start.uniform_duration, optimal_duration=optimal)

        out = relaxed(smoother, timing.schedule_steps(smoother.grid), timed)
        rec.diagnostics.relaxed_drones, rec.diagnostics.relax_failed = out.drones, out.failed
        return out.value


def _settle(grid: StepGrid, sm: Smoother) -> StepGrid:
    """The grid with each drone's window run on settle s into its hold at the goal (whole steps), where the flight
    has that time left and the extra piece keeps the drone's format (poly4d stays within its pieces)."""
    act = grid.active.copy()
    n_pieces = sm.layout.n_pieces
    for i in np.flatnonzero(act.any(axis=1)).tolist():
        end = int(np.flatnonzero(act[i])[-1]) + 1
        first = int(np.argmax(act[i]))
        if grid.times[end] + knobs.KNOBS.settle > grid.times[-1] + 1e-9:
            continue
        if not sm.compressed(i) and int(n_pieces[i]) + 1 + (first > 0) > MAX_POLY4D_PIECES:
            continue
        act[i, end:] = grid.times[end:-1] < grid.times[end] + knobs.KNOBS.settle - 1e-9
    if np.array_equal(act, grid.active):
        return grid
    return dataclasses.replace(grid, active=act)


def _check_room(grid: StepGrid, units: Units, holds: Units, swarm: Swarm) -> None:
    """Refuse a schedule whose own motion comes closer than the margin allows (pairs first, then obstacles)."""
    radii, r_obs, scene, margin, names = swarm.radii, swarm.r_obs, swarm.scene, swarm.margin, swarm.names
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
