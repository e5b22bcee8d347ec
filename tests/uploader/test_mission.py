"""The whole mission in the fast-forward simulator (`uploader.mission`): the hall's stacked starts and two layers of
goals, pad to pad, judged as `mapfly eval` judges a run (analysis.evaluate's whole-flight rule)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from analysis.evaluate import FlownTrack, evaluate_flights
from analysis.runs import missions
from compiler import compile_schedule
from core.bodies import separation_radii
from formats.bundle import read_bundle
from formats.scene import load_scene
from mapf.planning import plan
from sim.fastforward import fly
from uploader.mission import mission_commands

MAPS = Path(__file__).resolve().parents[2] / "maps"


@pytest.fixture(scope="module")
def hall(tmp_path_factory: pytest.TempPathFactory):
    """maps/hall_3d.yaml (20 drones, ten pairs stacked at their starts and ten at their goals, 3 cm margin),
    planned (prioritized) and compiled linear (instant), flown in fast-forward on motion capture."""
    result = plan(load_scene(MAPS / "hall_3d.yaml"), "prioritized", timeout=60)
    assert result.schedule is not None
    folder = compile_schedule(result.schedule, mode="linear").write(tmp_path_factory.mktemp("hall") / "b")
    bundle = read_bundle(folder)
    mission = mission_commands(bundle)
    states = fly(mission.commands, mission.initial, localisation="mocap", seed=0, duration=mission.end + 1.0)
    return bundle, mission, states


def _min_separation(states, bundle, t: np.ndarray, window: np.ndarray, grow: float) -> float:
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
    bundle, mission, states = hall
    margin = bundle.manifest.margins.margin
    assert margin == 0.03 and mission.pads.problem is None
    starts = np.array([d.start for d in bundle.drones])
    goals = np.array([d.goal for d in bundle.drones])
    assert (~np.all(np.isclose(mission.pads.pads[:, :2], starts[:, :2]), axis=1)).sum() == 10
    assert (~np.all(np.isclose(mission.pads.landings[:, :2], goals[:, :2]), axis=1)).sum() == 10
    t = states.t - mission.t0
    before, after = t < 0, t > bundle.duration
    assert _min_separation(states, bundle, t, before, margin) >= 1.0
    assert _min_separation(states, bundle, t, after, margin) >= 1.0
    assert not states.motors_on[:, -1].any()
    assert np.allclose(states.pos[:, -1], mission.pads.landings, atol=0.05)


def test_the_hall_is_judged_from_motors_on_to_motors_off(hall) -> None:
    """`evaluate_flights` on the truth with the pads and the timeline: take-off and landing are in the judged
    span, the floor where the drones sit is not a crossing, and the closest pair is named with its stage."""
    bundle, mission, states = hall
    t = states.t - mission.t0
    ms = tuple(dataclasses.replace(m, pads=np.array([p, q]))
               for m, p, q in zip(missions(bundle, "schedule"), mission.pads.pads, mission.pads.landings, strict=True))
    flights = tuple(FlownTrack(m.name, t, states.pos[i], states.vel[i]) for i, m in enumerate(ms))
    metrics = evaluate_flights(flights, ms, bundle.scene, bundle.duration, timeline=mission.timeline)
    assert metrics.min_clearance >= 0  # on the floor at t < 0 and after landing, yet no crossing
    assert metrics.closest_pair is not None and metrics.closest_pair.stage in mission.timeline
    assert list(mission.timeline) == ["take-off", "move to start", "trajectory", "move to the landing spots",
                                      "landing", "down"]
