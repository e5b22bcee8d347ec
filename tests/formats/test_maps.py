"""Every file in maps/ loads, every agent can reach its goal, and the thesis' schedule validates on its scene."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from core.model import CRAZYFLIE_BODY, Problem
from formats.boox import load_problem, read_map, read_schedule
from formats.scene import load_scene
from mapf.validate import validate

MAPS = Path(__file__).resolve().parents[2] / "maps"
SCENES = sorted(MAPS.glob("*.yaml"))


def _components(problem: Problem) -> np.ndarray:
    rm = problem.roadmap
    e = rm.edges
    graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(rm.n_vertices,) * 2)
    return connected_components(graph, directed=False)[1]


def test_maps_folder_has_the_promised_scenes() -> None:
    names = {p.stem for p in SCENES}
    assert {"aviary_4_1b", "foam_board_horizontal", "foam_board_vertical", "aviary_3d", "hall_3d"} <= names


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.name)
def test_scene_loads_and_every_goal_is_reachable(path: Path) -> None:
    p = load_scene(path)
    assert p.scene is not None and p.n_agents >= 2
    comp = _components(p)
    for a in p.agents:
        assert comp[a.start] == comp[a.goal], f"agent {a.name} cannot reach its goal"
    assert len({a.start for a in p.agents}) == p.n_agents and len({a.goal for a in p.agents}) == p.n_agents


@pytest.mark.parametrize("path", sorted(MAPS.glob("**/*.mapR")), ids=lambda p: p.name)
def test_boox_maps_load(path: Path) -> None:
    assert read_map(path).n_vertices > 0


@pytest.mark.parametrize("path", sorted((MAPS / "empty-16-16").glob("*.kruR")), ids=lambda p: p.name)
def test_benchmark_agents_load(path: Path) -> None:
    p = load_problem(MAPS / "empty-16-16" / "map_empty-16-16-random_n3.mapR", path)
    assert p.n_agents == int(path.stem.split("_k")[1]) and p.roadmap.n_vertices == 256


@pytest.mark.parametrize("source", ["scene", "boox"])
def test_thesis_schedule_validates(source: str) -> None:
    if source == "scene":
        p = load_scene(MAPS / "aviary_4_1b.yaml")
    else:
        p = load_problem(MAPS / "aviary_4_1b.mapR", MAPS / "thesis_4_1b.kruR")
    assert [(a.start, a.goal, a.speed, a.body.radii[0]) for a in p.agents] == [(0, 7, 0.2, 0.2), (1, 6, 0.2, 0.2)]
    result = validate(read_schedule(MAPS / "thesis_4_1b.schedule", p))
    assert result.valid and result.makespan == pytest.approx(16.414)


def test_3d_missions_fly_crazyflies() -> None:
    for name, n in (("aviary_3d", 6), ("aviary_3d_8", 8), ("hall_3d", 20)):
        p = load_scene(MAPS / f"{name}.yaml")
        assert p.n_agents == n
        assert all(a.body is CRAZYFLIE_BODY and a.obstacle_radius == 0.15 for a in p.agents)
        assert len(set(p.roadmap.positions[:, 2].round(6))) > 1  # truly 3D


def test_vertical_board_is_passed_under_or_over_only() -> None:
    p = load_scene(MAPS / "foam_board_vertical.yaml")
    pos = p.roadmap.positions
    a, b = pos[p.roadmap.edges[:, 0]], pos[p.roadmap.edges[:, 1]]
    crossing = (np.minimum(a[:, 1], b[:, 1]) < 0.9) & (np.maximum(a[:, 1], b[:, 1]) > 0.9)
    z = np.maximum(a[crossing, 2], b[crossing, 2]), np.minimum(a[crossing, 2], b[crossing, 2])
    assert crossing.any()
    assert np.all((z[0] < 0.5) | (z[1] > 1.5))
    assert np.any(z[0] < 0.5) and np.any(z[1] > 1.5)
