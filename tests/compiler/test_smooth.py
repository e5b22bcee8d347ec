"""Smoothing end to end on small real schedules: verified margins, rest at the ends, shared warp, formats."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _compiler_cases import crossing, grid_roadmap

from compiler import InfeasibleError, compile_schedule
from compiler.budget import pack
from compiler.verify import Check, Fleet, verify
from core.errors import InputError
from core.model import CRAZYFLIE_BODY, Action, Agent, Box, Limits, Problem, Scene, Schedule
from core.trajectory import Trajectory
from formats.boox import read_schedule
from formats.scene import load_scene

MAPS = Path(__file__).resolve().parents[2] / "maps"


def _check_result(r, schedule) -> None:
    lim = r.limits
    v = r.verification
    assert v.ok
    assert v.max_speed <= lim.vmax * 1.001 and v.max_accel <= lim.amax * 1.001
    assert v.min_separation >= 0.99
    for d in r.drones:
        t = d.trajectory
        assert np.allclose(t.eval(np.array([0.0]))[0, :3], d.start, atol=1e-3)
        assert np.allclose(t.eval(np.array([t.duration]))[0, :3], d.goal, atol=1e-3)
        ends = np.array([0.0, t.duration])
        assert np.abs(t.eval(ends, 1)).max() < 1e-3 and np.abs(t.eval(ends, 2)).max() < 1e-2
    warp = r.time_warp
    assert np.all(np.diff(warp, axis=0) > 0) and warp[-1, 0] == pytest.approx(schedule.makespan)


def test_crossing_is_smooth_and_verified() -> None:
    sch = crossing()
    smooth = compile_schedule(sch)
    _check_result(smooth, sch)
    lin = compile_schedule(sch, mode="linear")
    # by default the warp only stretches: no step flies faster than the schedule
    assert np.all(np.diff(smooth.time_warp[:, 1]) >= np.diff(smooth.time_warp[:, 0]) - 1e-9)
    assert smooth.duration >= sch.makespan
    assert smooth.uniform_duration is not None and smooth.optimal_duration is not None
    assert smooth.verification.max_accel < lin.verification.max_accel / 20
    # merged pieces: one per action here (drone 2: its wait is a hold before its window)
    assert [d.n_pieces for d in smooth.drones] == [2, 3]


def test_fastest_is_near_the_joint_time_optimum() -> None:
    sch = crossing()
    fast = compile_schedule(sch, fastest=True)
    _check_result(fast, sch)
    assert fast.duration <= 1.5 * fast.optimal_duration


def test_refinement_iterations_keep_it_verified() -> None:
    sch = crossing()
    r = compile_schedule(sch, iterations=2)
    _check_result(r, sch)
    assert r.iterations == 2


def test_without_scene_pieces_stay_in_the_tube() -> None:
    sch = crossing(scene=False)
    r = compile_schedule(sch)
    _check_result(r, sch)
    assert r.tube == 0.1 and r.verification.max_tube <= 0.1 + 1e-3
    narrow = compile_schedule(sch, tube=0.03)
    assert narrow.verification.max_tube <= 0.03 + 1e-3


def test_obstacle_corner_is_kept_clear() -> None:
    # a box at the crossing's corner region, 0.2 m from drone 2's path and from drone 1's
    box = Box([1.2, 1.2, 0.0], [2.5, 2.5, 2.0])
    sch = crossing(obstacles=(box,))
    r = compile_schedule(sch)
    _check_result(r, sch)
    assert r.verification.min_clearance >= -1e-3


def test_schedule_into_an_obstacle_is_infeasible_with_drone_and_step() -> None:
    box = Box([1.3, 0.8, 0.0], [1.6, 1.2, 2.0])  # on drone 1's second move
    with pytest.raises(InfeasibleError) as err:
        compile_schedule(crossing(obstacles=(box,)))
    assert err.value.drone == "1" and err.value.step is not None
    assert "obstacle" in str(err.value)


def test_colliding_schedule_is_refused() -> None:
    sch = crossing()
    pb = sch.problem
    plans = ((Action(3, 4, 0.0, 1.0), Action(4, 5, 1.0, 2.0)), (Action(1, 4, 0.0, 1.0), Action(4, 7, 1.0, 2.0)))
    bad = Schedule(pb, plans)
    with pytest.raises(InputError, match="collision"):
        compile_schedule(bad)


def test_thesis_schedule_compiles_in_both_problem_forms() -> None:
    pb = load_scene(MAPS / "aviary_4_1b.yaml")
    sch = read_schedule(MAPS / "thesis_4_1b.schedule", pb)
    r = compile_schedule(sch)
    _check_result(r, sch)
    assert r.limits == Limits(0.5, 1.0)  # the scene's
    lin = compile_schedule(sch, mode="linear")
    # smoothing keeps the drones further apart than the seed's straight lines did
    assert r.verification.min_separation > lin.verification.min_separation


def test_long_path_goes_compressed_and_verifies() -> None:
    """40 moves along a line: more than 31 pieces, so the compressed format, quantised and re-verified."""
    rm = grid_roadmap(41, 1, spacing=0.5)
    agent = Agent("a", 0, 40, 1.0, CRAZYFLIE_BODY, 0.15)
    pb = Problem(rm, (agent,), Scene(Box([-1, -1, 0], [21, 1, 2])))
    # alternate short waits so that every move is its own action
    plan, t = [], 0.0
    for k in range(40):
        plan.append(Action(k, k + 1, t, t + 0.5))
        t += 0.5
        if k < 39:
            plan.append(Action(k + 1, k + 1, t, t + 0.2))
            t += 0.2
    sch = Schedule(pb, (tuple(plan),))
    r = compile_schedule(sch)
    assert r.drones[0].format == "compressed" and len(r.drones[0].data) <= 4096
    _check_result(r, sch)


def test_memory_overflow_says_by_how_much() -> None:
    ctrl = np.random.default_rng(0).normal(size=(120, 4, 8))
    for j in range(1, 120):
        ctrl[j, :, 0] = ctrl[j - 1, :, -1]
    traj = Trajectory.from_bezier(ctrl, np.full(120, 0.5))
    with pytest.raises(InfeasibleError, match=r"over by \d+ bytes"):
        pack(traj, "x")


def test_verifier_catches_collisions_and_limits() -> None:
    ctrl = np.zeros((1, 4, 8))
    ctrl[0, 0] = np.linspace(0, 1, 8)
    ctrl[0, 2] = 1.0
    a = Trajectory.from_bezier(ctrl, np.array([0.2]))  # 1 m in 0.2 s: far too fast
    radii = np.array([CRAZYFLIE_BODY.radii] * 2)
    ends = np.array([[0.0, 0.0, 1.0]] * 2), np.array([[1.0, 0.0, 1.0]] * 2)
    v = verify([a, a], Fleet(radii, np.array([0.15, 0.15]), *ends), Limits(), None)
    sep = [f for f in v.failures if f.check is Check.SEPARATION]
    assert not v.ok and len(sep) == 1 and sep[0].value == 0.0 and (sep[0].drone, sep[0].other) == (0, 1)
    assert any(f.check is Check.SPEED and f.value > f.limit == Limits().vmax for f in v.failures)
    assert v.min_separation == 0.0
