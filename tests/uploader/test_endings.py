"""How flights end, against the simulator over cflib/UDP: endings that tell the truth, SIGHUP on the abort path."""

from __future__ import annotations

import dataclasses
import threading
import time
from pathlib import Path

import pytest
from test_fly import QUICK, _log

from formats.bundle import read_bundle
from sim.server import SimSwarm, find_free_base_port
from uploader import fly
from uploader.endings import LANDED_Z
from uploader.simlink import floor_positions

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
