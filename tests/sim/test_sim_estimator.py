"""The simulated Kalman filter and its localisation presets, calibrated against published hover figures."""

from __future__ import annotations

import _sim_figure8 as figure8
import numpy as np
import pytest

from core.errors import InputError
from sim.commands import DefineTrajectory, Land, StartTrajectory, Takeoff
from sim.fastforward import fly
from sim.localisation import PRESETS, Measures, anchors_around, preset

pytestmark = pytest.mark.timeout(120)

STARTS = [[x, y, 0.0] for x in (0.0, 1.5, 3.0) for y in (0.0, 1.5)]


def _hover(localisation: str, seed: int = 3):
    """Six drones take off to 1 m and hover 10 s (as the thesis logged, §5.1); the hover part of the flight."""
    flown = fly([[Takeoff(0.0, 1.0, 1.5)]] * len(STARTS), STARTS, localisation=localisation, seed=seed,
                duration=12.0)
    hover = flown.t >= 2.0
    return flown.est_pos[:, hover], flown.pos[:, hover], flown.sp_pos[:, hover], flown


def _avg(estimate: np.ndarray) -> np.ndarray:
    """Per drone, the seed's AVG: mean distance of the logged estimate from its centre over the hover."""
    return np.linalg.norm(estimate - estimate.mean(axis=1, keepdims=True), axis=2).mean(axis=1)


def test_loco_twr_hover_matches_the_seeds_measurements_and_is_seeded() -> None:
    estimate, _, _, flown = _hover("lps-twr")
    avg = _avg(estimate)
    assert 0.031 <= avg.mean() <= 0.041  # thesis §5.1: AVG 3.1–4.1 cm
    assert np.all((avg > 0.025) & (avg < 0.05))
    again = fly([[Takeoff(0.0, 1.0, 1.5)]] * len(STARTS), STARTS, localisation="lps-twr", seed=3, duration=12.0)
    np.testing.assert_array_equal(again.est_pos, flown.est_pos)
    other = fly([[Takeoff(0.0, 1.0, 1.5)]] * len(STARTS), STARTS, localisation="lps-twr", seed=4, duration=12.0)
    assert not np.array_equal(other.est_pos, flown.est_pos)


def test_motion_capture_hover_error_is_crazyswarms() -> None:
    _, truth, setpoint, _ = _hover("mocap")
    error = np.linalg.norm(truth - setpoint, axis=2).mean()
    assert 0.0045 <= error <= 0.0075  # Preiss et al. 2017: 0.58 cm at 100 Hz updates


def test_motion_capture_figure8_mean_error_below_2cm() -> None:
    plan = [Takeoff(0.0, figure8.HEIGHT, 2.0), DefineTrajectory(0.0, 1, 0, figure8.PIECES, data=figure8.poly4d_bytes()),
            StartTrajectory(2.5, 1), Land(2.5 + figure8.DURATION + 0.5, 0.0, 2.0)]
    flown = fly([plan], [[0.0, 0.0, 0.0]], localisation="mocap", seed=1)
    tau = flown.t - 2.5
    flying = (tau >= 0) & (tau <= figure8.DURATION)
    error = np.linalg.norm(flown.pos[0, flying] - figure8.position(tau[flying]), axis=1)
    assert error.mean() < 0.02  # Crazyswarm: < 2 cm mean on a figure 8


def test_the_estimate_is_smooth_and_errs_by_the_systems_accuracy() -> None:
    """The logged estimate is a filter's output: it moves millimetres per 10 ms tick, not centimetres of white
    noise; how far it sits from the truth orders the systems as labs know them."""
    accuracy = {}
    for name in (p for p in PRESETS if PRESETS[p].measures is not Measures.EXTERNAL):  # external: tests/uploader
        estimate, truth, _, _ = _hover(name)
        step = np.linalg.norm(np.diff(estimate, axis=1), axis=2).mean()
        assert step < 0.008, name
        accuracy[name] = np.linalg.norm(estimate - truth, axis=2).mean()
    assert accuracy["mocap"] < 0.003
    assert accuracy["mocap"] < accuracy["lighthouse"] < accuracy["lps-twr"]
    assert 0.04 < accuracy["lps-tdoa"] < 0.15  # the 10 cm level reported for UWB TDoA


def test_reported_variance_settles_after_a_reset() -> None:
    """The preflight check needs kalman.varP* to settle: the filter's own covariance, not a constant; with the
    attitude's covariance it takes a few seconds of ranges."""
    from sim.swarm import Swarm

    swarm = Swarm(np.array(STARTS[:2], dtype=float), localisation="lps-twr", seed=0)
    for _ in range(400):
        swarm.tick()
    settled = swarm.estimator.variance.copy()
    assert np.all((settled > 1e-5) & (settled < 0.01))
    swarm.reset_estimation(0)
    assert swarm.estimator.variance[0, 0] > settled[0, 0]
    for _ in range(400):
        swarm.tick()
    assert np.abs(swarm.estimator.variance - settled).max() < 0.001


def test_noise_zero_is_the_exact_state_and_presets_are_named() -> None:
    exact = fly([[Takeoff(0.0, 1.0, 1.5)]] * 2, STARTS[:2], noise=0.0, duration=4.0)
    np.testing.assert_array_equal(exact.est_pos, exact.pos)
    with pytest.raises(InputError, match="choose from mocap, lighthouse, lps-twr, lps-tdoa"):
        preset("gps")
    anchors = anchors_around(np.array(STARTS, dtype=float))
    assert anchors.shape == (8, 3)
    assert np.all(anchors[:, :2].min(axis=0) < 0.0) and anchors[:, 2].min() == 0.0 and anchors[:, 2].max() >= 3.0


def test_sim_command_takes_a_localisation_preset() -> None:
    import json
    import signal
    import subprocess
    import sys
    from pathlib import Path

    from sim.server import find_free_base_port

    root = Path(__file__).resolve().parents[2]
    base = find_free_base_port(2)
    cmd = [sys.executable, "-m", "mapfly", "sim", "--drones", "2", "--port", str(base), "--json"]
    bad = subprocess.run([*cmd, "--localisation", "gps"], cwd=root, capture_output=True, text=True, timeout=30)
    assert bad.returncode == 2 and "--localisation" in bad.stderr
    proc = subprocess.Popen([*cmd, "--localisation", "mocap"], cwd=root, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        assert json.loads(proc.stdout.readline())["uris"] == [f"udp://127.0.0.1:{base + i}" for i in range(2)]
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        proc.kill()
