"""boOX formats: the real samples, round trips (hypothesis), and one clear line per broken input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _mapf_strategies import roadmaps, schedules
from hypothesis import given, settings
from hypothesis import strategies as st

from core.errors import InputError, ModelError
from core.model import Action, Agent, Body, Problem, Roadmap, Schedule
from formats.boox import (
    DEFAULT_Z,
    format_agents,
    format_map,
    format_schedule,
    load_problem,
    parse_agents,
    parse_map,
    parse_schedule,
    read_map,
    read_schedule,
    write_agents,
    write_map,
    write_schedule,
)

DATA = Path(__file__).resolve().parents[1] / "data" / "boox"
MAPS = Path(__file__).resolve().parents[2] / "maps"


def test_reads_small00r_map_at_default_height() -> None:
    rm = read_map(DATA / "small00R.mapR")
    assert rm.n_vertices == 10 and len(rm.edges) == 10
    np.testing.assert_array_equal(rm.positions[2], [6.0, 5.0, DEFAULT_Z])
    assert rm.has_edge(9, 3) and not rm.has_edge(0, 9)
    assert read_map(DATA / "small00R.mapR", default_z=0.7).positions[:, 2].tolist() == [0.7] * 10


def test_reads_kruhobots_as_spheres_named_by_id() -> None:
    p = load_problem(DATA / "small00R.mapR", DATA / "small00R.kruR")
    assert [a.name for a in p.agents] == ["1", "2", "3"]
    assert [(a.start, a.goal) for a in p.agents] == [(0, 8), (4, 9), (6, 3)]
    a = p.agents[0]
    assert a.body.is_sphere and a.body.radii[0] == a.obstacle_radius == pytest.approx(0.3535533905933)
    assert a.speed == 1.0


@pytest.mark.parametrize("stem", ["small00R", "grid_4x4_k4"])
def test_boox_schedule_is_written_back_byte_for_byte(stem: str) -> None:
    m = "small00R.mapR" if stem == "small00R" else "grid_4x4.mapR"
    p = load_problem(DATA / m, DATA / f"{stem}.kruR")
    text = (DATA / f"{stem}.smtcbsRstar.schedule").read_text()
    assert format_schedule(parse_schedule(text, p)) == text


def test_thesis_two_space_schedule_is_accepted() -> None:
    p = load_problem(MAPS / "aviary_4_1b.mapR", MAPS / "thesis_4_1b.kruR")
    s = read_schedule(MAPS / "thesis_4_1b.schedule", p)
    assert [len(plan) for plan in s.plans] == [6, 6]
    assert format_schedule(s).splitlines()[1] == "    schedule [1]: {"


def test_3d_locations_and_2d_writing() -> None:
    rm = parse_map("Locations: 2\n0: 0, 0, 0.5\n1: 1.25, 0, 0.5\nVertices: 2\nEdges: 1\n{1,0}\n")
    assert rm.positions[1].tolist() == [1.25, 0.0, 0.5]
    assert format_map(rm, two_d=True).splitlines()[2] == "1: 1.250, 0.000"
    tilted = Roadmap(np.array([[0, 0, 0.5], [1, 0, 0.7]]), np.array([[0, 1]]))
    with pytest.raises(ModelError, match="different heights"):
        format_map(tilted, two_d=True)


@settings(max_examples=60, deadline=None)
@given(roadmaps(max_vertices=12), st.booleans())
def test_map_round_trip(rm: Roadmap, two_d: bool) -> None:
    if two_d:
        rm = Roadmap(np.column_stack([rm.positions[:, :2], np.full(rm.n_vertices, 1.5)]), rm.edges)
    back = parse_map(format_map(rm, two_d), default_z=1.5)
    np.testing.assert_array_equal(back.positions, rm.positions)
    np.testing.assert_array_equal(back.edges, rm.edges)


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_map_round_trip_of_any_float_coordinate(x: float) -> None:
    rm = Roadmap(np.array([[x, 0.0, 1.0], [x, 1.0, 1.0]]), np.array([[0, 1]]))
    assert parse_map(format_map(rm)).positions[0, 0] == x


@settings(max_examples=60, deadline=None)
@given(roadmaps(min_vertices=3, max_vertices=10), st.data())
def test_agents_round_trip(rm: Roadmap, data: st.DataObject) -> None:
    k = data.draw(st.integers(1, rm.n_vertices))
    starts = data.draw(st.permutations(range(rm.n_vertices)))[:k]
    goals = data.draw(st.permutations(range(rm.n_vertices)))[:k]
    agents = []
    for i in range(k):
        r = data.draw(st.floats(0.001, 5.0))
        agents.append(Agent(str(i + 1), starts[i], goals[i], data.draw(st.floats(0.01, 20.0)), Body.sphere(r), r))
    back = parse_agents(format_agents(Problem(rm, tuple(agents))), rm)
    assert [(a.name, a.start, a.goal, a.speed, a.obstacle_radius) for a in back] == [
        (a.name, a.start, a.goal, a.speed, a.obstacle_radius) for a in agents]
    assert all(np.array_equal(a.body.radii, b.body.radii) for a, b in zip(agents, back, strict=True))


def test_agents_that_boox_cannot_express_get_a_containing_sphere() -> None:
    rm = Roadmap(np.array([[0, 0, 1.0], [1, 0, 1.0]]), np.array([[0, 1]]))
    p = Problem(rm, (Agent("cf1", 0, 1, 0.5, Body.ellipsoid(0.12, 0.12, 0.3), 0.15),))
    back = parse_agents(format_agents(p), rm)
    assert back[0].name == "1" and back[0].body.radii.tolist() == [0.3] * 3


@settings(max_examples=80, deadline=None)
@given(schedules(ellipsoids=False))
def test_schedule_round_trip(schedule: Schedule) -> None:
    """Times on a 1 ms grid survive boOX's 3 decimals exactly."""
    pb = schedule.problem
    back = parse_schedule(format_schedule(schedule), pb)
    assert back.plans == schedule.plans


