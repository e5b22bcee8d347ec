"""The smoothing core's constraints: the seed satisfies every row, points that satisfy the relative rows keep the
pair apart, and a dense mission compiles at the plan's pace with its margins (mutations of the rules fail here)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from _compiler_cases import crossing

from compiler import InfeasibleError, compile_schedule, qp, smoother, timing
from compiler.constraints import Continuity, Corridor, Halfspaces, Relative, Rest
from compiler.corridor import corridors
from compiler.diagnostics import Recorder
from compiler.flight import Swarm
from compiler.grid import step_grid
from compiler.layout import coarsest
from compiler.relative import pair_radii, relative_units
from compiler.verify import Check, Fleet, verify
from core import bezier
from core.errors import InputError
from core.model import CRAZYFLIE_BODY, Limits, Schedule
from core.trajectory import Trajectory, TrajectoryFormat
from formats.boox import read_schedule
from formats.scene import load_scene

ROOT = Path(__file__).resolve().parents[2]


def _dense():
    pb = load_scene(ROOT / "maps" / "aviary_3d_8.yaml")
    return read_schedule(ROOT / "tests" / "data" / "schedules" / "aviary_3d_8.schedule", pb)


def _setup(schedule, margin: float = 0.0):
    pb = schedule.problem
    grid = step_grid(schedule)
    radii = np.array([a.body.radii for a in pb.agents])
    r_obs = np.array([a.obstacle_radius for a in pb.agents])
    corr = corridors(grid, r_obs + margin, pb.scene, None)
    units, _ = relative_units(grid, corr, radii, margin)
    seg = np.stack([grid.seg0, grid.seg1])
    cons = [Rest(), Continuity(), Corridor(corr, seg.min(axis=0), seg.max(axis=0)), Halfspaces(corr)]
    return grid, radii, units, cons, Relative(units, grid.p0)


def _smoother(grid, cons, rel) -> smoother.Smoother:
    problem = smoother.Smoothing(grid, tuple(cons), rel)
    names = [str(i) for i in range(8)]
    return smoother.Smoother(problem, coarsest(grid), smoother.Solver(qp.Pool(1), Recorder()), names)


def test_the_seed_satisfies_every_row_once_the_layout_is_refined() -> None:
    grid, _, units, cons, rel = _setup(_dense())
    sm = _smoother(grid, cons, rel)
    durations = timing.steps(grid.durations * 1.3, up=True)  # any shared durations
    frs = sm.frames(durations)
    assert len(units) > 50 and sm.rec.diagnostics.refined_units > 0  # the coarsest layout breaks some rows
    for fr in frs:
        for c in [*cons, rel]:
            rows = c.rows(fr)
            assert rows.n_rows > 0 and not rows.violated(fr.seed()).any(), type(c).__name__


def test_points_that_satisfy_the_relative_rows_keep_the_pair_apart() -> None:
    """Random points: wherever a sub-interval's 8 rows hold, the whole relative curve there (sampled) stays at
    scaled distance ≥ the bound — the convex hull argument the safety rests on."""
    grid, radii, units, cons, rel = _setup(_dense())
    sm = _smoother(grid, cons, rel)
    fr = sm.frames(timing.steps(grid.durations, up=True))[0]
    rows = rel.rows(fr)
    rng = np.random.default_rng(3)
    held = 0
    for _ in range(20):
        x = fr.seed() + rng.normal(scale=0.05, size=fr.n_vars)
        ok = ~rows.violated(x).reshape(-1, bezier.SIZE).any(axis=1)  # per sub-interval
        tags, pts = rel.points(fr, x)
        c = pair_radii(radii, units.i[tags], units.j[tags], 0.0)
        curve = np.einsum("uj,qja->qua", _bernstein(np.linspace(0, 1, 41)), pts) / c[:, None, :]
        dist = np.linalg.norm(curve, axis=2).min(axis=1)
        assert np.all(dist[ok] >= units.rhs[tags][ok] - 1e-9)
        held += int(ok.sum())
        assert not np.all(ok)  # noise this large breaks some rows: the check is not vacuous
    assert held > 100


def _bernstein(u: np.ndarray) -> np.ndarray:
    from math import comb

    j = np.arange(bezier.SIZE)
    return np.array([[comb(7, k) for k in j]]) * u[:, None] ** j * (1 - u[:, None]) ** (7 - j)


@pytest.mark.slow
def test_dense_mission_flies_at_the_plan_pace_with_its_margins() -> None:
    """aviary_3d_8 (8 Crazyflies, pillar and duct): no rest-to-rest steps, so the flight keeps the makespan; the
    separation rows are what keeps the drones apart (removing Relative from the QP fails here), C³ in flight time."""
    sch = _dense()  # planned without a margin: it has none to give (see the refusal below)
    r = compile_schedule(sch, margin=0.0)
    v = r.verification
    assert v.ok and v.margin == 0.0
    assert r.duration <= 1.10 * sch.makespan
    assert v.min_separation >= 0.995 and v.separation_m >= -1e-3
    assert v.min_clearance >= -1e-3
    assert v.max_jump <= 1e-3 and v.max_accel_jump <= 0.02
    assert v.max_speed <= r.limits.vmax * 1.001 and v.max_accel <= r.limits.amax * 1.001
    fast = compile_schedule(sch, fastest=True)
    assert fast.verification.ok and fast.duration <= r.duration
    with pytest.raises(InfeasibleError, match=r"come within 0.010 m .* the margin asks 0.020 m"):
        compile_schedule(sch, margin=0.02)


@pytest.mark.slow
def test_prioritized_mission_keeps_its_margin_at_the_plan_pace() -> None:
    """aviary_3d_8_margin as the demo plans it (prioritized, 3 cm margin): drones yield to each other in steps of
    1–240 ms, so its QP spans piece durations 0.015–1.3 s. Solved to its optimum it flies the plan's pace (solved
    only roughly, at an objective scale the solver stopped early at, it flew 1.26 × the makespan)."""
    pb = load_scene(ROOT / "maps" / "aviary_3d_8_margin.yaml")
    sch = read_schedule(ROOT / "tests" / "data" / "schedules" / "aviary_3d_8_margin.schedule", pb)
    r = compile_schedule(sch)
    v = r.verification
    assert v.ok and v.margin == pytest.approx(0.03)
    assert r.duration <= 1.10 * sch.makespan
    assert v.min_separation >= 1.0 and v.min_clearance >= 0.03 - 1e-3


def _hall() -> Schedule:
    """hall_3d's schedule as the demo plans it (SMT-CBS^R, twenty drones)."""
    pb = load_scene(ROOT / "maps" / "hall_3d.yaml")
    return read_schedule(ROOT / "tests" / "data" / "schedules" / "hall_3d.schedule", pb)


