"""YAML scenes: everything the model holds, defaults, snapping, round trips, and errors on the right line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _mapf_strategies import bodies, roadmaps
from hypothesis import given, settings
from hypothesis import strategies as st

from core.errorbudget import DEFAULT_POSITIONING, budget, default_margin
from core.errors import InputError
from core.model import CRAZYFLIE_BODY, CRAZYFLIE_OBSTACLE_RADIUS, Agent, Box, Limits, Problem, Roadmap, Scene
from formats.scene import DEFAULT_SPEED, dump_scene, format_scene, load_scene, parse_scene

DATA = Path(__file__).resolve().parents[1] / "data" / "boox"

INLINE = """\
name: two rooms
arena: {lo: [0, 0, 0], hi: [3, 2, 2]}
obstacles:
  - {lo: [1.4, 0, 0], hi: [1.6, 1.2, 2]}
  - {center: [2.5, 1.5, 0.25], size: [0.2, 0.2, 0.5]}
roadmap:
  vertices: [[0.5, 0.5, 1], [0.5, 1.6, 1], [2.5, 1.6, 1], [2.5, 0.5, 1]]
  edges: [[0, 1], [1, 2], [2, 3]]
limits: {vmax: 0.8, amax: 1.5}
defaults: {speed: 0.3, body: {ellipsoid: [0.1, 0.1, 0.25]}}
agents:
  - {name: cf1, start: 0, goal: [2.5, 0.505, 1.0], uri: "radio://0/80/2M/E7E7E7E701"}
  - {name: cf2, start: 3, goal: 0, speed: 0.5, body: {radius: 0.2}}
"""


def test_inline_scene_holds_everything() -> None:
    p = parse_scene(INLINE, "s.yaml")
    assert p.scene is not None and p.scene.name == "two rooms"
    np.testing.assert_array_equal(p.scene.arena.hi, [3, 2, 2])
    np.testing.assert_allclose(p.scene.obstacles[1].lo, [2.4, 1.4, 0.0])
    assert p.limits == Limits(0.8, 1.5)
    a, b = p.agents
    assert (a.name, a.start, a.goal, a.speed, a.uri) == ("cf1", 0, 3, 0.3, "radio://0/80/2M/E7E7E7E701")
    assert a.body.radii.tolist() == [0.1, 0.1, 0.25] and a.obstacle_radius == CRAZYFLIE_OBSTACLE_RADIUS
    assert (b.speed, b.obstacle_radius, b.uri) == (0.5, 0.2, None) and b.body.is_sphere


def test_defaults_are_crazyflies() -> None:
    p = parse_scene("roadmap: {vertices: [[0, 0, 1], [1, 0, 1]], edges: [[0, 1]]}\nagents: [{start: 0, goal: 1}]\n")
    a = p.agents[0]
    assert p.scene is None and p.limits is None
    assert (a.name, a.speed, a.obstacle_radius) == ("1", DEFAULT_SPEED, CRAZYFLIE_OBSTACLE_RADIUS)
    assert a.body is CRAZYFLIE_BODY


def test_boox_files_relative_to_the_scene(tmp_path: Path) -> None:
    (tmp_path / "m.mapR").write_text((DATA / "grid_4x4.mapR").read_text())
    (tmp_path / "a.kruR").write_text((DATA / "grid_4x4_k4.kruR").read_text())
    (tmp_path / "s.yaml").write_text("roadmap: {mapR: m.mapR, z: 0.8}\nagents_file: a.kruR\n")
    p = load_scene(tmp_path / "s.yaml")
    assert p.roadmap.positions[:, 2].tolist() == [0.8] * 16
    assert [a.name for a in p.agents] == ["1", "2", "3", "4"] and p.agents[0].body.radii[0] == 0.1


def test_lattice_scene_uses_the_widest_agent() -> None:
    text = """\
arena: {size: [2, 2, 1]}
obstacles: [{center: [1, 1, 0.5], size: [0.4, 0.4, 1]}]
roadmap: {lattice: {spacing: 0.5, connectivity: 26, heights: [0.5]}}
defaults: {margin: 0}
agents:
  - {start: [0.25, 0.25, 0.5], goal: [1.75, 1.75, 0.5], body: {radius: 0.25}}
  - {start: [1.75, 0.25, 0.5], goal: [0.25, 1.75, 0.5], body: {radius: 0.1}}
