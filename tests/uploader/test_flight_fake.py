"""The flight's sequencing and abort paths against the in-memory fake swarm (milliseconds per flight): whatever
ends a flight in the air, every drone gets land and is down before its motors stop and its link closes."""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
import time

import numpy as np
import pytest
from _fakelink import FAST, FakeBundle, FakeSwarm

from compiler.pads import PadDrones, plan_pads
from core.bodies import separation_radii
from core.errors import UsageError
from core.model import Box, Scene
from uploader import Flight, FlightError, Phase, PreflightError
from uploader.flight import FAILED, INTERRUPTED, LANDED, NOT_DOWN, OK, STOPPED
from uploader.interrupts import EMERGENCY_HINT
from uploader.run import sequence


def _landed_then_closed(swarm: FakeSwarm) -> None:
    """Every drone was told to land, was down when its motors stopped, and its link closed after that."""
    for i, drone in enumerate(swarm.drones):
        names = swarm.commands(i)
        assert "land" in names, (i, names)
        stops = [(t, z) for t, name, z in drone.events if name == "stop"]
        assert stops and all(z < 0.1 for _, z in stops), (i, stops)  # motors cut only on the floor
        lands = [t for t, name, _ in drone.events if name == "land"]
        assert drone.closed_at is not None and drone.closed_at >= max(lands)


def _flight(bundle: FakeBundle, swarm: FakeSwarm, **options: object) -> Flight:
    return Flight(bundle, swarm.uris, dataclasses.replace(FAST, **options), link_factory=swarm.factory)


def test_a_whole_flight_goes_through_every_phase_and_lands() -> None:
    bundle = FakeBundle.line(3)
    swarm = FakeSwarm(bundle)
    seen = []
    with _flight(bundle, swarm) as flight:
        for step in (flight.connect, flight.preflight, flight.upload, flight.takeoff, flight.move_to_start,
                     flight.start, flight.wait, flight.land):
            step()
            seen.append(flight.phase)
    assert seen == [Phase.CONNECTED, Phase.CHECKED, Phase.UPLOADED, Phase.AIRBORNE, Phase.AIRBORNE, Phase.FLYING,
                    Phase.FLYING, Phase.DOWN]
    result = flight.result("done", None)
    assert result.ok and [d.outcome for d in result.drones] == [OK] * 3
    assert result.skew_source == "drone" and result.start_skew_ms < 5.0
    for i in range(3):
        assert swarm.commands(i)[-3:] == ["land", "stop", "close"]
    _landed_then_closed(swarm)


@pytest.mark.parametrize("after", ["takeoff", "move_to_start", "start"])
def test_any_exception_inside_the_flight_while_airborne_lands_every_drone(after: str) -> None:
    bundle = FakeBundle.line(2)
    swarm = FakeSwarm(bundle)
    flight = _flight(bundle, swarm)
    with pytest.raises(RuntimeError, match="a bug in the lab script"), flight:
        flight.connect()
        flight.preflight()
        flight.upload()
        for step in ("takeoff", "move_to_start", "start"):
            getattr(flight, step)()
            if step == after:
                break
        assert all(d.height() > 0.3 for d in swarm.drones)  # in the air
        raise RuntimeError("a bug in the lab script")
    assert flight.phase is Phase.DOWN
    assert [d.outcome for d in flight.result("flight", None).drones] == [LANDED, LANDED]
    assert all("a bug in the lab script" in (d.reason or "") for d in flight.result("flight", None).drones)
    _landed_then_closed(swarm)


def test_ctrl_c_inside_the_flight_lands_every_drone_as_interrupted() -> None:
    bundle = FakeBundle.line(2)
    swarm = FakeSwarm(bundle)
    flight = _flight(bundle, swarm)
    with pytest.raises(KeyboardInterrupt), flight:
        flight.connect()
        flight.preflight()
        flight.upload()
        flight.takeoff()
        raise KeyboardInterrupt
    assert [d.outcome for d in flight.result("interrupted", None).drones] == [INTERRUPTED] * 2
    _landed_then_closed(swarm)


def test_a_command_that_raises_in_the_air_still_lands_the_swarm() -> None:
    """Drone 2's go_to raises (a dead link, a bug in a driver): the exception surfaces, everybody lands."""
    bundle = FakeBundle.line(2)
    swarm = FakeSwarm(bundle)
    swarm.drones[1].raise_on["go_to"] = OSError("radio unplugged")
    flight = _flight(bundle, swarm)
    with pytest.raises(OSError, match="radio unplugged"), flight:
        flight.connect()
        flight.preflight()
        flight.upload()
        flight.takeoff()
        flight.move_to_start()
    _landed_then_closed(swarm)


