"""Aborts fly the bundle's verified contingency: a few instants of benchmarks/abort_sweep.py, judged on the
simulator's truth from motors on to motors off (fast-forward), and one Ctrl-C-style abort over cflib/UDP."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest

from analysis.runs import load_run
from compiler import compile_schedule
from formats.bundle import Bundle, read_bundle
from formats.scene import load_scene
from mapf.planning import plan
from mapfly.truth import write_truth
from uploader import contingency
from uploader.fastflight import fly_bundle
from uploader.flight import INTERRUPTED, Flight, FlightOptions, Stage
from uploader.run import record
from uploader.runlog import RunFolder
from uploader.simlink import simulate

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def aviary(aviary_margin: Bundle) -> Bundle:
    """maps/aviary_3d_margin.yaml, where drones pass one above the other (the scene of issue 21)."""
    return aviary_margin


def _truth(run_dir: str | Path, aborted_at: float) -> tuple[float, float]:
    """Min separation (1 = touching) and clearance (m) of the true states from motors on to motors off."""
    run = load_run(run_dir)
    run = dataclasses.replace(run, meta={**run.meta, "aborted_at": max(aborted_at, 1e-3)})  # judge all of it
    m = run.evaluate(truth=True)
    return m.min_separation, m.min_clearance


@pytest.mark.parametrize("abort_at", [3.95, -2.0, 6.5])  # the instant; moving to start; near the end
def test_an_abort_lands_every_drone_apart_and_clear_of_the_boxes(aviary, abort_at, tmp_path) -> None:
    result, states, _ = fly_bundle(aviary, run_dir=tmp_path / "run", localisation="mocap", abort_at=abort_at)
    assert result.stage is Stage.INTERRUPTED and result.aborted_at == abort_at
    assert all(d.outcome == INTERRUPTED for d in result.drones)
    assert np.all(states.pos[:, -1, 2] < 0.1) and not states.motors_on[:, -1].any()
    separation, clearance = _truth(tmp_path / "run", abort_at)
    assert separation >= 1.0 and clearance >= 0.0, (separation, clearance)


TWO_LAYERS = (ROOT / "tests" / "compiler" / "test_contingency.py").read_text().split('TWO_LAYERS = """')[1] \
    .split('"""')[0]


@pytest.mark.realtime
def test_ctrl_c_over_cflib_brakes_and_lands_the_stacked_drones_apart(tmp_path) -> None:
    """Two drones stacked 0.9 m apart, aborted mid-trajectory through `Flight.abort` over cflib/UDP: the upper one
    moves aside before landing (straight down it landed on the lower one)."""
    (tmp_path / "two.yaml").write_text(TWO_LAYERS)
    result = plan(load_scene(tmp_path / "two.yaml"))
    assert result.schedule is not None
    path = compile_schedule(result.schedule).write(tmp_path / "bundle").path
    bundle = read_bundle(path)
    run = RunFolder.create(tmp_path / "run", path)
    options = FlightOptions(takeoff_speed=0.8, settle=0.3, log_rate=50)
    with simulate(bundle, noise=0.0, localisation="mocap") as sim:
        flight = Flight(bundle, sim.uris, options, run=run)
        with flight:
            flight.connect()
            flight.preflight()
            flight.upload()
            flight.takeoff()
            flight.move_to_start()
            flight.start()
            assert flight.t0 is not None
            while time.monotonic() < flight.t0 + 0.9:  # mid-way, the two still one above the other
                time.sleep(0.01)
            flight.abort({}, INTERRUPTED)
        snap = sim.swarm.snapshot()
        truth = sim.swarm.truth()
        assert not any(snap.motors_on) and np.all(snap.pos[:, 2] < 0.1)
        gap = np.linalg.norm(snap.pos[0, :2] - snap.pos[1, :2])
        assert gap >= 0.24, gap  # side by side on the floor, not one on the other
    out = flight.result(Stage.INTERRUPTED, "interrupted")
    record(run, bundle, out)
    assert write_truth(run.path, [d.name for d in bundle.drones], truth, out.started_at) == 2
    separation, _ = _truth(tmp_path / "run", out.aborted_at or 0.0)
    assert separation >= 1.0, separation


def test_an_abort_flies_the_next_instant_and_with_a_drone_lost_the_last(aviary) -> None:
    c = aviary.manifest.contingency
    assert c is not None
    k = contingency.instant(c, 1.01, lost=False)
    assert c.times[k] >= 1.01 + contingency.LEAD and (k == 0 or c.times[k - 1] < 1.01 + contingency.LEAD)
    assert contingency.instant(c, 1.01, lost=True) == c.n_instants - 1  # the others fly on with it to the end
    brakes = [m for m in contingency.moves(c, k) if m.what == "braking"]
    assert [m.drone for m in brakes] == list(range(len(aviary.drones))) and {m.at for m in brakes} == {c.times[k]}
    held = contingency.moves(c, k, hover=2.0)
    later = [m.at for m in held if m.what != "braking"]
    assert all(t == pytest.approx(c.times[k] + c.brake[k] + c.settle + 2.0) for t in later)
    assert contingency.landing_at(c, k, 2.0) == pytest.approx(contingency.landing_at(c, k) + 2.0)