"""
    p = parse_scene(text)
    assert p.scene is not None and p.margin == 0
    assert np.all(p.scene.clearance(p.roadmap.positions) >= 0.25 - 1e-9)
    assert p.roadmap.n_vertices == 12  # 4 × 4 minus the 4 around the pillar


SCENE = """\
arena: {size: [2, 2, 1.5]}
roadmap: {lattice: {spacing: 0.5, connectivity: 6, heights: [0.75]}}
limits: {vmax: 0.5, amax: 1.0}
agents:
  - {start: {near: [0.5, 0.5, 0.75]}, goal: {near: [1.5, 1.5, 0.75]}}
"""


@pytest.mark.parametrize("system", ["mocap", "lighthouse", "lps-twr", "lps-tdoa"])
def test_a_scene_names_its_positioning_system_and_its_margin_defaults_to_that_budget(system: str) -> None:
    p = parse_scene(f"localisation: {system}\n" + SCENE)
    assert p.localisation == system
    assert p.margin == default_margin(system, 0.5, 1.0) == budget(system, 1.0, 1.0).total  # at the scene's limits
    assert parse_scene(format_scene(p)).localisation == system  # written back
    assert parse_scene(f"localisation: {system}\n" + SCENE.replace("agents:", "defaults: {margin: 0.01}\nagents:")
                       ).margin == 0.01  # a margin the scene states is its own


def test_a_scene_without_localisation_flies_the_default_and_a_wrong_one_names_the_line() -> None:
    assert parse_scene(SCENE).localisation == DEFAULT_POSITIONING == "mocap"
    with pytest.raises(InputError, match=r"<string>:2: localisation: expected one of mocap, lighthouse, lps-twr, "
                                         r"lps-tdoa, got 'vicon'"):
        parse_scene("name: s\nlocalisation: vicon\n" + SCENE)


def test_a_scene_margin_keeps_the_lattice_and_the_ends_clear_by_it() -> None:
    text = """\
arena: {size: [2, 2, 1]}
roadmap: {lattice: {spacing: 0.5, connectivity: 6, heights: [0.5]}}
defaults: {obstacle_radius: 0.2, margin: 0.05}
agents:
  - {start: {near: [0.2, 0.2, 0.5]}, goal: {near: [1.8, 1.8, 0.5]}}