@pytest.mark.parametrize("fault", ["raises", "deaf"])
def test_a_drone_that_does_not_land_is_never_cut_in_the_air_and_is_reported_up(fault: str) -> None:
    """Its land command raises (a dead link) or is lost twice: it gets land again, its motors are never stopped
    (nor its link closed with the zero set-point that stops them), it ends `not confirmed down` with its height;
    the others land."""
    bundle = FakeBundle.line(3)
    swarm = FakeSwarm(bundle)
    if fault == "raises":
        swarm.drones[0].raise_on["land"] = OSError("link dead")
    else:
        swarm.drones[0].deaf_to = frozenset({"land"})
    flight = _flight(bundle, swarm)
    with pytest.raises(RuntimeError), flight:
        flight.connect()
        flight.preflight()
        flight.upload()
        flight.takeoff()
        raise RuntimeError("boom")
    assert swarm.commands(0).count("land") >= 2 and "stop" not in swarm.commands(0)
    assert swarm.drones[0].motors_on and swarm.drones[0].height() > 0.4
    first = flight.result("flight", None).drones[0]
    assert first.outcome == NOT_DOWN and first.ending is not None
    assert first.ending.startswith("not confirmed down (last seen at z = 0.5")
    for i in (1, 2):
        stops = [z for _, name, z in swarm.drones[i].events if name == "stop"]
        assert stops and max(stops) < 0.1
    assert flight.down_text().startswith("1 drone(s) not confirmed down: 1 (not confirmed down")


def test_leaving_the_flight_without_landing_lands_it() -> None:
    bundle = FakeBundle.line(2)
    swarm = FakeSwarm(bundle)
    with _flight(bundle, swarm) as flight:
        flight.connect()
        flight.preflight()
        flight.upload()
        flight.takeoff()
    _landed_then_closed(swarm)


def test_nothing_is_landed_or_stopped_when_the_flight_never_took_off() -> None:
    bundle = FakeBundle.line(2)
    swarm = FakeSwarm(bundle)
    flight = _flight(bundle, swarm)
    with pytest.raises(RuntimeError), flight:
        flight.connect()
        raise RuntimeError("before take-off")
    for i in range(2):
        assert swarm.commands(i) == ["connect", "close"]


@pytest.mark.parametrize("reports", [True, False])
def test_a_lost_start_is_detected_within_the_deadline_and_everybody_lands(reports: bool) -> None:
    """Drone 2 never starts: named, the abort comes within 0.2 s of when its start should have shown (its start
    report, or its set-point leaving the start), and every drone lands."""
    bundle = FakeBundle.line(3)
    swarm = FakeSwarm(bundle)
    for d in swarm.drones:
        d.reports_start = reports
    swarm.drones[1].lose_start = True
    flight = _flight(bundle, swarm)
    with flight:
        flight.connect()
        flight.preflight()
        flight.upload()
        flight.takeoff()
        flight.move_to_start()
        with pytest.raises(FlightError, match="drone 2: start lost") as info:
            flight.start()
            flight.wait()
        assert set(info.value.reasons) == {"2"}
    sent = next(t for t, name, _ in swarm.drones[1].events if name == "start_trajectory")
    first_land = min(t for t, name, _ in swarm.drones[0].events if name == "land")
    from uploader.start import leave_time

    leave = 0.0 if reports else leave_time(bundle.drones[1])
    assert first_land - sent < leave + 0.2 + 0.1  # the deadline, a watch period and a loaded machine's slack
    outcomes = [d.outcome for d in flight.result("flight", None).drones]
    assert outcomes == [LANDED, FAILED, LANDED]
    _landed_then_closed(swarm)


def test_without_start_reports_the_skew_comes_from_the_set_points() -> None:
    """Drones that start 0, 15 and 30 ms after the command: the skew measured from their set-points is the
    spread of the moments they really started."""
    bundle = FakeBundle.line(3)
    swarm = FakeSwarm(bundle)
    for i, d in enumerate(swarm.drones):
        d.reports_start, d.start_delay = False, 0.015 * i
    with _flight(bundle, swarm) as flight:
        for step in (flight.connect, flight.preflight, flight.upload, flight.takeoff, flight.move_to_start,
                     flight.start, flight.wait, flight.land):
            step()
    assert flight.skew_source == "setpoint"
    actual = 1e3 * np.ptp([d.started_at for d in swarm.drones])  # 30 ms plus the spread of the sends
    assert 30.0 <= actual < 40.0
    assert flight.start_skew_ms == pytest.approx(actual, abs=1.0)


