"""Motion capture end to end over cflib and UDP: the simulated mocap streams every drone's true pose to it as
external position through `uploader.mocap`, and its checks refuse or land (tests/sim/test_sim_extpos.py has the
simulator's side)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from formats.bundle import read_bundle
from mapfly import exitcodes
from mapfly.cli import main
from sim.mocap import SimMocap
from uploader import Flight, FlightOptions, PreflightError, fly
from uploader.fastflight import fly_bundle
from uploader.mocap import LOST_AFTER, LibrarySource, MocapStream, match_bodies, mock_config
from uploader.simlink import simulate

pytestmark = pytest.mark.realtime

QUICK = FlightOptions(takeoff_speed=0.8, land_speed=0.8, settle=0.3, log_rate=50)


def _truth_error(sim, bundle, started_at: float) -> np.ndarray:
    """Per drone the mean true distance (m) from its trajectory while flying it."""
    truth = sim.swarm.truth()
    t = truth.unix - started_at
    during = (t >= 0) & (t <= bundle.duration)
    return np.array([np.linalg.norm(truth.pos[i, during] - d.trajectory.eval(t[during])[:, :3], axis=1).mean()
                     for i, d in enumerate(bundle.drones)])


def test_mocap_flies_8_drones_closer_than_onboard_positioning(bundles, tmp_path) -> None:
    """8 drones through a bundle on the mocap path (extpos at 100 Hz through cflib) track their trajectories in
    truth at least as well as on their own Loco positioning (flown on `Flight`'s timeline in fast-forward: that
    side needs no link); the stream kept the mocap rate and stopped with the motors."""
    bundle = read_bundle(bundles["thesis8"])
    with simulate(bundle, localisation="external", seed=5) as sim:
        stream = MocapStream(SimMocap(sim.swarm, [d.name for d in bundle.drones]))
        result = fly(bundles["thesis8"], sim.uris, QUICK, run_dir=tmp_path / "mocap", mocap=stream)
        assert result.ok, result.reason
        mocap = _truth_error(sim, bundle, result.started_at)
        stats = stream.stats()
        time.sleep(0.1)
        assert stream.stats() == stats  # nothing sent after the motors went off
    _, states, timeline = fly_bundle(bundle, QUICK, run_dir=tmp_path / "onboard", seed=5)
    t = states.t - timeline.t0
    during = (t >= 0) & (t <= bundle.duration)
    onboard = np.array([np.linalg.norm(states.pos[i, during] - d.trajectory.eval(t[during])[:, :3], axis=1).mean()
                        for i, d in enumerate(bundle.drones)])
    assert mocap.max() < 0.03 and mocap.mean() <= onboard.mean(), (mocap, onboard)
    assert set(stats) == {d.name for d in bundle.drones}
    for s in stats.values():
        assert 90 < s["rate_hz"] < 110 and s["largest_gap_s"] < LOST_AFTER, stats  # no stall a flight counts as lost


def test_lost_tracking_of_one_flying_drone_lands_all_and_names_it(bundles, tmp_path) -> None:
    bundle = read_bundle(bundles["thesis4"])
    with simulate(bundle, localisation="external") as sim:
        mocap = SimMocap(sim.swarm, [d.name for d in bundle.drones], lose={1: 2.5})  # drone 2, 2.5 s into flight
        result = fly(bundles["thesis4"], sim.uris, QUICK, run_dir=tmp_path / "run", mocap=MocapStream(mocap))
        time.sleep(0.3)
        assert not sim.swarm.snapshot().motors_on.any()
        assert np.all(sim.swarm.snapshot().pos[:, 2] < 0.1)  # every drone down
    assert not result.ok and result.stage == "flight"
    assert "drone 2: motion capture lost its rigid body 2 for" in result.reason
    outcomes = {d.name: d.outcome for d in result.drones}
    assert outcomes == {"1": "landed early", "2": "failed", "3": "landed early", "4": "landed early"}
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["stage"] == "flight" and meta["aborted_at"] is not None


def test_an_unseen_body_is_refused_before_any_link_opens(bundles) -> None:
    bundle = read_bundle(bundles["thesis4"])
    with simulate(bundle, localisation="external") as sim:
        stream = MocapStream(SimMocap(sim.swarm, [d.name for d in bundle.drones], hidden=[2]))
        opened: list[str] = []
        flight = Flight(bundle, sim.uris, QUICK, mocap=stream,
                        link_factory=lambda uri, t: opened.append(uri))  # type: ignore[arg-type,func-returns-value]
        with flight, pytest.raises(PreflightError, match="drone 3: no rigid body named '3' and none left") as info:
            flight.connect()
        assert set(info.value.reasons) == {"3"} and opened == []


def test_bodies_are_matched_by_nearest_position_and_a_swap_is_refused(bundles) -> None:
    """Bodies named otherwise than the drones go to the drone whose pad is nearest; bodies carrying each other's
    names are refused: each is seen away from where the plan expects its drone."""
    bundle = read_bundle(bundles["thesis4"])
    names = [d.name for d in bundle.drones]
    with simulate(bundle, localisation="external") as sim:
        stream = MocapStream(SimMocap(sim.swarm, ["w", "x", "y", "z"]))
        with Flight(bundle, sim.uris, QUICK, mocap=stream) as flight:
            flight.connect()
            flight.preflight()
            assert stream.bodies == dict(zip(names, ["w", "x", "y", "z"], strict=True))
        swapped = MocapStream(SimMocap(sim.swarm, ["2", "1", "3", "4"]))
        with Flight(bundle, sim.uris, QUICK, mocap=swapped) as flight:
            flight.connect()
            with pytest.raises(PreflightError, match=r"rigid body 2 is at .* from where the plan expects it") as info:
                flight.preflight()
        assert set(info.value.reasons) == {"1", "2"}


def test_an_estimate_that_disagrees_with_the_mocap_is_refused(bundles) -> None:
    """Drone 1's body shows 0.1 m off (within the pad tolerance); the ideal drones do not fuse external position,
    so drone 1's estimate stays 0.1 m from its body."""
    bundle = read_bundle(bundles["thesis4"])
    with simulate(bundle, noise=0.0) as sim:
        source = SimMocap(sim.swarm, [d.name for d in bundle.drones], offset={0: (0.1, 0.0, 0.0)})
        with Flight(bundle, sim.uris, QUICK, mocap=MocapStream(source)) as flight:
            flight.connect()
            with pytest.raises(PreflightError, match=r"drone 1: its position estimate is 0\.10 m from its rigid b"):
                flight.preflight()


