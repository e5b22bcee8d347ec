"""The lead's exact validator: boOX's own verified samples, a broken variant, and a property test vs dense sampling."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _mapf_strategies import schedules
from hypothesis import given, settings

from core.bodies import separation_radii
from core.model import Action, Agent, Body, Problem, Roadmap, Schedule
from formats.boox import load_problem, parse_schedule, read_schedule
from mapf.validate import DIST_TOL, find_collisions, validate

DATA = Path(__file__).resolve().parents[1] / "data" / "boox"
MAPS = Path(__file__).resolve().parents[2] / "maps"
SAMPLES = {
    "small00R": ("small00R.mapR", "small00R.kruR", "small00R.smtcbsRstar.schedule", 8.124, 23.013),
    "grid_4x4": ("grid_4x4.mapR", "grid_4x4_k4.kruR", "grid_4x4_k4.smtcbsRstar.schedule", 4.0, 12.0),
}


def sample(name: str) -> tuple[Problem, str]:
    m, a, s, _, _ = SAMPLES[name]
    return load_problem(DATA / m, DATA / a), (DATA / s).read_text()


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_boox_verified_samples_validate(name: str) -> None:
    problem, text = sample(name)
    result = validate(parse_schedule(text, problem))
    assert result.valid, result.collisions
    assert result.makespan == pytest.approx(SAMPLES[name][3], abs=1e-9)
    assert result.sum_of_costs == pytest.approx(SAMPLES[name][4], abs=1e-9)


def test_small00r_is_tight_but_within_tolerance() -> None:
    """boOX's 3-decimal times put agents 1 and 2 a hair closer than r_a + r_b: DIST_TOL exists for this."""
    problem, text = sample("small00R")
    schedule = parse_schedule(text, problem)
    assert validate(schedule, tol=0.0).valid is False
    _, min_sep = find_collisions(schedule)
    assert 1 - DIST_TOL / 0.7071 < min_sep < 1.0


def test_shifted_action_makes_two_agents_meet() -> None:
    """small00R with agent 1's wait at vertex 1 moved after its move 1 -> 5: it arrives as agent 2 is still there."""
    problem, text = sample("small00R")
    shifted = text.replace("1 --> 1 [2.000, 2.061]\n        1 --> 5 [2.061, 4.061]",
                           "1 --> 5 [2.000, 4.000]\n        5 --> 5 [4.000, 4.061]")
    assert shifted != text
    result = validate(parse_schedule(shifted, problem))
    assert not result.valid
    assert {(c.agent_a, c.agent_b) for c in result.collisions} == {(0, 1)}
    assert all(c.separation < 1 and c.t_enter <= c.time <= c.t_exit for c in result.collisions)


def test_grid_agents_swapping_an_edge_collide_head_on() -> None:
    problem, text = sample("grid_4x4")
    # Agent 4 takes 0 -> 1 during [1, 2] while agent 1 is at 5 -> 1 during [2, 3]: move agent 1 to 1 -> 0 at [2, 3]?
    # Simpler: agent 3 goes back 13 -> 9 during [1, 2] while agent 2 leaves 5 -> 9 during [1, 2]: same vertex at t=2.
    bad = text.replace("13 --> 14 [1.000, 2.000]\n        14 --> 14 [2.000, 4.000]",
                       "13 --> 9 [1.000, 2.000]\n        9 --> 13 [2.000, 3.000]\n        13 --> 14 [3.000, 4.000]")
    assert bad != text
    result = validate(parse_schedule(bad, problem))
    assert not result.valid
    names = {(problem.agents[c.agent_a].name, problem.agents[c.agent_b].name) for c in result.collisions}
    assert ("2", "3") in names
    first = min(result.collisions, key=lambda c: c.time)
    assert first.time == pytest.approx(2.0, abs=0.2)


def test_thesis_schedule_validates_for_spheres_of_0_2_at_0_2_m_s() -> None:
    problem = load_problem(MAPS / "aviary_4_1b.mapR", MAPS / "thesis_4_1b.kruR")
    assert {a.body.radii[0] for a in problem.agents} == {0.2} and {a.speed for a in problem.agents} == {0.2}
    result = validate(read_schedule(MAPS / "thesis_4_1b.schedule", problem))
    assert result.valid
    assert result.makespan == pytest.approx(16.414)
    assert result.sum_of_costs == pytest.approx(16.414 + 15.0)


def _two_agents(body_a: Body, body_b: Body, pa: tuple, pb: tuple) -> Schedule:
    """Two agents waiting 1 s at fixed points (for closed-form separations)."""
    rm = Roadmap(np.array([pa, pb], dtype=float), np.array([[0, 1]]))
    agents = (Agent("1", 0, 0, 1.0, body_a, 0.1), Agent("2", 1, 1, 1.0, body_b, 0.1))
    return Schedule(Problem(rm, agents), ((Action(0, 0, 0.0, 1.0),), (Action(1, 1, 0.0, 1.0),)))


def test_identical_ellipsoids_use_summed_radii_per_axis() -> None:
    cf = Body.ellipsoid(0.12, 0.12, 0.30)
    assert validate(_two_agents(cf, cf, (0, 0, 1.0), (0, 0, 1.59))).valid is False  # needs 0.6 vertically
    assert validate(_two_agents(cf, cf, (0, 0, 1.0), (0, 0, 1.61))).valid is True
    assert validate(_two_agents(cf, cf, (0, 0, 1.0), (0.25, 0, 1.0))).valid is True  # 0.24 horizontally


