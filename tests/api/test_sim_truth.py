"""A simulated run logs the truth beside the estimate, and eval judges the truth (real cflib over UDP)."""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import mapfly
from analysis.runs import load_run
from analysis.verdict import judge_run
from compiler.pipeline import CompileOptions
from mapfly.api import SimulatorLagWarning
from mapfly.cli import main
from uploader import FlightOptions

MAPS = Path(__file__).resolve().parents[2] / "maps"
pytestmark = [pytest.mark.timeout(180), pytest.mark.realtime]
QUICK = FlightOptions(takeoff_speed=0.8, land_speed=0.8, settle=0.3)  # the climb and descent twice as fast


@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    problem = mapfly.load(scene=MAPS / "foam_board_vertical.yaml")  # two drones, a 7.7 s flight
    compiled = mapfly.compile(mapfly.plan(problem).schedule, CompileOptions(mode="linear"))
    return compiled.write(tmp_path_factory.mktemp("b") / "bundle").path


@pytest.fixture
def late_once() -> Iterator[None]:
    """The simulator's process stopped 0.15 s once, a second after it started (before the take-off): a busy
    machine, and a run that has to report its lag."""
    done = threading.Event()

    def hold_up() -> None:
        while not done.wait(0.01):
            children = [p for p in multiprocessing.active_children() if p.name == "mapfly-sim" and p.pid]
            if children:
                time.sleep(1.0)
                os.kill(children[0].pid, signal.SIGSTOP)
                time.sleep(0.15)
                os.kill(children[0].pid, signal.SIGCONT)
                return

    thread = threading.Thread(target=hold_up, daemon=True)
    thread.start()
    yield
    done.set()
    thread.join()


def test_simulated_run_writes_truth_and_eval_judges_it(tmp_path: Path, bundle: Path, late_once: None,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    heard: list[tuple[str, str]] = []

    class Listener:
        """The progress a lab script gets from `fly`: each drone's status and its upload."""

        def status(self, name: str, text: str) -> None:
            heard.append((name, text))

        def upload(self, name: str, done: int, total: int) -> None:
            heard.append((name, f"upload {done}/{total}"))

    with pytest.warns(SimulatorLagWarning, match="simulator ran up to"):  # the lag is said, and recorded
        # motion capture: the scene's Loco TWR error (28.8 cm budget) crosses its 3 cm margin in truth at times,
        # which the one verdict now calls UNSAFE; the margin is below mocap's budget too, so flown anyway
        result = mapfly.fly(bundle, sim=True, run_dir=tmp_path / "run", observer=Listener(), options=QUICK,
                            sim_localisation="mocap", below_budget=True)
    assert result.ok, result.reason
    lag = json.loads((tmp_path / "run" / "run.json").read_text())["sim_lag"]
    assert lag["lagged"] and lag["worst_s"] >= 0.14 and lag["simulated_s"] > 5
    assert {("1", "landed"), ("2", "landed")} <= set(heard) and any(t.startswith("upload") for _, t in heard)
    run = load_run(tmp_path / "run")
    assert sorted(p.name for p in (tmp_path / "run" / "truth").iterdir()) == ["1.csv", "2.csv"]
    assert [f.name for f in run.truth] == [f.name for f in run.flights] == ["1", "2"]
    for est, truth in zip(run.flights, run.truth, strict=True):
        flying = (est.t >= 0) & (est.t <= run.bundle.duration)
        gap = np.linalg.norm(est.position[flying] - truth.at(est.t[flying]), axis=1)
        assert 0.002 < gap.mean() < 0.15  # a Loco estimate: centimetres off the truth, not equal, not lost
    judged = judge_run(tmp_path / "run")
    assert judged.truth is not None and judged.verdict.judged == "truth"
    assert judged.verdict.safe == judged.truth.safe  # the plan has no margin: LPS may push the truth across
    if not judged.verdict.safe:
        assert judged.verdict.crossings[0].source == "truth" and judged.verdict.crossings[0].counts
    assert main(["eval", str(tmp_path / "run"), "--json"]) == (0 if judged.verdict.safe else 1)
    out = json.loads(capsys.readouterr().out)["runs"][0]
    assert out["verdict"]["judged"] == "truth"
    assert out["flagged"].startswith("flagged: the simulator ran up to")  # eval does not pass it off as the drone's
    assert out["truth"]["min_separation"] == pytest.approx(judged.truth.min_separation, abs=1e-6)


def test_go_sim_writes_the_truth_too(tmp_path: Path, bundle: Path, late_once: None,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    """… and reports the simulator's lag: one warning line, in its --json and in run.json."""
    assert main(["go", str(bundle), "--sim", "--sim-noise", "0", "--json", "--run-dir", str(tmp_path / "run"),
                 "--below-budget"]) == 0
    captured = capsys.readouterr()
    warned = [ln for ln in captured.err.splitlines() if "warning" in ln and "error budget" not in ln]
    assert len(warned) == 1 and warned[0].startswith("warning: the simulator ran up to")
    assert json.loads(captured.out)["sim_lag"]["lagged"]
    assert json.loads((tmp_path / "run" / "run.json").read_text())["sim_lag"]["worst_s"] >= 0.14
    run = load_run(tmp_path / "run")
    assert [f.name for f in run.truth] == ["1", "2"]
    for est, truth in zip(run.flights, run.truth, strict=True):  # ideal drones: the estimate is the truth
        flying = (est.t >= 0) & (est.t <= run.bundle.duration)
        assert np.abs(est.position[flying] - truth.at(est.t[flying])).max() < 0.02


def test_the_simulators_links_map_its_data_by_its_own_epoch(bundle: Path) -> None:
    """`go --sim` and `fly(sim=True)` fly on links whose drone clock is the simulator's (its epoch, from its child
    process): PC time = epoch + drone time, not an offset estimated from arrivals that may all be late."""
    from formats.bundle import read_bundle
    from uploader.simlink import simulate

    with simulate(read_bundle(bundle), process=True) as drones:
        _, wall, _ = drones.swarm.load()
        assert abs(drones.swarm.epoch + wall - time.monotonic()) < 0.5  # the child's t = 0, on this clock
        link = drones.link_factory(drones.uris[0], 1.0)
        assert link.clock.to_pc(1500, time.monotonic() + 9.0) == pytest.approx(drones.swarm.epoch + 1.5)
