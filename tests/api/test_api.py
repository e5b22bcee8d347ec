"""The library API end to end on the thesis scenario: load → plan → compile → fast-forward flight."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mapfly
from core.errors import InputError

MAPS = Path(__file__).resolve().parents[2] / "maps"


def test_thesis_scenario_plans_compiles_and_flies_on_its_trajectory(tmp_path: Path) -> None:
    problem = mapfly.load(scene=MAPS / "aviary_4_1b.yaml")
    planned = mapfly.plan(problem)
    assert planned.solved and planned.optimal
    bundle = mapfly.compile(planned.schedule, tmp_path / "bundle")
    assert (bundle / "manifest.json").is_file()
    flown, t_start = mapfly.simulate(bundle, noise=0.0)
    from formats.bundle import read_bundle

    b = read_bundle(bundle)
    during = (flown.t >= t_start) & (flown.t <= t_start + b.duration)
    for i, d in enumerate(b.drones):
        intended = d.trajectory.eval(flown.t[during] - t_start)[:, :3]
        error = np.linalg.norm(flown.pos[i, during] - intended, axis=1)
        assert error.mean() < 0.02, f"drone {d.name} strays {error.mean():.3f} m on average"
    # After the landing every drone is back on the floor below its goal, motors off.
    assert np.all(flown.pos[:, -1, 2] < 0.05) and not flown.motors_on[:, -1].any()


def test_boox_pair_loads_like_the_scene() -> None:
    pair = mapfly.load(map_path=MAPS / "aviary_4_1b.mapR", agents_path=MAPS / "thesis_4_1b.kruR")
    scene = mapfly.load(scene=MAPS / "aviary_4_1b.yaml")
    assert np.allclose(pair.start_positions(), scene.start_positions())
    assert np.allclose(pair.goal_positions(), scene.goal_positions())


@pytest.mark.parametrize("kwargs", [{}, {"scene": "a.yaml", "map_path": "m.mapR"}, {"map_path": "m.mapR"}])
def test_load_needs_a_scene_or_a_boox_pair(kwargs: dict[str, str]) -> None:
    with pytest.raises(InputError):
        mapfly.load(**kwargs)


def test_fly_refuses_two_drone_sources_and_a_bundle_without_uris(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not both"):
        mapfly.fly(tmp_path, ["udp://127.0.0.1:1"], sim=True)
    problem = mapfly.load(map_path=MAPS / "aviary_4_1b.mapR", agents_path=MAPS / "thesis_4_1b.kruR")  # no URIs
    bundle = mapfly.compile(mapfly.plan(problem).schedule, tmp_path / "bundle", mode="linear")
    with pytest.raises(InputError, match="drone 1 has no URI in the bundle"):
        mapfly.fly(bundle)