@pytest.mark.slow
def test_hall_keeps_every_drone_poly4d_where_its_qp_needs_no_refinement() -> None:
    """hall_3d as the demo plans it: the relative refinement would cut two drones into 37 and 39 pieces (compressed:
    int16 mm points, pieces of 0.3 s or more); left with one piece per action (Smoother.relaxed) their QP still keeps
    every row, so all twenty drones fly poly4d with exact joints at the plan's pace."""
    sch = _hall()
    r = compile_schedule(sch)
    v = r.verification
    assert v.ok and r.diagnostics.relaxed_drones == 2 and not r.diagnostics.relax_failed
    assert all(d.format == TrajectoryFormat.POLY4D for d in r.drones)
    assert v.max_jump <= 1e-3 and v.max_accel_jump <= 0.02
    assert r.duration <= 1.10 * sch.makespan and v.min_separation >= 1.0


@pytest.mark.slow
def test_hall_fastest_flies_within_a_tenth_of_its_time_optimum() -> None:
    """hall_3d's `--fastest`: the finer grid's drones relaxed like the coarse ones, so none is floored at 0.3 s
    pieces; the flight is within 1.10 × toppra's optimum along its own flown paths (1.16 from retiming alone)."""
    sch = _hall()
    r = compile_schedule(sch, fastest=True)
    assert r.verification.ok and r.optimal_duration is not None
    assert r.diagnostics.fine_relaxed_drones > 0 and not r.diagnostics.fine_relax_failed
    assert r.duration <= 1.10 * r.optimal_duration
    assert r.verification.min_separation >= 1.0 and r.verification.min_clearance >= 0.03 - 1e-3