def test_drones_that_start_late_are_judged_from_their_own_start() -> None:
    """Drones whose trajectories begin 0.15 s after the planned start (within the deadline; a late host or link):
    each sample is compared with the plan at its drone instant into the drone's own trajectory, so the fast
    flight (1 m in 0.5 s, up to 4.4 m/s, 0.6 m behind the planned start's timeline) is not cut short."""
    bundle = FakeBundle.line(2, move=1.0, duration=0.5)
    swarm = FakeSwarm(bundle)
    for d in swarm.drones:
        d.start_delay = 0.15
    with _flight(bundle, swarm) as flight:
        for step in (flight.connect, flight.preflight, flight.upload, flight.takeoff, flight.move_to_start,
                     flight.start, flight.wait, flight.land):
            step()
    assert [d.outcome for d in flight.result("done", None).drones] == [OK, OK]
    assert flight.start_skew_ms is not None and flight.start_skew_ms < 5.0


def test_steps_out_of_phase_are_refused() -> None:
    bundle = FakeBundle.line(1)
    swarm = FakeSwarm(bundle)
    with _flight(bundle, swarm) as flight:
        with pytest.raises(UsageError, match="before the preflight has passed"):
            flight.upload()
        flight.connect()
        with pytest.raises(UsageError, match="connect once"):
            flight.connect()
        with pytest.raises(UsageError, match="only after the preflight and a verified upload"):
            flight.takeoff()
        with pytest.raises(UsageError, match="land only when airborne"):
            flight.land()
    assert time.monotonic() > 0


class _Closest:
    """Samples every fake drone's position every 2 ms in a thread: the smallest normalised separation seen."""

    def __init__(self, swarm: FakeSwarm) -> None:
        self.swarm, self.smallest, self._stop = swarm, np.inf, threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        ii, jj = np.triu_indices(len(self.swarm.drones), 1)
        c = separation_radii(np.full((len(ii), 3), [0.12, 0.12, 0.3]), np.full((len(ii), 3), [0.12, 0.12, 0.3]))
        while not self._stop.wait(0.002):
            now = time.monotonic()
            pos = np.array([d.at(now) for d in self.swarm.drones])
            self.smallest = min(self.smallest, float(np.linalg.norm((pos[ii] - pos[jj]) / c, axis=1).min()))

    def __enter__(self) -> _Closest:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(1.0)


def test_stacked_starts_and_two_layers_of_goals_fly_apart_from_motors_on_to_off() -> None:
    """Drones 1 and 3 start at one x, y (0.9 m and 2.1 m, as in maps/hall_3d.yaml) and end at one x, y a layer
    apart: drone 3 gets a pad beside drone 1's, climbs and moves to its start, and at the end moves to above a
    free landing spot before it descends. Sampled all along, no pair comes closer than touching."""
    starts = np.array([[0.8, 2.0, 0.9], [2.0, 2.0, 1.0], [0.8, 2.0, 2.1]])
    goals = starts + np.array([0.0, 1.0, 0.0])
    bundle = FakeBundle.moves(starts, goals, duration=0.5)
    swarm = FakeSwarm(bundle)
    assert np.allclose(swarm.drones[0].position, [0.8, 2.0, 0.0])
    assert not np.allclose(swarm.drones[2].position[:2], [0.8, 2.0])  # a pad beside drone 1's
    with _Closest(swarm) as closest, _flight(bundle, swarm) as flight:
        for step in (flight.connect, flight.preflight, flight.upload, flight.takeoff, flight.move_to_start,
                     flight.start, flight.wait, flight.land):
            step()
    assert flight.result("done", None).ok
    assert closest.smallest >= 1 - 5e-3, closest.smallest
    assert swarm.commands(0).count("go_to") == 1 and swarm.commands(2).count("go_to") == 2  # moved to land
    assert np.allclose(swarm.drones[0].position[:2], [0.8, 3.0], atol=1e-3)  # below its goal
    assert not np.allclose(swarm.drones[2].position[:2], [0.8, 3.0], atol=0.1)  # beside it
    _landed_then_closed(swarm)