def test_write_read_files_atomically(tmp_path: Path) -> None:
    p = load_problem(DATA / "grid_4x4.mapR", DATA / "grid_4x4_k4.kruR")
    s = read_schedule(DATA / "grid_4x4_k4.smtcbsRstar.schedule", p)
    write_map(p.roadmap, tmp_path / "m.mapR", two_d=True)
    write_agents(p, tmp_path / "a.kruR")
    write_schedule(s, tmp_path / "s.schedule")
    q = load_problem(tmp_path / "m.mapR", tmp_path / "a.kruR")
    assert read_schedule(tmp_path / "s.schedule", q).plans == s.plans
    assert sorted(f.name for f in tmp_path.iterdir()) == ["a.kruR", "m.mapR", "s.schedule"]


MAP = (DATA / "small00R.mapR").read_text()
AGENTS = (DATA / "small00R.kruR").read_text()
SCHEDULE = (DATA / "small00R.smtcbsRstar.schedule").read_text()


def _err(fn, *args) -> InputError:  # type: ignore[no-untyped-def]
    with pytest.raises(InputError) as info:
        fn(*args)
    return info.value


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("\n".join(MAP.splitlines()[:5]), 5, "file ends early: expected location '4: x, y'"),
        (MAP.replace("3: 7.000, 5.000", "4: 7.000, 5.000"), 5, "expected location id 3"),
        (MAP.replace("3: 7.000, 5.000", "3: 7.000; 5.000"), 5, "expected location '3: x, y'"),
        (MAP.replace("Vertices: 10", "Vertices: 9"), 12, "expected 'Vertices: 10'"),
        (MAP.replace("{8,9}", "{8,10}"), 23, "unknown vertex 10"),
        (MAP.replace("{8,9}", "{8,8}"), 23, "two different vertices"),
        (MAP.replace("{8,9}", "8-9"), 23, "expected edge '{u,v}'"),
        (MAP + "extra\n", 24, "expected the end of the file"),
        ("", 1, "expected 'Locations: <count>'"),
    ],
)
def test_broken_maps_name_the_line(text: str, line: int, words: str) -> None:
    e = _err(parse_map, text, "m.mapR")
    assert (e.file, e.line) == ("m.mapR", line) and words in e.reason


RM = parse_map(MAP)


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("\n".join(AGENTS.splitlines()[:9]), 9, "file ends early"),
        (AGENTS.replace("2->9", "2->10"), 13, "unknown vertex 10"),
        (AGENTS.replace("2->9", "4->9"), 13, "unknown kruhobot 4"),
        (AGENTS.replace("2->9", "2->8"), 13, "vertex 8 is the goal of two kruhobots"),
        (AGENTS.replace("2: [r = 0.3535533905933", "2: [r = 0"), 3, "expected radius r > 0"),
        (AGENTS.replace("lv = 1.000, la", "lv = fast, la", 1), 2, "expected kruhobot"),
        (AGENTS.replace("Assignments: 3", "Assignments: 2", 1), 6, "expected 'Assignments: 3'"),
    ],
)
def test_broken_agents_name_the_line(text: str, line: int, words: str) -> None:
    e = _err(parse_agents, text, RM, "a.kruR")
    assert (e.file, e.line) == ("a.kruR", line) and words in e.reason


