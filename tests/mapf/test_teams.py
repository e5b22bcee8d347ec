"""Teams of interchangeable drones: each goal to exactly one member, makespan-optimal over assignments, and the
planned mission compiles, reads back from its schedule file and flies in the simulator."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from _plan_helpers import MAPS, grid_roadmap

import mapfly
from core.errors import InputError, ModelError
from core.model import Agent, Body, Problem
from formats.boox import format_schedule, parse_schedule, read_schedule, write_schedule
from formats.scene import format_scene, load_scene, parse_scene
from mapf.planning import plan
from mapf.teams import Team, TeamProblem, assign, bottleneck_assignment, teams_of
from mapf.validate import validate

SCENE = MAPS / "team_formation_10.yaml"


def _goals_once(problem: Problem) -> None:
    """Every team goal is some member's goal, no goal two members'."""
    for team in teams_of(problem):
        got = [problem.agents[m].goal for m in team.members]
        assert sorted(got) == sorted(team.goals) and len(set(got)) == len(got)


@pytest.mark.parametrize("algorithm", ["smtcbsr", "prioritized"])
def test_the_formation_gives_each_goal_to_one_drone_and_beats_fixed_goals(algorithm: str) -> None:
    pb = load_scene(SCENE)
    assert isinstance(pb, TeamProblem) and len(teams_of(pb)[0].members) == 10
    res = plan(pb, algorithm)
    assert res.solved and validate(res.schedule).valid
    _goals_once(res.schedule.problem)
    fixed = plan(Problem(pb.roadmap, pb.agents, pb.scene, pb.limits, pb.margin), algorithm)
    assert res.makespan <= fixed.makespan + 1e-9
    if algorithm == "smtcbsr":
        assert res.optimal and res.makespan < fixed.makespan - 0.5  # the listed goals send the far row up


def test_smtcbsr_matches_the_best_fixed_assignment_on_a_small_team() -> None:
    """Three spheres on a 4 x 3 grid: the team's optimum is the least of the 3! fixed-goal optima."""
    rm = grid_roadmap(4, 3, 1)
    body = Body.sphere(0.3)
    starts, goals = [0, 4, 8], [11, 3, 7]
    agents = tuple(Agent(str(i + 1), s, g, 1.0, body, 0.1) for i, (s, g) in enumerate(zip(starts, goals, strict=True)))
    pb = TeamProblem(rm, agents, teams=(Team("t", (0, 1, 2), tuple(goals)),))
    best = min(plan(Problem(rm, tuple(Agent(a.name, a.start, g, 1.0, body, 0.1) for a, g in zip(agents, perm,
                                                                                                   strict=True))
                            )).makespan for perm in itertools.permutations(goals))
    res = plan(pb)
    assert res.optimal and res.makespan == pytest.approx(best, abs=1e-3)
    _goals_once(res.schedule.problem)


def test_assign_refuses_one_goal_for_two_drones() -> None:
    pb = load_scene(SCENE)
    team = teams_of(pb)[0]
    with pytest.raises(ModelError, match="exactly one member"):
        assign(pb, {team.members[0]: team.goals[1], team.members[1]: team.goals[1]})


def test_bottleneck_assignment_minimises_the_longest_duration() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        d = rng.uniform(1, 10, (5, 5))
        got = bottleneck_assignment(d)
        assert sorted(got.tolist()) == list(range(5))
        best = min(max(d[i, p[i]] for i in range(5)) for p in itertools.permutations(range(5)))
        assert d[np.arange(5), got].max() == pytest.approx(best)


def test_the_schedule_names_the_assignment_and_reads_back(tmp_path: Path) -> None:
    pb = load_scene(SCENE)
    res = plan(pb)
    out = tmp_path / "team.schedule"
    write_schedule(res.schedule, out, res.lower_bound)
    back = read_schedule(out, pb)  # against the scene as written: the file's final vertices are the assignment
    assert [a.goal for a in back.problem.agents] == [a.goal for a in res.schedule.problem.agents]
    assert validate(back).valid
    twice = format_schedule(res.schedule).replace(f"--> {res.schedule.problem.agents[1].goal} ",
                                                  f"--> {res.schedule.problem.agents[0].goal} ")
    with pytest.raises(InputError):
        parse_schedule(twice, pb)


def test_scene_teams_errors_name_the_line() -> None:
    text = SCENE.read_text()
    with pytest.raises(InputError, match="as many goals as members"):
        parse_scene(text.replace("[0.8, 2.4, 2.0], [1.2", "[1.2"), "t.yaml", MAPS)
    with pytest.raises(InputError, match="exactly one of 'goal' or 'team'"):
        parse_scene(text.replace("pad: [0.8, 0.4], team", "goal: 3, pad: [0.8, 0.4], team"), "t.yaml", MAPS)
    back = parse_scene(format_scene(load_scene(SCENE)), "t.yaml", MAPS)
    assert teams_of(back) == teams_of(load_scene(SCENE))


def test_the_team_mission_compiles_and_flies_in_the_simulator(tmp_path: Path) -> None:
    planned = mapfly.plan(mapfly.load(scene=SCENE))
    assert planned.optimal
    compiled = mapfly.compile(planned.schedule)
    run = mapfly.simulate(compiled.write(tmp_path / "bundle"), run_dir=tmp_path / "run", noise=0.0)
    assert run.ok and run.stage == "done"
    assert mapfly.evaluate(run).min_separation >= 0.99


def test_plan_cli_names_the_assignment_and_validate_reads_it(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from mapfly.cli import main

    out = tmp_path / "team.schedule"
    assert main(["plan", "--scene", str(SCENE), "-o", str(out), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert len(rec["assignment"]) == 10 and len(set(rec["assignment"].values())) == 10
    assert set(rec["assignment"].values()) == set(teams_of(load_scene(SCENE))[0].goals)
    assert main(["validate", "--scene", str(SCENE), str(out)]) == 0