def test_drones_placed_on_one_spot_are_refused_before_take_off() -> None:
    """Both drones stand on one floor spot: refused as off its pad, and with --goto-start (take off from where
    they stand) as an unsafe take-off naming the pair; nothing uploaded, no motor on."""
    starts = np.array([[0.8, 2.0, 0.9], [0.8, 2.0, 2.1]])
    bundle = FakeBundle.moves(starts, starts + np.array([1.0, 0.0, 0.0]))
    for goto_start, match in ((False, r"drone 2: 0\.30 m from its pad"),
                              (True, r"take-off not safe by the estimates: they put drones 1 and 2 0\.00 m apart")):
        swarm = FakeSwarm(bundle)
        swarm.drones[1].position = swarm.drones[0].position.copy()
        with _flight(bundle, swarm, goto_start=goto_start) as flight:
            flight.connect()
            with pytest.raises(PreflightError, match=match):
                flight.preflight()
        for i in range(2):
            assert not {"takeoff", "write"} & set(swarm.commands(i))


def test_no_free_pad_is_refused_naming_the_drone() -> None:
    """Two starts stacked in an arena too narrow for a second pad: drone 2 named, before anything is uploaded."""
    scene = Scene(Box([0.0, 0.0, 0.0], [0.5, 0.5, 3.0]), ())
    starts = np.array([[0.25, 0.25, 0.9], [0.25, 0.25, 2.1]])
    pads = plan_pads(PadDrones(starts, starts, np.full((2, 3), [0.12, 0.12, 0.3]), np.full(2, 0.15)), scene)
    assert pads.problem is not None and pads.problem[0] == 1 and "no pad within" in pads.problem[1]
    bundle = FakeBundle.moves(starts, starts + np.array([0.0, 0.0, 0.1]), scene=scene)
    swarm = FakeSwarm(bundle)
    with _flight(bundle, swarm) as flight:
        flight.connect()
        with pytest.raises(PreflightError, match=r"drone 2: no pad within 1\.8 m") as info:
            flight.preflight()
    assert set(info.value.reasons) == {"2"}
    assert not {"takeoff", "write"} & set(swarm.commands(1))


def test_a_crossing_move_to_start_is_refused_before_take_off() -> None:
    """Two drones placed on each other's pads (--goto-start): their moves to start cross at the same height."""
    starts = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]])
    bundle = FakeBundle.moves(starts, starts + np.array([0.0, 0.5, 0.0]))
    swarm = FakeSwarm(bundle)
    swarm.drones[0].position, swarm.drones[1].position = np.array([1.0, 0, 0]), np.array([0.0, 0, 0])
    with _flight(bundle, swarm, goto_start=True) as flight:
        flight.connect()
        with pytest.raises(PreflightError, match=r"the move to start not safe by the estimates: separation 0\.00"):
            flight.preflight()


@pytest.mark.parametrize("after", ["takeoff", "move_to_start"])
def test_an_abort_before_the_start_retraces_the_take_off_of_stacked_drones(after: str) -> None:
    """An exception once the stacked drones are up: each flies back above where it sat before it descends, so
    the upper one never lands onto the lower one's column."""
    starts = np.array([[0.8, 2.0, 0.9], [2.0, 2.0, 1.0], [0.8, 2.0, 2.1]])
    bundle = FakeBundle.moves(starts, starts + np.array([0.0, 1.0, 0.0]))
    swarm = FakeSwarm(bundle)
    pads = [d.position.copy() for d in swarm.drones]
    flight = _flight(bundle, swarm)
    with _Closest(swarm) as closest, pytest.raises(RuntimeError), flight:
        flight.connect()
        flight.preflight()
        flight.upload()
        flight.takeoff()
        if after == "move_to_start":
            flight.move_to_start()
        raise RuntimeError("boom")
    assert closest.smallest >= 1 - 5e-3, closest.smallest
    for drone, pad in zip(swarm.drones, pads, strict=True):
        assert np.allclose(drone.position, pad, atol=1e-3)  # back where it sat
    _landed_then_closed(swarm)


def test_firmware_params_are_set_and_read_back_before_anything_is_uploaded() -> None:
    from uploader.crazyflies import FirmwareParam

    bundle = FakeBundle.line(2)
    swarm = FakeSwarm(bundle)
    swarm.drones[1].ignores = frozenset({"ring.effect"})  # echoes the write, keeps its old value
    params = {d.name: (FirmwareParam("ring.effect", 7, "crazyflies.yaml", 9),
                       FirmwareParam("kalman.resetEstimation", 1, "crazyflies.yaml", 12)) for d in bundle.drones}
    flight = Flight(bundle, swarm.uris, FAST, link_factory=swarm.factory, params=params)
    with flight:
        flight.connect()
        with pytest.raises(PreflightError, match=r"ring\.effect reads back 0 after setting 7") as info:
            flight.preflight()
    assert set(info.value.reasons) == {bundle.drones[1].name}
    assert swarm.drones[0].params == {"ring.effect": 7, "kalman.resetEstimation": 1}  # the trigger is not compared
    assert all("write" not in swarm.commands(i) for i in range(2))