def test_the_motioncapture_librarys_mock_is_a_source() -> None:
    """The `motioncapture` library (its mock: fixed bodies) delivers frames through `LibrarySource`."""
    bodies = {"cf1": np.array([0.5, -0.25, 0.0]), "cf2": np.array([1.0, 2.0, 0.5])}
    stream = MocapStream(LibrarySource("mock", mock_config(bodies)))
    try:
        frame = stream.first_frame(timeout=3.0)
    finally:
        stream.stop()
    assert set(frame) == {"cf1", "cf2"}
    for name, (pos, quat) in frame.items():
        np.testing.assert_allclose(pos, bodies[name], atol=1e-4)
        np.testing.assert_allclose(quat, [0.0, 0.0, 0.0, 1.0])


def test_match_bodies_refuses_far_and_missing_bodies() -> None:
    frame = {"a": (np.array([0.0, 0.0, 0.0]), None), "b": (np.array([2.0, 0.0, 0.0]), None)}
    expected = np.array([[0.05, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.1, 0.0], [5.0, 5.0, 0.0]])
    got, why = match_bodies(["1", "2", "3", "4"], expected, frame, {"2": ["cf2"]}, 0.25)
    assert got == {"1": "a", "3": "b"}
    assert why["2"] == ("no rigid body named 'cf2', and the nearest unnamed one (b) is 1.00 m from where it should "
                        "sit (tolerance 0.25 m)")
    assert "none left" in why["4"]


@pytest.mark.parametrize(("argv", "needle"), [
    (["--mocap", "sim"], "--mocap sim: goes together with --sim"),
    (["--sim", "--mocap", "mock"], "only with --dry-run"),
    (["--sim", "--mocap", "bogus"], "unknown motion-capture type 'bogus'"),
    (["--sim", "--mocap", "vicon:10.0.0.1"], "simulated drones are seen by --mocap sim"),
    (["--sim", "--mocap", "sim", "--mocap-lost", "0"], "--mocap-lost: expected 0..5 s"),
])
def test_mocap_option_mistakes_are_one_line(bundles, capsys, argv, needle) -> None:
    code = main(["go", str(bundles["thesis4"]), *argv])
    err = capsys.readouterr().err.strip()
    assert code == exitcodes.BAD_INPUT and len(err.splitlines()) == 1 and needle in err, err


def test_cli_checks_and_uploads_with_the_simulated_mocap(bundles, tmp_path, capsys) -> None:
    code = main(["go", str(bundles["thesis4"]), "--sim", "--mocap", "sim", "--mocap-pose", "--dry-run", "--json",
                 "--run-dir", str(tmp_path / "run")])
    out = json.loads(capsys.readouterr().out)
    assert code == exitcodes.OK and out["ok"], out
    assert [d["outcome"] for d in out["drones"]] == ["dry-run"] * 4
