"""The time stages share their solves: --fastest starts from the default's schedule-timed solve and toppra, an
unchanged solve is never repeated, a batch of candidates solves as each would alone, and a candidate that already
meets the limits flies without another solve."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from _compiler_cases import crossing, grid_roadmap

from compiler import compile_schedule, knobs, qp, smooth, smoother, timing
from compiler.constraints import Continuity, Corridor, Halfspaces, Relative, Rest
from compiler.corridor import corridors
from compiler.diagnostics import Recorder
from compiler.grid import step_grid
from compiler.layout import coarsest
from compiler.relative import relative_units
from core.model import CRAZYFLIE_BODY, Action, Agent, Box, Limits, Problem, Roadmap, Scene, Schedule


def _smoother(
    stages: list[str] | None = None, pool: qp.Pool | None = None
) -> tuple[smoother.Smoother, np.ndarray, Limits]:
    sch = crossing()
    pb = sch.problem
    grid = step_grid(sch)
    radii = np.array([a.body.radii for a in pb.agents])
    corr = corridors(grid, np.array([a.obstacle_radius for a in pb.agents]), pb.scene, None)
    units, _ = relative_units(grid, corr, radii, 0.0)
    seg = np.stack([grid.seg0, grid.seg1])
    cons = [Rest(), Continuity(), Corridor(corr, seg.min(axis=0), seg.max(axis=0)), Halfspaces(corr)]
    report = (lambda s, f: stages.append(s)) if stages is not None else (lambda s, f: None)
    problem = smoother.Smoothing(grid, tuple(cons), Relative(units, grid.p0))
    solver = smoother.Solver(pool or qp.Pool(1), Recorder(report=report))
    sm = smoother.Smoother(problem, coarsest(grid), solver, ["1", "2"])
    return sm, timing.steps(grid.durations, up=True), pb.limits or Limits()


def _compile(**kw: object) -> tuple[object, list[str]]:
    stages: list[str] = []
    return compile_schedule(crossing(), progress=lambda s, f: stages.append(s), **kw), stages


def test_fastest_starts_from_the_defaults_solves() -> None:
    default, first = _compile()
    assert "retime" in first  # the crossing is far from its pace: the default retimes too
    fast, stages = _compile(fastest=True)
    assert stages.count("schedule") == 1 and stages.count("toppra") == 1  # the schedule-timed solve, once
    assert stages.count("retime") == 1 and fast.diagnostics.reused_solves >= 2  # toppra's rounds, once
    assert fast.verification.ok and fast.duration <= default.duration + 1e-9


def test_a_batch_solves_as_each_alone_and_an_unchanged_solve_is_reused() -> None:
    with qp.Pool(2) as pool:
        sm, d, _ = _smoother(pool=pool)
        alone, _, _ = _smoother()
        both = sm.solve_many([d, d * 1.25], "a")
        for sol, dd in zip(both, [d, d * 1.25], strict=True):
            ref = alone.solve(dd, "b")
            assert abs(sol.cost - ref.cost) <= 1e-9 * abs(ref.cost)
            for i in ref.ctrl:
                assert np.allclose(sol.ctrl[i], ref.ctrl[i], atol=1e-9)
        assert sm.solve(d, "c") is both[0] and sm.rec.diagnostics.reused_solves == 1
        units = sm.relative.units
        sm.use(replace(sm.problem, relative=Relative(units, sm.relative.hold)))  # the same rows, by value: reused
        assert sm.solve(d, "d") is both[0] and sm.rec.diagnostics.reused_solves == 2
        sm.use(replace(sm.problem, relative=Relative(replace(units, rhs=units.rhs - 1e-3), sm.relative.hold)))
        assert sm.solve(d, "e") is not both[0]  # other rows: solved again


def test_a_candidate_meeting_the_limits_flies_without_another_solve() -> None:
    stages: list[str] = []
    sm, d, limits = _smoother(stages)
    base = d * 4.0
    known = sm.solve(base, "known")
    assert timing.uniform_alpha(sm, known, limits, margin=1.0) < 0.5  # slow enough to meet the limits
    del stages[:]
    flown = timing.final(sm, timing.Candidate(known, base), limits, 0.99, 0.0, False)  # 1 %: not worth a solve
    assert flown.sol is known and flown.durations is base and stages == []
    for spread in (False, True):  # far to gain: solved (two stretches per round with spread) and shorter
        flown = timing.final(sm, timing.Candidate(known, base), limits, 0.5, 0.0, spread)
        assert "final" in stages and flown.durations.sum() < 0.6 * base.sum()
        assert timing.uniform_alpha(sm, flown.sol, limits, margin=1.0) <= 1.0


def test_without_iterative_refinement_the_rows_still_hold(monkeypatch) -> None:
    """The whole-swarm QPs (above qp.HUGE free variables) skip Clarabel's iterative refinement: the solution must
    still satisfy every row and reach the same cost (measured on 100 and 200 drones; here forced on a small one)."""
    sm, d, _ = _smoother()
    fr = sm.frames(d)[0]
    prob, _ = sm.problem.assemble(fr)
    ref = qp.solve(prob.qp)
    monkeypatch.setattr(qp, "HUGE", 0)
    fast = qp.solve(prob.qp)
    assert ref.x is not None and fast.x is not None
    assert not np.any(prob.violated(fast.x, 1e-6))
    cost = [float(0.5 * x @ (prob.qp.P @ x) + prob.qp.q @ x) for x in (ref.x, fast.x)]
    assert abs(cost[1] - cost[0]) <= 1e-3 * abs(cost[0])


def test_toppra_runs_only_where_a_stage_needs_it_once_the_qp_is_big(monkeypatch) -> None:
    """Cheap QPs report toppra's optimum beside every flight; above Knobs.cheap_vars (whole-swarm QPs) a default flight
    at the plan's pace skips toppra (at 200 drones 1 s, and 2 s of imports), while `fastest` still retimes."""
    fast_limits = Limits(vmax=20.0, amax=100.0)  # the crossing's own pace meets these
    cheap, stages = _compile(limits=fast_limits)
    assert "toppra" in stages and cheap.optimal_duration is not None
    monkeypatch.setattr(knobs, "KNOBS", replace(knobs.KNOBS, cheap_vars=0))
    at_pace, stages = _compile(limits=fast_limits)
    assert "toppra" not in stages and at_pace.optimal_duration is None
    assert at_pace.duration == cheap.duration and at_pace.verification.ok
    fast, stages = _compile(fastest=True)
    assert stages.count("toppra") == 1 and fast.optimal_duration is not None