@pytest.mark.slow
def test_a_failed_relaxed_solve_times_again_on_the_refined_layout(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without its seed a relaxed QP has no fallback: when one fails, the compile starts its timing again on the
    refined layout, where the seed is feasible (here the first batch of solves is made to fail)."""
    calls = [0]
    solve_many = qp.Pool.solve_many

    def failing_first(self: qp.Pool, qps: list[qp.QP]) -> list[qp.QPSolution]:
        calls[0] += 1
        if calls[0] == 1:
            return [qp.QPSolution(qp.QPStatus.NUMERICAL, None, 0, 0.0) for _ in qps]
        return solve_many(self, qps)

    monkeypatch.setattr(qp.Pool, "solve_many", failing_first)
    sch = _hall()
    r = compile_schedule(sch)
    assert r.verification.ok and r.diagnostics.relax_failed and r.diagnostics.seed_fallbacks == 0
    assert sum(d.format == TrajectoryFormat.COMPRESSED for d in r.drones) == 2  # the refined layout's two
    assert r.duration <= 1.10 * sch.makespan


def test_without_the_relative_rows_the_dense_mission_collides(monkeypatch: pytest.MonkeyPatch) -> None:
    """The mutation the suite must catch: drop the relative rows and the verifier refuses the plan."""
    monkeypatch.setattr(Relative, "rows", lambda self, fr: _no_rows())
    with pytest.raises(InfeasibleError, match="separation"):
        compile_schedule(_dense())


def _no_rows():
    from compiler.constraints import empty_rows

    return empty_rows()


@pytest.mark.slow
def test_reseparation_moves_planes_and_never_raises_the_cost() -> None:
    sch = _dense()
    grid, radii, units, cons, rel = _setup(sch)
    sm = _smoother(grid, cons, rel)
    from compiler import qp

    durations = timing.steps(grid.durations, up=True)
    with qp.Pool(1):
        sol = sm.solve(durations, "a")
        new = smoother.reseparate(sm, sol, Swarm(sm.names, radii, np.zeros(len(radii)), 0.0, None, None))
        moved = np.any(np.abs(new.w - units.w) > 1e-9, axis=1)
        assert moved.sum() > 0
        sm.use(replace(sm.problem, relative=Relative(new, grid.p0)))
        again = sm.solve(durations, "b")
    assert again.cost <= sol.cost + 1e-6 * abs(sol.cost)
    r = compile_schedule(sch, iterations=1)
    assert r.verification.ok


def test_a_schedule_tighter_than_the_margin_is_refused_before_any_qp() -> None:
    sch = crossing(scene=False)  # drone 2 waits until drone 1 has passed: ~0.76 m outside the envelope
    gap = compile_schedule(sch).verification.separation_m
    assert 0.7 < gap < 1.0
    assert compile_schedule(sch, margin=0.5).verification.separation_m >= 0.5 - 1e-3
    with pytest.raises(InfeasibleError, match=r"drones 1 and 2 come within 0.76\d m .* the margin asks 1.000 m"):
        compile_schedule(sch, margin=1.0)
    for bad in (-0.1, float("nan"), 1e300):
        with pytest.raises(InputError, match="margin"):
            compile_schedule(sch, margin=bad)
    # in its scene the paths keep 0.35 m from the arena beyond the obstacle radius: 0.4 m is refused, naming it
    with pytest.raises(InfeasibleError,
                       match=r"drone 1, step 0: its scheduled path keeps 0.350 m beyond its obstacle radius"):
        compile_schedule(crossing(), margin=0.4)


def test_verifier_fails_a_velocity_jump_at_a_joint() -> None:
    ctrl = np.zeros((2, 4, 8))
    ctrl[0, 0] = np.array([0, 0, 0, 0.1, 0.2, 0.3, 0.4, 0.5])
    ctrl[1, 0] = np.array([0.5, 0.52, 0.6, 0.7, 0.8, 1.0, 1.0, 1.0])  # leaves the joint faster than it arrived
    ctrl[:, 2] = 1.0
    t = Trajectory.from_bezier(ctrl, np.array([2.0, 2.0]))
    ends = np.array([[0.0, 0, 1]]), np.array([[1.0, 0, 1]])
    v = verify([t], Fleet(np.array([CRAZYFLIE_BODY.radii]), np.array([0.15]), *ends), Limits(), None)
    jump = [f for f in v.failures if f.check is Check.VELOCITY_JUMP]
    assert len(jump) == 1 and jump[0].time == 2.0 and jump[0].value > jump[0].limit and "not smooth" in jump[0].what


def test_the_library_and_the_file_compile_the_same_flight() -> None:
    """An in-memory plan and its boOX file (1 ms rounding) are one schedule to the compiler."""
    from formats.boox import format_schedule, parse_schedule
    from mapf.planning import plan

    pb = load_scene(ROOT / "maps" / "aviary_4_1c.yaml")
    sch = plan(pb).schedule
    a = compile_schedule(sch)
    b = compile_schedule(parse_schedule(format_schedule(sch), pb, "plan.schedule"))
    assert a.duration == pytest.approx(b.duration, rel=1e-9)
    assert a.schedule_sha256 == b.schedule_sha256


def test_verifier_keeps_the_margin_itself() -> None:
    """Two hovering drones 0.30 m apart (envelope 0.24 m) and 0.20 m from a wall (obstacle radius 0.15 m): fine
    without a margin, refused with 0.1 m — by the verifier alone, whatever the QP did."""
    from core.model import Box, Scene

    def hold(x: float) -> Trajectory:
        c = np.zeros((1, 4, 8))
        c[0, :3] = np.array([x, 0.2, 1.0])[:, None]
        return Trajectory.from_bezier(c, np.array([1.0]))

    trajs = [hold(0.5), hold(0.8)]
    ends = np.array([[0.5, 0.2, 1.0], [0.8, 0.2, 1.0]])
    radii = np.array([CRAZYFLIE_BODY.radii] * 2)
    scene = Scene(Box([0, 0, 0], [2, 2, 2]))
    fleet = Fleet(radii, np.array([0.15, 0.15]), ends, ends)
    assert verify(trajs, fleet, Limits(), scene).ok
    found = {f.check: f for f in verify(trajs, replace(fleet, margin=0.1), Limits(), scene).failures}
    assert set(found) == {Check.SEPARATION, Check.CLEARANCE}
    assert (found[Check.SEPARATION].drone, found[Check.SEPARATION].other) == (0, 1)
    assert found[Check.SEPARATION].value < found[Check.SEPARATION].limit < 1.0
    clear = found[Check.CLEARANCE]
    assert clear.value == pytest.approx(0.05) and clear.limit == 0.1 and "inside the 0.1 m margin" in clear.what