def test_a_second_ctrl_c_within_2_s_while_landing_is_the_emergency_stop(caplog: pytest.LogCaptureFixture) -> None:
    """The first Ctrl-C lands the drones and says how to stop them; a second one 0.3 s into the landing cuts every
    motor there and then: each drone ends `stopped in the air` at its height, and the run says so."""
    bundle = FakeBundle.line(2, duration=5.0)
    swarm = FakeSwarm(bundle)
    flight = _flight(bundle, swarm, land_speed=0.25)  # 2 s down from 0.5 m

    def press() -> None:
        deadline = time.monotonic() + 10
        while flight.phase is not Phase.FLYING and time.monotonic() < deadline:
            time.sleep(0.005)
        os.kill(os.getpid(), signal.SIGINT)
        while "land" not in swarm.commands(0) and time.monotonic() < deadline:
            time.sleep(0.005)
        time.sleep(0.3)
        os.kill(os.getpid(), signal.SIGINT)

    presser = threading.Thread(target=press, daemon=True)
    presser.start()
    result = sequence(flight)
    presser.join(5)
    assert [d.outcome for d in result.drones] == [STOPPED] * 2
    for i, d in enumerate(result.drones):
        stops = [z for _, name, z in swarm.drones[i].events if name == "stop"]
        assert stops and 0.15 < stops[0] < 0.5  # cut on the way down, not on the floor
        assert d.ending == f"stopped in the air (emergency stop at z = {stops[0]:.2f} m)"
    assert result.reason is not None and "stopped in the air" in result.reason
    assert EMERGENCY_HINT in caplog.text


@pytest.mark.parametrize("lag", [0.0, 0.3])
def test_data_lagging_less_than_the_settle_leave_the_stages_on_the_plans_instants(lag: float) -> None:
    """The drones' data reach the PC `lag` s late (a loaded simulator; commands still act when they arrive):
    each stage is checked on the data up to its motion's end, so the move to start goes out when the take-off's
    settle ends and the start at T0, as planned (waiting for the data of the settle's end sent both 0.3 s late,
    and past a settle shorter than the lag a drone would still be moving at T0)."""
    bundle = FakeBundle.line(2)
    swarm = FakeSwarm(bundle)
    for drone in swarm.drones:
        drone.data_lag = lag
    with _flight(bundle, swarm, settle=0.5, min_motion=0.3) as flight:
        for step in (flight.connect, flight.preflight, flight.upload, flight.takeoff, flight.move_to_start,
                     flight.start, flight.wait, flight.land):
            step()
        t0 = flight.t0
    assert t0 is not None and flight.result("done", None).ok
    for drone in swarm.drones:
        sent = {name: t for t, name, _ in drone.events}
        assert abs(t0 - sent["go_to"] - (0.3 + 0.5)) < 0.1  # the move: 0.3 s, then the settle, then T0
        assert abs(sent["start_trajectory"] - t0) < 0.1


def test_data_lagging_past_the_settle_start_the_flight_late_and_judge_it_from_the_start_sent() -> None:
    """Data 0.8 s late past a 0.3 s settle: each stage waits for the data of its motion's end, so the start goes
    out late (about 1 s after T0) and, until a drone's start report arrives, its samples are judged against its
    trajectory from when the start was sent, not from T0 (where 2 m in 2 s put it 1 m "off its trajectory")."""
    bundle = FakeBundle.line(2, move=2.0, duration=2.0)
    swarm = FakeSwarm(bundle)
    for drone in swarm.drones:
        drone.data_lag = 0.8
    with _flight(bundle, swarm, settle=0.3, min_motion=0.3) as flight:
        for step in (flight.connect, flight.preflight, flight.upload, flight.takeoff, flight.move_to_start,
                     flight.start, flight.wait, flight.land):
            step()
        t0 = flight.t0
    assert t0 is not None and flight.result("done", None).ok
    for drone in swarm.drones:
        started = next(t for t, name, _ in drone.events if name == "start_trajectory")
        assert 0.7 < started - t0 < 1.5