def test_mixed_ellipsoid_bound_contains_the_true_minkowski_sum() -> None:
    """Support functions: the bound's h_c(u) = |c∘u| must dominate the sum's |ra∘u| + |rb∘u| in every direction."""
    rng = np.random.default_rng(7)
    ra, rb = rng.uniform(0.05, 0.5, (300, 1, 3)), rng.uniform(0.05, 0.5, (300, 1, 3))
    u = rng.normal(size=(1, 2000, 3))
    c = separation_radii(ra, rb)
    h_sum = np.linalg.norm(ra * u, axis=-1) + np.linalg.norm(rb * u, axis=-1)
    assert np.all(np.linalg.norm(c * u, axis=-1) >= h_sum * (1 - 1e-12))
    np.testing.assert_allclose(separation_radii(ra, 2 * ra), 3 * ra)  # exact for proportional shapes


def _sampled(schedule: Schedule, n: int = 20001) -> tuple[np.ndarray, np.ndarray]:
    """Normalised pairwise separations on a dense time grid (plus every action boundary): (pairs, times)."""
    a = schedule.arrays
    horizon = schedule.makespan + 0.5
    ts = np.unique(np.concatenate([np.linspace(0, horizon, n), a.t0, a.t1]))
    pos = schedule.positions(ts)  # (agents, times, 3)
    radii = np.array([ag.body.radii for ag in schedule.problem.agents])
    i, j = np.triu_indices(schedule.problem.n_agents, 1)
    c = separation_radii(radii[i], radii[j])
    return np.linalg.norm((pos[i] - pos[j]) / c[:, None, :], axis=-1), np.stack([i, j], axis=1)


@settings(max_examples=150, deadline=None)
@given(schedules())
def test_exact_check_agrees_with_dense_sampling(schedule: Schedule) -> None:
    collisions, min_sep = find_collisions(schedule)
    if schedule.problem.n_agents < 2:
        assert collisions == () and min_sep == float("inf")
        return
    sep, pairs = _sampled(schedule)
    # The exact minimum can never be above a sampled separation.
    assert min_sep <= sep.min() + 1e-9
    radii = np.array([ag.body.radii for ag in schedule.problem.agents])
    hit_pairs = {(c.agent_a, c.agent_b) for c in collisions}
    for k, (i, j) in enumerate(pairs.tolist()):
        limit = 1 - DIST_TOL / separation_radii(radii[i], radii[j]).min()
        if sep[k].min() < limit:
            assert (i, j) in hit_pairs, f"sampling finds agents {i}, {j} at {sep[k].min():.4f} < {limit:.4f}"
    # Every reported collision is real: the agents are that close at the reported time.
    for c in collisions:
        p = schedule.positions(c.time)
        cab = separation_radii(radii[c.agent_a], radii[c.agent_b])
        assert np.linalg.norm((p[c.agent_a] - p[c.agent_b]) / cab) == pytest.approx(c.separation, abs=1e-6)
        assert np.linalg.norm(p[c.agent_a] - p[c.agent_b]) == pytest.approx(c.distance, abs=1e-6)


def test_regression_agents_with_empty_plans_rest_at_their_starts() -> None:
    """validate() indexed the (empty) action arrays when no agent had an action (IndexError); found by hypothesis."""
    rm = Roadmap(np.array([[0, 0, 1.0], [0.3, 0, 1.0]]), np.array([[0, 1]]))
    agents = tuple(Agent(str(k + 1), k, k, 1.0, Body.sphere(0.2), 0.2) for k in range(2))
    result = validate(Schedule(Problem(rm, agents), ((), ())))
    assert not result.valid and result.collisions[0].distance == pytest.approx(0.3)
    assert result.makespan == 0.0 and result.sum_of_costs == 0.0


def test_agents_stay_at_their_goals_after_their_last_action() -> None:
    """Agent 1 arrives at vertex 1 at t = 1 and stops there; agent 2 flies through vertex 1 at t = 3."""
    rm = Roadmap(np.array([[0, 0, 1.0], [1, 0, 1.0], [1, 1, 1.0], [1, -1, 1.0]]), np.array([[0, 1], [1, 2], [1, 3]]))
    agents = (Agent("1", 0, 1, 1.0, Body.sphere(0.2), 0.2), Agent("2", 2, 3, 1.0, Body.sphere(0.2), 0.2))
    plans = ((Action(0, 1, 0.0, 1.0),), (Action(2, 2, 0.0, 2.0), Action(2, 1, 2.0, 3.0), Action(1, 3, 3.0, 4.0)))
    result = validate(Schedule(Problem(rm, agents), plans))
    assert not result.valid
    c = result.collisions[0]
    assert (c.agent_a, c.agent_b, c.action_a) == (0, 1, 1)  # action index 1 = agent 1's rest after its plan
    assert c.time == pytest.approx(3.0) and c.distance == pytest.approx(0.0)
    assert result.sum_of_costs == pytest.approx(1.0 + 4.0) and result.makespan == 4.0
