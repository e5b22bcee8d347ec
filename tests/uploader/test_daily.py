"""The daily commands against the simulator over cflib/UDP: status, land from another terminal, the hover test."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from formats.bundle import read_bundle
from mapfly import exitcodes
from mapfly.cli import main
from sim.faults import Faults
from sim.server import SimSwarm, find_free_base_port
from uploader import FlightOptions, fly
from uploader.simlink import simulate

pytestmark = pytest.mark.realtime


def test_status_reports_battery_estimate_firmware_and_memory(bundles, capsys) -> None:
    bundle = read_bundle(bundles["thesis4"])
    with simulate(bundle, faults=Faults(vbat={3: 3.5})) as sim:
        time.sleep(1.0)  # switched on a while ago: the estimates have settled
        code = main(["status", str(bundles["thesis4"]), "--uris", *sim.uris, "--json"])
        truth = sim.swarm.snapshot().pos
    out = json.loads(capsys.readouterr().out)
    assert code == exitcodes.PREFLIGHT_FAILED and not out["ok"]
    drones = out["drones"]
    assert [d["name"] for d in drones] == ["1", "2", "3", "4"] and all(d["ok"] for d in drones)
    assert [round(d["battery_v"], 2) for d in drones] == [4.15, 4.15, 4.15, 3.5]
    for d, p in zip(drones, truth, strict=True):
        assert np.linalg.norm(np.array(d["position"]) - p) < 0.2 and d["settled"]  # Loco: a few cm
        assert d["firmware"] == {"firmware.revision0": "20823"}
    assert [d["trajectory_memory_free"] for d in drones] == [4096 - len(d.data) for d in bundle.drones]
    code = main(["status", "--uris", "udp://127.0.0.1:9", "--json"])
    dead = json.loads(capsys.readouterr().out)["drones"][0]
    assert code == exitcodes.PREFLIGHT_FAILED and not dead["ok"] and dead["error"]


def test_land_from_another_terminal_brings_a_flight_down(bundles, tmp_path, capsys) -> None:
    bundle = read_bundle(bundles["thesis4"])
    options = FlightOptions(takeoff_speed=0.8, land_speed=0.8, settle=0.3)
    with simulate(bundle, noise=0.0) as sim:
        results = []
        flying = threading.Thread(target=lambda: results.append(
            fly(bundles["thesis4"], sim.uris, options, run_dir=tmp_path / "run")), daemon=True)
        flying.start()
        deadline = time.monotonic() + 30
        while not (sim.swarm.snapshot().pos[:, 2] > 0.3).all():
            assert time.monotonic() < deadline and flying.is_alive()
            time.sleep(0.05)
        began = time.monotonic()
        code = main(["land", "--uris", *sim.uris, "--duration", "2", "--json"])
        assert time.monotonic() - began < 1.0  # no TOC download
        out = json.loads(capsys.readouterr().out)
        assert code == exitcodes.OK and all(d["sent"] for d in out["drones"])
        time.sleep(2.5)
        snap = sim.swarm.snapshot()
        assert (snap.pos[:, 2] < 0.1).all(), snap.pos  # down within the landing's 2 s
        flying.join(20)
    assert results and not results[0].ok and results[0].stage == "flight"  # the flight saw it and landed the rest


def test_hover_reports_each_drones_error_and_refuses_drones_too_close(capsys) -> None:
    code = main(["hover", "--sim", "2", "--time", "1.5", "--mocap", "sim", "--max-error", "0.0001", "--json"])
    out = json.loads(capsys.readouterr().out)
    for d in out["drones"]:  # every drone hovered and landed, its error measured ...
        assert d["outcome"] == "ok" and d["mean_error"] < 0.02 and d["true_mean_error"] < 0.02
        assert d["hover_point"][2] == 0.5
    assert code == exitcodes.INVALID and not out["ok"]  # ... but above the (absurdly tight) limit asked
    assert "mean hover error" in out["reason"] and "above --max-error 0.0001 m" in out["reason"]
    close = np.array([[0.0, 0.0, 0.0], [0.15, 0.0, 0.0]])
    with SimSwarm(positions=close, base_port=find_free_base_port(2), noise=0.0) as sim:
        code = main(["hover", "--uris", *sim.uris, "--json"])
        assert not sim.snapshot().motors_on.any()
    out = json.loads(capsys.readouterr().out)
    assert code == exitcodes.PREFLIGHT_FAILED
    assert "take-off not safe: drones 1 and 2 sit 0.15 m apart, their columns overlap" in out["reason"]