def test_a_drone_settles_into_its_goal_where_the_flight_and_its_format_allow(monkeypatch) -> None:
    """The window of a drone that arrives early runs on Knobs.settle s into its hold at the goal (whole steps); not with
    less than that left of the flight, nor where the extra piece would push a poly4d drone into compressed."""
    sm, _, _ = _smoother()
    grid = sm.grid
    settled = smooth._settle(grid, sm)
    ends = [int(np.flatnonzero(a)[-1]) + 1 for a in (grid.active[0], settled.active[0])]
    assert grid.times[ends[0]] < grid.times[-1] - knobs.KNOBS.settle  # drone 1 arrives early
    assert grid.times[ends[1]] >= grid.times[ends[0]] + knobs.KNOBS.settle - 1e-9
    assert np.array_equal(settled.active[0, : ends[0]], grid.active[0, : ends[0]])
    assert np.array_equal(settled.active[1], grid.active[1])  # drone 2 arrives at the end
    too_long = grid.times[-1] - grid.times[ends[0]] + 1e-3  # not that much time left
    monkeypatch.setattr(knobs, "KNOBS", replace(knobs.KNOBS, settle=too_long))
    assert smooth._settle(grid, sm) is grid
    monkeypatch.undo()
    monkeypatch.setattr(smooth, "MAX_POLY4D_PIECES", int(sm.layout.n_pieces[0]))  # one more would not fit
    assert smooth._settle(grid, sm) is grid
    monkeypatch.setattr(smooth, "MAX_POLY4D_PIECES", 1)  # already compressed: a piece of settle s costs nothing
    monkeypatch.setattr(smoother, "MAX_POLY4D_PIECES", 1)
    assert np.array_equal(smooth._settle(grid, sm).active, settled.active)
    monkeypatch.undo()
    # settling is for whole-swarm QPs: here forced on a small one
    monkeypatch.setattr(knobs, "KNOBS", replace(knobs.KNOBS, cheap_vars=0))
    r, _ = _compile()
    assert r.verification.ok and [d.n_pieces for d in r.drones] == [3, 3]  # drone 1 settles in one more piece



