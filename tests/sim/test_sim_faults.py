"""Faults on demand over UDP: a drone that falls silent, packet loss, a low battery, a misplaced start."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from _sim_helpers import wait_for
from cflib.crazyflie.log import LogConfig

from core.errors import InputError
from sim.faults import Faults
from sim.server import SimSwarm, find_free_base_port
from sim.swarm import Swarm

pytestmark = [pytest.mark.timeout(60), pytest.mark.realtime]


def _log(scf, names: tuple[str, ...], samples: list) -> LogConfig:
    config = LogConfig("faults", period_in_ms=50)
    for name in names:
        config.add_variable(name)
    scf.cf.log.add_config(config)
    config.data_received_cb.add_callback(lambda ts, data, _: samples.append((ts, data)))
    config.start()
    return config


def test_silenced_drone_stops_answering_and_logging(make_swarm, connect) -> None:
    swarm = make_swarm(2, faults=Faults(silence={1: 1.5}))
    quiet, healthy = connect(swarm.uris[1]), connect(swarm.uris[0])
    samples: list = []
    _log(quiet, ("pm.vbat",), samples)
    while swarm.clock() < 1.6:
        time.sleep(0.05)
    count = len(samples)
    assert count > 0
    answered = {uri: threading.Event() for uri in swarm.uris}
    for scf, uri in ((quiet, swarm.uris[1]), (healthy, swarm.uris[0])):
        scf.cf.param.add_update_callback(group="ring", name="effect", cb=lambda *_, u=uri: answered[u].set())
        scf.cf.param.request_param_update("ring.effect")
    wait_for(answered[swarm.uris[0]], "the healthy drone's parameter")
    assert not answered[swarm.uris[1]].wait(1.0)
    assert len(samples) == count


def test_packet_loss_drops_requests_and_replies() -> None:
    base = find_free_base_port(1)
    with SimSwarm(1, base_port=base, faults=Faults(packet_loss=0.5)), socket.socket(
        socket.AF_INET, socket.SOCK_DGRAM
    ) as probe:
        probe.connect(("127.0.0.1", base))
        probe.settimeout(0.5)
        for _ in range(400):
            probe.send(b"\xff")  # cflib's scan probe; a healthy drone answers every one
            time.sleep(0.0005)
        replies = 0
        try:
            while True:
                assert probe.recv(64) == b"\xff"
                replies += 1
        except TimeoutError:
            pass
    assert 0.15 < replies / 400 < 0.35  # both ways: 0.5 × 0.5


def test_low_battery_is_reported(make_swarm, connect) -> None:
    swarm = make_swarm(2, faults=Faults(vbat={1: 3.05}))
    samples: list = []
    _log(connect(swarm.uris[1]), ("pm.vbat",), samples)
    healthy: list = []
    _log(connect(swarm.uris[0]), ("pm.vbat",), healthy)
    time.sleep(0.3)
    assert samples and all(data["pm.vbat"] == pytest.approx(3.05) for _, data in samples)
    assert healthy and all(data["pm.vbat"] > 4.0 for _, data in healthy)


def test_start_offset_places_the_drone_away_from_the_plan(make_swarm, connect) -> None:
    positions = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    swarm = make_swarm(2, positions=positions, noise=0.0, faults=Faults(start_offset={1: (0.2, -0.1, 0.0)}))
    samples: list = []
    _log(connect(swarm.uris[1]), ("stateEstimate.x", "stateEstimate.y"), samples)
    time.sleep(0.3)
    assert swarm.snapshot().pos[1] == pytest.approx([1.2, -0.1, 0.0])
    _, data = samples[-1]
    assert (data["stateEstimate.x"], data["stateEstimate.y"]) == pytest.approx((1.2, -0.1), abs=1e-6)


def test_faults_naming_missing_drones_are_refused() -> None:
    with pytest.raises(InputError, match="silence"):
        Swarm(np.zeros((2, 3)), faults=Faults(silence={5: 1.0}))
    with pytest.raises(InputError, match="packet_loss"):
        Faults(packet_loss=1.5)


def test_a_lost_start_never_reaches_its_drone_and_sim_tstart_reports_the_others(make_swarm, connect) -> None:
    """lose_start drops drone 1's start-trajectory: it keeps idling, while drone 0 starts and logs the moment it
    did (sim.tStart, its own clock: the log timestamps' clock, s)."""
    swarm = make_swarm(2, noise=0.0, faults=Faults(lose_start=frozenset({1})))
    hold = np.zeros(33, dtype="<f4")
    hold[32] = 1.0  # one piece holding (0, 0, 0) for a second
    samples: dict[int, list] = {0: [], 1: []}
    links = [connect(uri) for uri in swarm.uris]
    for i, scf in enumerate(links):
        swarm.swarm.memories[i][: hold.nbytes] = hold.tobytes()
        _log(scf, ("sim.tStart",), samples[i])
        scf.cf.high_level_commander.define_trajectory(1, 0, 1)
    time.sleep(0.3)
    sent = swarm.clock()
    for scf in links:
        scf.cf.high_level_commander.start_trajectory(1)
    time.sleep(0.4)
    started = [s[-1][1]["sim.tStart"] for s in (samples[0], samples[1])]
    assert started[0] == pytest.approx(sent, abs=0.05) and started[1] == -1.0
    assert [p.trajectory_started for p in swarm.swarm.planners] == [pytest.approx(started[0], abs=1e-4), -1.0]