PB = Problem(RM, parse_agents(AGENTS, RM))


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("\n".join(SCHEDULE.splitlines()[:7]), 7, "file ends early: expected action"),
        ("\n".join(SCHEDULE.splitlines()[:8]), 8, "file ends early: expected 'schedule [<id>]: {'"),
        ("\n".join(SCHEDULE.splitlines()[:-1]), 20, "file ends early: expected 'schedule [<id>]: {' or the closing"),
        (SCHEDULE.replace("5 --> 8 [4.061", "5 --> 12 [4.061"), 6, "unknown vertex 12"),
        (SCHEDULE.replace("5 --> 8 [4.061, 6.889]", "5 --> 9 [4.061, 6.889]"), 6, "{5,9} is not an edge"),
        (SCHEDULE.replace("1 --> 5 [2.061", "1 --> 5 [2.000"), 5, "overlaps the previous one ending at 2.061"),
        (SCHEDULE.replace("1 --> 5 [2.061", "1 --> 5 [2.100"), 5, "leaves a gap after"),
        (SCHEDULE.replace("1 --> 5 [2.061, 4.061]", "1 --> 5 [2.061, 3.061]"), 5, "expected >= 2.000 s"),
        (SCHEDULE.replace("1 --> 5 [2.061", "2 --> 5 [2.061"), 5, "the previous one ended at 1"),
        (SCHEDULE.replace("0 --> 1 [0.000", "0 --> 1 [0.100"), 3, "expected 0.000"),
        (SCHEDULE.replace("8 --> 9 [6.124, 8.124]", "8 --> 8 [6.124, 8.124]"), 13, "expected its goal 9"),
        (SCHEDULE.replace("schedule [3]", "schedule [7]"), 15, "unknown kruhobot 7"),
        (SCHEDULE.replace("schedule [3]", "schedule [2]"), 15, "second schedule for kruhobot 2"),
        (SCHEDULE.replace("[0.000, 2.000]", "[0.000, two]", 1), 3, "expected action"),
    ],
)
def test_broken_schedules_name_the_line(text: str, line: int, words: str) -> None:
    e = _err(parse_schedule, text, PB, "s.schedule")
    assert (e.file, e.line) == ("s.schedule", line) and words in e.reason, str(e)


def test_missing_schedule_block_is_an_error() -> None:
    lines = SCHEDULE.splitlines()
    text = "\n".join(lines[:14] + lines[-1:]) + "\n"
    e = _err(parse_schedule, text, PB, "s.schedule")
    assert "no schedule for kruhobot(s) 3" in e.reason


def test_missing_file_is_one_line(tmp_path: Path) -> None:
    e = _err(read_map, tmp_path / "nope.mapR")
    assert str(e) == f"{tmp_path / 'nope.mapR'}: no such file"


def test_schedule_of_named_agents_uses_their_positions_as_ids() -> None:
    """Scene agents named cf1, cf2 are kruhobots 1, 2 in boOX files, and read back to the same agents."""
    rm = Roadmap(np.array([[0, 0, 1.0], [1, 0, 1.0], [2, 0, 1.0]]), np.array([[0, 1], [1, 2]]))
    agents = (Agent("cf1", 0, 1, 1.0, Body.sphere(0.1), 0.1), Agent("cf2", 2, 2, 1.0, Body.sphere(0.1), 0.1))
    s = Schedule(Problem(rm, agents), ((Action(0, 1, 0.0, 1.0),), ()))
    text = format_schedule(s)
    assert "schedule [1]: {" in text and "schedule [2]: {" in text
    assert parse_schedule(text, s.problem).plans == s.plans


def test_schedule_bounds_line_round_trips_and_boox_files_have_none(tmp_path: Path) -> None:
    """The planner's proven bounds ride on a last `Makespan bounds [lower, upper]` line; boOX's own files
    (tests/data/boox) read as before, without bounds."""
    from formats.boox import MakespanBounds, parse_bounds

    pb = load_problem(DATA / "small00R.mapR", DATA / "small00R.kruR")
    real = (DATA / "small00R.smtcbsRstar.schedule").read_text()
    assert parse_bounds(real) is None
    s = parse_schedule(real, pb)
    text = format_schedule(s, lower_bound=8.0004)
    assert text.splitlines()[-1] == f"Makespan bounds [8.000, {s.makespan:.3f}]"
    assert parse_bounds(text) == MakespanBounds(8.0, float(f"{s.makespan:.3f}"))
    assert parse_schedule(text, pb).makespan == s.makespan
    with pytest.raises(InputError, match="lower <= upper"):
        parse_schedule(text.replace("Makespan bounds [8.000,", "Makespan bounds [9.500,"), pb)