def _settling_pair() -> Schedule:
    """Drone 1 arrives at (1, 0) at t = 1 s next to drone 2, which holds 0.5 m away from t = 0.5 s; drone 3 flies on
    far away until t = 3 s, so both may settle."""
    pos = [[0, 0, 1], [1, 0, 1], [1, 1, 1], [1, 0.5, 1], [3, 3, 1], [3, 0, 1]]
    rm = Roadmap(np.array(pos, dtype=float), np.array([[0, 1], [2, 3], [4, 5]]))
    agents = tuple(Agent(str(k + 1), 2 * k, 2 * k + 1, 1.0, CRAZYFLIE_BODY, 0.15) for k in range(3))
    pb = Problem(rm, agents, Scene(Box([-0.5, -0.5, 0.0], [3.5, 3.5, 2.0])))
    return Schedule(pb, ((Action(0, 1, 0.0, 1.0),), (Action(2, 3, 0.0, 0.5),), (Action(4, 5, 0.0, 3.0),)))


def test_settled_drones_keep_every_relative_row_of_the_grid_they_fly(monkeypatch) -> None:
    """After settling, the smoother's relative rows are the units of the settled grid: a pair in which one drone
    settles is constrained there (before, a pair of holds), not left with the units of the unsettled grid."""
    seen: list[smoother.Smoother] = []
    base = timing.base
    monkeypatch.setattr(timing, "base", lambda sm, *a: seen.append(sm) or base(sm, *a))
    monkeypatch.setattr(knobs, "KNOBS", replace(knobs.KNOBS, cheap_vars=0))
    sch = _settling_pair()
    r = compile_schedule(sch)
    assert r.verification.ok
    sm = seen[0]
    pb = sch.problem
    corr = corridors(sm.grid, np.array([a.obstacle_radius for a in pb.agents]), pb.scene, None)
    units, _ = relative_units(sm.grid, corr, np.array([a.body.radii for a in pb.agents]), 0.0)
    held = step_grid(sch).active
    settling = [k for k in range(len(units)) if units.i[k] == 0 and units.j[k] == 1
                and np.any(sm.grid.active[0, units.s0[k]:units.s1[k]] & ~held[0, units.s0[k]:units.s1[k]])]
    assert settling and not np.any(held[:2, units.s0[settling[0]]])  # both held still there before settling
    got = sm.relative.units
    for name in ("i", "j", "s0", "s1"):
        assert np.array_equal(getattr(got, name), getattr(units, name))


def test_a_compressed_drones_floor_lets_its_steps_shrink_to_the_shortest_piece() -> None:
    """The floor is the shortest each step may fly with every piece of a compressed drone still
    Knobs.min_step_compressed long: below the steps' own durations where the pieces are longer (else --fastest
    could not shorten any step of a compressed drone's window: 100 drones flew their 38 s makespan against
    toppra's 24 s)."""
    rm = grid_roadmap(41, 1, spacing=0.5)
    pb = Problem(rm, (Agent("a", 0, 40, 1.0, CRAZYFLIE_BODY, 0.15),), Scene(Box([-1, -1, 0], [21, 1, 2])))
    plan, t = [], 0.0
    for k in range(40):  # 40 moves of 1 s with a 0.2 s wait after each: 79 pieces, compressed
        plan.append(Action(k, k + 1, t, t + 1.0))
        t += 1.0
        if k < 39:
            plan.append(Action(k + 1, k + 1, t, t + 0.2))
            t += 0.2
    grid = step_grid(Schedule(pb, (tuple(plan),)))
    corr = corridors(grid, np.array([0.15]), pb.scene, None)
    units, _ = relative_units(grid, corr, np.array([CRAZYFLIE_BODY.radii]), 0.0)
    seg = np.stack([grid.seg0, grid.seg1])
    cons = [Rest(), Continuity(), Corridor(corr, seg.min(axis=0), seg.max(axis=0)), Halfspaces(corr)]
    problem = smoother.Smoothing(grid, tuple(cons), Relative(units, grid.p0))
    sm = smoother.Smoother(problem, coarsest(grid), smoother.Solver(qp.Pool(1), Recorder()), ["a"])
    durations = timing.steps(grid.durations, up=True)
    assert sm.compressed(0)
    floor = timing.short_piece_floor(sm, durations)
    long = durations > knobs.KNOBS.min_step_compressed  # the moves; the 0.2 s waits are single-step pieces
    assert np.allclose(floor, knobs.KNOBS.min_step_compressed)  # every piece is one step here
    assert np.all(floor[long] < durations[long]) and np.all(floor[~long] > durations[~long])
