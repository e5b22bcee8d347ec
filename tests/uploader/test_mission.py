"""The hall flown pad to pad in the fast-forward simulator (`uploader.fastflight`, `Flight`'s timeline): stacked
starts and two layers of goals, judged from its run folder as `mapfly eval` judges a run (whole flight)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from analysis.verdict import judge_run
from compiler import compile_schedule
from core.bodies import separation_radii
from formats.scene import load_scene
from mapf.planning import plan
from uploader.fastflight import fly_bundle

MAPS = Path(__file__).resolve().parents[2] / "maps"
pytestmark = pytest.mark.slow  # the hall planned, compiled and flown once for the module


@pytest.fixture(scope="module")
def hall(tmp_path_factory: pytest.TempPathFactory):
    """maps/hall_3d.yaml (20 drones, ten pairs stacked at their starts and ten at their goals, 3 cm margin),
    planned (prioritized) and compiled linear (instant), flown in fast-forward on motion capture."""
    result = plan(load_scene(MAPS / "hall_3d.yaml"), "prioritized", timeout=60)
    assert result.schedule is not None
    root = tmp_path_factory.mktemp("hall")
    bundle = compile_schedule(result.schedule, mode="linear").write(root / "bundle")
    run, states, timeline = fly_bundle(bundle, run_dir=root / "run", localisation="mocap")
    return bundle, run, states, timeline


def _min_separation(states, bundle, window: np.ndarray, grow: float) -> float:
    radii = np.array([d.body_radii for d in bundle.drones])
    pos = states.pos[:, window]
    best = np.inf
    for i in range(len(radii) - 1):
        c = separation_radii(np.broadcast_to(radii[i], radii[i + 1:].shape), radii[i + 1:]) + grow
        best = min(best, float(np.linalg.norm((pos[i + 1:] - pos[i]) / c[:, None], axis=2).min()))
    return best


def test_the_hall_takes_off_and_lands_apart_with_the_margin(hall) -> None:
    """Ten pads beside the stacked drones' columns, ten landing spots beside the lower layer's: from motors on to
    the start and from the end to motors off no pair comes within its envelope grown by the 3 cm margin; every
    drone ends on its landing spot with its motors off."""
    bundle, run, states, timeline = hall
    assert run.ok and bundle.manifest.margins.margin == 0.03
    meta = json.loads((Path(run.run_dir) / "run.json").read_text())
    pads = np.array([d["pad"] for d in meta["drones"]])
    landings = np.array([d["landing"] for d in meta["drones"]])
    starts = np.array([d.start for d in bundle.drones])
    goals = np.array([d.goal for d in bundle.drones])
    assert (~np.all(np.isclose(pads[:, :2], starts[:, :2]), axis=1)).sum() == 10
    assert (~np.all(np.isclose(landings[:, :2], goals[:, :2]), axis=1)).sum() == 10
    t = states.t - timeline.t0
    assert _min_separation(states, bundle, t < 0, 0.03) >= 1.0
    assert _min_separation(states, bundle, t > bundle.duration, 0.03) >= 1.0
    assert not states.motors_on[:, -1].any()
    assert np.allclose(states.pos[:, -1], landings, atol=0.05)


def test_the_hall_run_is_judged_from_motors_on_to_motors_off(hall) -> None:
    """The run folder's pads and timeline reach the verdict: take-off and landing are in the judged span, the
    floor where the drones sit is not a crossing, and the closest pair is named with its stage."""
    run = hall[1]
    meta = json.loads((Path(run.run_dir) / "run.json").read_text())
    assert list(meta["timeline"]) == ["take-off", "move to start", "trajectory", "move to the landing spots",
                                      "landing", "down"]
    truth = judge_run(run.run_dir).truth
    assert truth is not None and truth.min_clearance >= 0  # on the floor before and after, yet no crossing
    assert truth.closest_pair is not None and truth.closest_pair.stage in meta["timeline"]
    assert truth.closest_obstacle is not None and "z min" not in truth.closest_obstacle.what
