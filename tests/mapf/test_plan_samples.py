"""SMT-CBS^R on boOX's own samples and small 3D cases: boOX's makespans, validated schedules, unsolvable cases."""

from __future__ import annotations

import numpy as np
import pytest
from _plan_helpers import DATA, MAPS, grid_roadmap, problem

from core.errors import InputError
from core.model import CRAZYFLIE_BODY, Body
from formats.boox import format_schedule, load_problem, parse_schedule, read_schedule
from mapf.planning import plan
from mapf.validate import validate

SAMPLES = [("small00R.mapR", "small00R.kruR", 8.124), ("grid_4x4.mapR", "grid_4x4_k4.kruR", 4.000)]


@pytest.mark.parametrize(("mapr", "kruR", "makespan"), SAMPLES)
def test_boox_samples_give_boox_makespans(mapr: str, kruR: str, makespan: float) -> None:
    pb = load_problem(DATA / mapr, DATA / kruR)
    res = plan(pb)
    assert res.status == "solved" and res.optimal
    assert res.makespan == pytest.approx(makespan, abs=1e-3)
    assert validate(res.schedule).valid
    reference = read_schedule(DATA / kruR.replace(".kruR", ".smtcbsRstar.schedule"), pb)
    assert res.makespan == pytest.approx(reference.makespan, abs=1e-3)


@pytest.mark.parametrize(("mapr", "kruR", "makespan"), SAMPLES)
def test_schedule_text_round_trips_and_validates(mapr: str, kruR: str, makespan: float) -> None:
    """boOX's format prints 3 decimals: the read-back schedule must still validate (plans keep the slack free)."""
    pb = load_problem(DATA / mapr, DATA / kruR)
    res = plan(pb)
    back = parse_schedule(format_schedule(res.schedule), pb)
    check = validate(back)
    assert check.valid
    assert check.makespan == pytest.approx(makespan, abs=1e-3)
    # boOX pads every plan to the makespan with a final wait.
    assert all(p[-1].t1 == pytest.approx(res.makespan) for p in res.schedule.plans)


def test_empty_16_16_five_agents_optimal() -> None:
    pb = load_problem(MAPS / "empty-16-16" / "map_empty-16-16-random_n3.mapR", MAPS / "empty-16-16" / "scen1_k5.kruR")
    res = plan(pb, timeout=60)
    assert res.status == "solved"
    assert res.makespan == pytest.approx(15.899, abs=1e-3)


def test_swap_in_a_corridor_with_a_side_pocket() -> None:
    """Two agents swap ends of a 1 m corridor with one pocket: one must step aside and wait (makespan > free)."""
    #  0 - 1 - 2 - 3 - 4 ; pocket 5 above vertex 2
    rm_pos = np.array([[0, 0, 1], [1, 0, 1], [2, 0, 1], [3, 0, 1], [4, 0, 1], [2, 1, 1]], dtype=float)
    from core.model import Roadmap

    rm = Roadmap(rm_pos, np.array([[0, 1], [1, 2], [2, 3], [3, 4], [2, 5]]))
    pb = problem(rm, [(0, 4), (4, 0)], Body.sphere(0.3))
    res = plan(pb)
    assert res.status == "solved"
    assert validate(res.schedule).valid
    assert res.makespan > 4.0 + 1e-6  # the direct swap collides
    pocket_used = any(a.v == 5 for p in res.schedule.plans for a in p)
    assert pocket_used


def test_crazyflie_ellipsoids_cannot_pass_over_each_other_closely() -> None:
    """Passing 0.5 m above each other, two Crazyflies (downwash 0.3 m) collide, spheres of 0.12 m do not."""
    rm = grid_roadmap(3, 2, 2, spacing=0.5)  # ids x fastest, then y, then z: layer z=0.5 starts at 6
    ends = [(0, 2), (8, 6)]  # along x at y=0: below from x=0 to 1 m, above from x=1 to 0
    small = plan(problem(rm, ends, Body.sphere(0.12), speed=0.5), timeout=30)
    cf = plan(problem(rm, ends, CRAZYFLIE_BODY, speed=0.5), timeout=30)
    assert small.status == cf.status == "solved"
    assert small.makespan == pytest.approx(2.0)
    assert cf.makespan > small.makespan + 1e-6
    assert validate(cf.schedule).valid


@pytest.mark.parametrize("algorithm", ["smtcbsr", "prioritized"])
def test_unreachable_goal_is_unsolvable(algorithm: str) -> None:
    rm = grid_roadmap(3, 3, 1, holes=(8,))  # vertex 8 has no edges
    res = plan(problem(rm, [(0, 8), (2, 6)]), algorithm)
    assert res.status == "unsolvable" and res.schedule is None
    assert "cannot be reached" in res.stats["reason"]


@pytest.mark.parametrize("algorithm", ["smtcbsr", "prioritized"])
def test_two_agents_with_one_goal_is_unsolvable(algorithm: str) -> None:
    rm = grid_roadmap(3, 3, 1)
    res = plan(problem(rm, [(0, 4), (8, 4)]), algorithm)
    assert res.status == "unsolvable"
    assert "goals" in res.stats["reason"]


def test_bad_arguments_raise_input_errors() -> None:
    pb = problem(grid_roadmap(2, 2, 1), [(0, 3)])
    with pytest.raises(InputError, match="unknown algorithm"):
        plan(pb, "astar")
    with pytest.raises(InputError, match="timeout"):
        plan(pb, timeout=0)


def test_agent_already_at_goal_and_single_agent() -> None:
    rm = grid_roadmap(3, 3, 1)
    res = plan(problem(rm, [(4, 4), (0, 8)]))
    assert res.status == "solved"
    assert res.makespan == pytest.approx(4.0)
    assert res.schedule.arrival_times()[0] == 0.0


@pytest.mark.parametrize("algorithm", ["smtcbsr", "prioritized"])
def test_aviary_3d_scene_with_crazyflie_ellipsoids(algorithm: str) -> None:
    """The 3D aviary mission (six Crazyflies, a pillar and a duct): both planners, exact validation."""
    from formats.scene import load_scene

    pb = load_scene(MAPS / "aviary_3d.yaml")
    res = plan(pb, algorithm, timeout=60)
    assert res.status == "solved"
    assert validate(res.schedule).valid
    assert res.optimal == (algorithm == "smtcbsr")


def test_prioritized_hall_twenty_drones() -> None:
    from formats.scene import load_scene

    pb = load_scene(MAPS / "hall_3d.yaml")
    res = plan(pb, "prioritized", timeout=60)
    assert res.status == "solved" and validate(res.schedule).valid
    assert res.guarantee == "feasible (prioritized, no optimality bound)"