"""
    p = parse_scene(text)
    assert p.margin == 0.05
    assert np.all(p.scene.clearance(p.roadmap.positions) >= 0.25 - 1e-9)
    assert parse_scene(text.replace("defaults: {obstacle_radius: 0.2, margin: 0.05}",
                                    "defaults: {obstacle_radius: 0.2}")).margin == default_margin("mocap", 1.0, 2.0)
    for bad in ("-0.1", ".nan"):
        with pytest.raises(InputError, match=r"<string>:3: defaults margin"):
            parse_scene(text.replace("margin: 0.05", f"margin: {bad}"))


def _error(text: str) -> InputError:
    with pytest.raises(InputError) as info:
        parse_scene(text, "s.yaml")
    assert info.value.file == "s.yaml"
    return info.value


@pytest.mark.parametrize(
    ("old", "new", "line", "words"),
    [
        ("limits: {vmax", "limits: {vmax: 0.8, vmax", 9, "given twice"),
        ("limits:", "limit:", 9, "unknown key 'limit'"),
        ("hi: [3, 2, 2]", "hi: [3, 2]", 2, "expected a list of 3 numbers"),
        ("hi: [3, 2, 2]", "hi: [3, 0, 2]", 2, "expected lo < hi"),
        ("speed: 0.3", "speed: -1", 10, "positive number"),
        ("speed: 0.5", "speed: fast", 13, "positive number"),
        ("goal: 0,", "goal: 9,", 13, "unknown vertex 9"),
        ("goal: [2.5, 0.505, 1.0]", "goal: [2.5, 0.6, 1.0]", 12, "no vertex within 0.01 m"),
        ("goal: 0,", "goal: 3,", 13, "goal vertex 3 is also the goal of agent cf1"),
        ("name: cf2", "name: cf1", 13, "used twice"),
        ("[2, 3]]", "[2, 9]]", 8, "two different vertices in 0..3"),
        ("[1, 2], ", "[0, 2], ", 7, "edge(s), e.g. {0,2}, pass within"),
        ("body: {radius: 0.2}", "body: {radius: 0.2, ellipsoid: [1, 1, 1]}", 13, "expected 'crazyflie'"),
        ("  - {name: cf1", "  - {nam: cf1", 12, "unknown key 'nam'"),
        ("agents:", "agents_file: x.kruR\nagents:", 1, "exactly one of 'agents' or 'agents_file'"),
        ("roadmap:\n", "roadmap:\n  mapR: x.mapR\n", 7, "exactly one of"),
        ("limits: {vmax: 0.8, amax: 1.5}", "limits: {vmax: 0.8, amax: [1.5}", 9, "not valid YAML"),
    ],
)
def test_errors_name_the_line(old: str, new: str, line: int, words: str) -> None:
    assert old in INLINE
    e = _error(INLINE.replace(old, new, 1))
    assert e.line == line and words in e.reason, str(e)


def test_more_errors() -> None:
    assert "empty scene file" in _error("").reason
    e = _error("roadmap: {lattice: {spacing: 0.5}}\nagents: []\n")
    assert "needs the scene's 'arena'" in e.reason and e.line == 1
    with pytest.raises(InputError, match=r"missing\.mapR: no such file"):
        parse_scene("arena: {size: [1, 1, 1]}\nroadmap: {mapR: missing.mapR}\nagents: []\n", "s.yaml")
    # An edgeless vertex may sit in an obstacle (the thesis' way), but not an agent's goal.
    text = INLINE.replace("[2.5, 0.5, 1]]", "[2.5, 0.5, 1], [1.5, 0.5, 1]]")
    text = text.replace("goal: [2.5, 0.505, 1.0]", "goal: 4")
    e = _error(text)
    assert e.line == 12 and "goal vertex 4 is within its obstacle radius" in e.reason
    assert parse_scene(text.replace("goal: 4", "goal: 3")).roadmap.n_vertices == 5


@st.composite
def problems(draw: st.DrawFn) -> Problem:
    rm = draw(roadmaps(max_vertices=6))
    k = draw(st.integers(0, rm.n_vertices))
    starts = draw(st.permutations(range(rm.n_vertices)))[:k]
    goals = draw(st.permutations(range(rm.n_vertices)))[:k]
    agents = tuple(
        Agent(f"a{i}", starts[i], goals[i], draw(st.floats(0.01, 5.0)), draw(bodies), draw(st.floats(0.0, 0.5)),
              draw(st.none() | st.just(f"radio://0/80/2M/E7E7E7E7{i:02X}")))
        for i in range(k)
    )
    limits = draw(st.none() | st.builds(Limits, st.floats(0.1, 5.0), st.floats(0.1, 5.0)))
    return Problem(rm, agents, None, limits)


@settings(max_examples=60, deadline=None)
@given(problems())
def test_format_then_parse_round_trip(p: Problem) -> None:
    q = parse_scene(format_scene(p))
    np.testing.assert_array_equal(q.roadmap.positions, p.roadmap.positions)
    np.testing.assert_array_equal(q.roadmap.edges, p.roadmap.edges)
    assert q.limits == p.limits
    for a, b in zip(p.agents, q.agents, strict=True):
        assert (a.name, a.start, a.goal, a.speed, a.obstacle_radius, a.uri) == (
            b.name, b.start, b.goal, b.speed, b.obstacle_radius, b.uri)
        np.testing.assert_array_equal(a.body.radii, b.body.radii)


def test_dump_scene_keeps_arena_and_obstacles(tmp_path: Path) -> None:
    p = parse_scene(INLINE)
    dump_scene(p, tmp_path / "out.yaml")
    q = load_scene(tmp_path / "out.yaml")
    assert q.scene is not None and p.scene is not None and q.scene.name == "two rooms"
    for b1, b2 in zip(p.scene.obstacles, q.scene.obstacles, strict=True):
        np.testing.assert_array_equal(b1.lo, b2.lo)
        np.testing.assert_array_equal(b1.hi, b2.hi)
    assert [a.goal for a in q.agents] == [3, 0]


def test_scene_without_obstacles_or_agents_round_trips() -> None:
    rm = Roadmap(np.array([[0, 0, 1.0], [1, 0, 1.0]]), np.array([[0, 1]]))
    p = Problem(rm, (), Scene(Box([-1, -1, 0], [2, 1, 2]), (), "bare"))
    q = parse_scene(format_scene(p))
    assert q.scene is not None and q.scene.obstacles == () and q.scene.name == "bare" and q.agents == ()
    np.testing.assert_array_equal(q.scene.arena.lo, [-1, -1, 0])
