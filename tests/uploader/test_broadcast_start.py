"""The swarm's start as one broadcast (uploader.broadcast): one datagram starts every simulated drone at one
instant over cflib/UDP, a drone that loses it is still caught by the per-drone confirmation, the packet is the one
cflib sends, and which links one broadcast reaches."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from cflib.crazyflie.high_level_commander import HighLevelCommander

from formats.bundle import read_bundle
from sim.faults import Faults
from uploader import Flight, FlightOptions, Stage, broadcast, fly
from uploader.options import UNICAST_SKEW
from uploader.runlog import RunFolder
from uploader.simlink import simulate

QUICK = FlightOptions(takeoff_speed=0.8, land_speed=0.8, settle=0.3, log_rate=50, reach_time=1.0)


@pytest.mark.realtime
def test_one_broadcast_starts_every_drone_at_one_instant(bundles, tmp_path) -> None:
    bundle = read_bundle(bundles["thesis4"])
    with simulate(bundle, noise=0.0, process=True) as sim:  # in a process of its own, as `go --sim` flies it
        assert isinstance(sim.swarm.broadcast_uri, str)
        options = dataclasses.replace(QUICK, broadcasts=sim.broadcasts)
        with Flight(bundle, sim.uris, options, run=RunFolder.create(tmp_path / "run", bundles["thesis4"])) as flight:
            flight.connect()
            flight.preflight()
            flight.upload()
            flight.takeoff()
            flight.move_to_start()
            flight.start()
            begun = sim.swarm.plan_starts()  # the trajectory's start, each drone by the simulation's clock
            flight.wait()
            flight.land()
            result = flight.result(Stage.DONE, None)
    assert len(set(begun)) == 1 and begun[0] is not None  # one datagram, one instant
    assert result.skew_source == "drone" and all(d.outcome == "ok" for d in result.drones)


@pytest.mark.realtime
def test_a_drone_that_loses_the_broadcast_start_is_named_and_everybody_lands(bundles, tmp_path) -> None:
    bundle = read_bundle(bundles["thesis4"])
    with simulate(bundle, noise=0.0, faults=Faults(lose_start=frozenset({2})), process=True) as sim:
        result = fly(bundles["thesis4"], sim.uris, dataclasses.replace(QUICK, broadcasts=sim.broadcasts),
                     run_dir=tmp_path / "run")
    assert not result.ok and result.stage == "flight"
    assert [d.outcome for d in result.drones] == ["landed early", "landed early", "failed", "landed early"], \
        result.reason
    assert result.drones[2].reason is not None and result.drones[2].reason.startswith("start lost")


class _Capture:
    """What HighLevelCommander needs of a Crazyflie, keeping the packets it sends."""

    class platform:  # cflib's attribute name
        @staticmethod
        def get_protocol_version() -> int:
            return 12

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def send_packet(self, pk) -> None:
        self.sent.append(bytes([pk.header]) + bytes(pk.data))


def test_the_broadcast_packet_is_cflibs_start_trajectory() -> None:
    cf = _Capture()
    HighLevelCommander(cf).start_trajectory(7, time_scale=1.0, group_mask=0b100)
    assert broadcast.start_packet(7, 0b100) == cf.sent[0]


def test_which_links_one_broadcast_reaches() -> None:
    uris = ["radio://0/80/2M/E7E7E7E701", "radio://0/80/2M/E7E7E7E702", "radio://0/90/2M/E7E7E7E703",
            "radio://1/80/250K/E7E7E7E704", "radio://A1B2C3D4E5/80/2M/E7E7E7E705", "udp://127.0.0.1:19850",
            "udp://127.0.0.1:19851", "usb://0"]
    reach = broadcast.plan(uris, {"udp://127.0.0.1:19850": "udp://127.0.0.1:40000"})
    assert reach.channels == {"radio://0/80/2M/broadcast": (0, 1), "radio://0/90/2M/broadcast": (2,),
                              "radio://1/80/250K/broadcast": (3,), "udp://127.0.0.1:40000": (5,)}
    assert reach.unicast == (4, 6, 7)  # a dongle by serial, a simulated drone without its swarm's port, USB


def test_the_skew_to_budget() -> None:
    one_channel = ["radio://0/80/2M/E7E7E7E701", "radio://0/80/2M/E7E7E7E702"]
    assert QUICK.start_skew_bound(one_channel) == pytest.approx(0.002)  # 3 copies, a radio's 1 ms each
    assert dataclasses.replace(QUICK, broadcast_spacing=0.005).start_skew_bound(one_channel) == pytest.approx(0.01)
    assert dataclasses.replace(QUICK, broadcast_repeats=1).start_skew_bound(one_channel) == 0.0
    assert QUICK.start_skew_bound([*one_channel, "usb://0"]) == UNICAST_SKEW  # one started on its own
    assert dataclasses.replace(QUICK, start_mode="sequential").start_skew_bound(one_channel) == UNICAST_SKEW
    assert UNICAST_SKEW >= 0.0243  # the largest measured (benchmarks/results/start_skew.txt)


def test_a_subset_flight_starts_one_by_one(bundles, tmp_path: Path) -> None:
    """A grounded drone on the channel may still hold the flight's group mask from an earlier flight: the start of
    a subset flight is never broadcast. Refused before take-off here (no drones answer), the options it ran with
    are in the error's flight."""
    from uploader import run as run_module

    seen: list[str] = []
    original = run_module.Flight

    class Spy(original):  # type: ignore[misc, valid-type]
        def __init__(self, bundle, uris, options, **kw) -> None:
            seen.append(options.start_mode)
            raise RuntimeError("stop here")

    run_module.Flight = Spy
    try:
        names = [d.name for d in read_bundle(bundles["thesis4"]).drones]
        with pytest.raises(RuntimeError, match="stop here"):
            fly(bundles["thesis4"], [f"radio://0/80/2M/E7E7E7E70{i}" for i in range(4)], QUICK,
                run_dir=tmp_path / "run", only=[names[2], names[3]])
        with pytest.raises(RuntimeError, match="stop here"):
            fly(bundles["thesis4"], [f"radio://0/80/2M/E7E7E7E70{i}" for i in range(4)], QUICK,
                run_dir=tmp_path / "run2")
    finally:
        run_module.Flight = original
    assert seen == ["sequential", "broadcast"]
