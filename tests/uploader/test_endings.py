"""How flights end, against the simulator over cflib/UDP: endings that tell the truth, SIGHUP on the abort path."""

from __future__ import annotations

import dataclasses
import itertools
import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from test_fly import QUICK, _log

from core.bodies import separation_radii
from formats.bundle import read_bundle
from mapfly import exitcodes
from mapfly.cli import main
from sim.faults import Faults
from sim.server import SimSwarm, find_free_base_port
from uploader import fly
from uploader.endings import LANDED_Z
from uploader.simlink import floor_positions, simulate

pytestmark = pytest.mark.realtime


def _stop_when_flying(swarm: SimSwarm, log: Path, at: float) -> threading.Thread:
    """A thread that stops the whole simulator once `log` has a row `at` s into the trajectory."""

    def run() -> None:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if log.exists() and (rows := log.read_text().splitlines()[1:]) and float(rows[-1].split(",")[0]) > at:
                swarm.stop()
                return
            time.sleep(0.05)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def test_a_simulator_killed_mid_flight_leaves_every_drone_not_confirmed_down(bundles, tmp_path) -> None:
    """The simulator dies 1 s into the trajectories: no drone is 'landed early'; each ends 'not confirmed down'
    with the height and time it was last seen, which match its log, and the run says so."""
    bundle = read_bundle(bundles["thesis4"])
    run_dir = tmp_path / "run"
    with SimSwarm(positions=floor_positions(bundle), base_port=find_free_base_port(4), noise=0.0) as swarm:
        killer = _stop_when_flying(swarm, run_dir / "1.csv", 1.0)
        result = fly(bundles["thesis4"], swarm.uris, dataclasses.replace(QUICK, reach_time=1.0), run_dir=run_dir)
        killer.join(5)
    assert not result.ok and result.stage == "flight"
    assert result.not_down == ["1", "2", "3", "4"]
    assert result.reason is not None and "4 drone(s) not confirmed down" in result.reason
    for d in result.drones:
        assert d.outcome == "not confirmed down" and d.ending is not None
        last = _log(run_dir / d.name.join(("", ".csv")))[-1]
        assert last[3] > LANDED_Z
        assert d.ending == f"not confirmed down (last seen at z = {last[3]:.2f} m, t = {last[0]:.2f} s)"
    assert result.aborted_at is not None and 0 < result.aborted_at < bundle.duration


def test_a_drone_deaf_to_land_gets_land_again_keeps_its_motors_and_is_reported_up(bundles, tmp_path, capsys
                                                                                  ) -> None:
    """The simulator drops every land command to drone 2 (both of `go`'s are lost): `go` sends land again, never
    cuts its motors at height, reports it `not confirmed down (last seen at z = …)` and exits 8; the others land."""
    bundle = read_bundle(bundles["thesis4"])
    run_dir = tmp_path / "run"
    with simulate(bundle, noise=0.0, faults=Faults(lose_land=frozenset({1}))) as sim:
        code = main(["go", str(bundles["thesis4"]), "--uris", *sim.uris, "--json", "--run-dir", str(run_dir),
                     "--reach-time", "1"])
        snap = sim.swarm.snapshot()
        lost = [list(t) for t in sim.swarm.lost_lands]
        started = sim.swarm.swarm.planners[1].trajectory_started  # the server's clock at the synchronised start
    out = json.loads(capsys.readouterr().out)
    assert code == exitcodes.NOT_DOWN
    assert not lost[0] and not lost[2] and not lost[3]  # the fault hit drone 2 only
    down = json.loads((run_dir / "run.json").read_text())["timeline"]["down"]  # s since the start: go gave up
    assert sum(t - started <= down for t in lost[1]) >= 2  # go sent land again (the watchdog's come after)
    assert snap.motors_on[1] and snap.pos[1, 2] > 0.3  # hovering, never cut in the air
    assert not any(snap.motors_on[[0, 2, 3]]) and snap.pos[[0, 2, 3], 2].max() < LANDED_Z
    assert out["ok"] is False and out["not_confirmed_down"] == ["2"]
    ending = out["drones"][1]["ending"]
    assert out["drones"][1]["outcome"] == "not confirmed down"
    assert ending.startswith("not confirmed down (last seen at z = ")
    assert abs(float(ending.split("z = ")[1].split(" m")[0]) - snap.pos[1, 2]) < 0.1  # the height it hovers at
    assert all(out["drones"][i]["ending"].startswith("landed (z = ") for i in (0, 2, 3))
    assert "not confirmed down" in out["reason"]


def test_a_drone_lost_during_take_off_flies_on_board_and_the_others_land_clear_of_it(bundles, tmp_path) -> None:
    """Drone 2 goes silent 0.6 s into the take-off (and flies on as it was told): the others fly the take-off's
    verified contingency down onto their pads, clear of it (the truth, bodies never closer than touching); `go`
    keeps trying to land it and reports it not confirmed down, hovering on board."""
    bundle = read_bundle(bundles["thesis4"])
    silence: dict[int, float] = {}
    with simulate(bundle, noise=0.0, faults=Faults(silence=silence)) as sim:

        def silence_after_take_off() -> None:
            while not sim.swarm.snapshot().motors_on.any() and not sim.swarm.wait(0.01):
                pass
            silence[1] = sim.swarm.snapshot().t + 0.6

        threading.Thread(target=silence_after_take_off, daemon=True).start()
        result = fly(bundles["thesis4"], sim.uris, QUICK, run_dir=tmp_path / "run")
        snap, truth = sim.swarm.snapshot(), sim.swarm.truth()
    assert not result.ok and result.not_down == ["2"]
    lost = result.drones[1]
    assert lost.outcome == "not confirmed down" and lost.ending is not None
    assert lost.ending.startswith("not confirmed down (last seen at z = ")
    assert "trajectory" not in result.timeline  # aborted before the trajectories (however late this machine runs)
    assert snap.motors_on[1] and snap.pos[1, 2] > 0.3  # flying on board, never cut
    for i in (0, 2, 3):
        d = result.drones[i]
        assert d.ending is not None and d.ending.startswith("landed (z = ") and d.pad is not None
        assert not snap.motors_on[i] and np.linalg.norm(snap.pos[i, :2] - np.array(d.pad[:2])) < 0.05  # its pad
    radii = np.array([d.body_radii for d in bundle.drones], float)
    for a, b in itertools.combinations(range(len(radii)), 2):
        gap = (truth.pos[a] - truth.pos[b]) / separation_radii(radii[a], radii[b])
        assert np.linalg.norm(gap, axis=1).min() >= 1.0, (a, b)
