"""The simulator against the real cflib over UDP: connection, params, trajectory memory, flight, group masks."""

from __future__ import annotations

import socket
import struct
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import _sim_figure8 as figure8
import numpy as np
import pytest
from _sim_helpers import WAIT, wait_for, within
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.mem import MemoryElement, Poly4D

from sim.planner import State

pytestmark = [pytest.mark.timeout(60), pytest.mark.realtime]


def _trajectory_memory(scf):
    mems = scf.cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
    assert len(mems) == 1 and mems[0].size == 4096
    return mems[0]


def _read_memory(scf, mem, length: int) -> bytes:
    done = threading.Event()
    got: list[bytes] = []

    def on_read(memory, addr, data) -> None:
        if memory.id == mem.id:
            got.append(bytes(data))
            done.set()

    scf.cf.mem.mem_read_cb.add_callback(on_read)
    scf.cf.mem.read(mem, 0, length)
    wait_for(done, "the memory read-back")
    return got[0]


def _pieces(n: int) -> list[Poly4D]:
    rng = np.random.default_rng(n)
    return [
        Poly4D(0.5 + i, *(Poly4D.Poly(list(rng.uniform(-1, 1, 8))) for _ in range(4)))
        for i in range(n)
    ]


def test_eight_drones_reach_fully_connected(make_swarm, connect) -> None:
    swarm = make_swarm(8, noise=0.0)
    with ThreadPoolExecutor(8) as pool:
        links = list(pool.map(connect, swarm.uris))
    assert all(scf.is_params_updated() for scf in links)
    for scf in links:
        assert scf.cf.platform.get_protocol_version() == 12
        assert scf.cf.log.toc.get_element_by_complete_name("stateEstimate.x") is not None


def test_params_set_and_read_back(make_swarm, connect) -> None:
    swarm = make_swarm(1)
    scf = connect(swarm.uris[0])
    updated = threading.Event()
    scf.cf.param.add_update_callback(group="ring", name="effect", cb=lambda name, value: updated.set())
    scf.cf.param.set_value("ring.effect", 13)
    scf.cf.param.set_value("hlCommander.vtoff", 0.75)
    wait_for(updated, "the write echo of ring.effect")
    within(WAIT, scf.close_link)
    again = connect(swarm.uris[0])  # a fresh connection reads every value from the simulator
    assert int(again.cf.param.get_value("ring.effect")) == 13
    assert float(again.cf.param.get_value("hlCommander.vtoff")) == pytest.approx(0.75)
    assert int(again.cf.param.get_value("deck.bcLoco")) == 1


def test_trajectory_memory_reads_back_byte_exact(make_swarm, connect) -> None:
    scf = connect(make_swarm(1).uris[0])
    mem = _trajectory_memory(scf)
    mem.trajectory = _pieces(31)
    expected = b"".join(bytes(p.pack()) for p in mem.trajectory)
    assert len(expected) == 31 * 132
    assert within(WAIT, mem.write_data_sync)
    assert _read_memory(scf, mem, len(expected)) == expected


def test_upload_larger_than_memory_fails(make_swarm, connect) -> None:
    scf = connect(make_swarm(1).uris[0])
    mem = _trajectory_memory(scf)
    mem.trajectory = _pieces(32)  # 4224 bytes > 4096
    assert not within(WAIT, mem.write_data_sync)


def test_figure8_logged_estimate_follows_the_polynomial(make_swarm, connect) -> None:
    swarm = make_swarm(1, noise=0.0)
    scf = connect(swarm.uris[0])
    cf = scf.cf
    mem = _trajectory_memory(scf)
    written = threading.Event()
    cf.mem.mem_write_cb.add_callback(lambda memory, addr: written.set())
    cf.mem.write(mem, 0, figure8.poly4d_bytes())
    wait_for(written, "the trajectory upload")

    samples: list[tuple[int, float, float, float, float]] = []
    config = LogConfig("flight", period_in_ms=10)
    for name in ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "motor.m1"):
        config.add_variable(name)
    cf.log.add_config(config)
    config.data_received_cb.add_callback(
        lambda ts, d, _: samples.append(
            (ts, d["stateEstimate.x"], d["stateEstimate.y"], d["stateEstimate.z"], d["motor.m1"])
        )
    )
    config.start()
    hlc = cf.high_level_commander
    hlc.define_trajectory(1, 0, figure8.PIECES)
    hlc.takeoff(figure8.HEIGHT, 2.0)
    time.sleep(2.5)
    t_start = swarm.clock()
    hlc.start_trajectory(1)
    time.sleep(figure8.DURATION + 0.3)
    (t_begin,) = swarm.plan_starts()  # when the drone received start_trajectory
    assert t_begin is not None and abs(t_begin - t_start) < 0.3
    hlc.land(0.0, 1.5)
    time.sleep(2.0)
    config.stop()

    log = np.array(samples)
    tau = log[:, 0] / 1000.0 - t_begin
    flying = (tau >= 0) & (tau <= figure8.DURATION)
    assert flying.sum() > 0.8 * figure8.DURATION * 100
    error = np.linalg.norm(log[flying, 1:4] - figure8.position(tau[flying]), axis=1)
    assert error.mean() < 0.02
    assert log[-1, 3] == pytest.approx(0.0, abs=0.01)  # landed
    assert np.all(log[-10:, 4] == 0)  # motors off
    assert swarm.snapshot().states == (State.IDLE,)


def test_group_masks_select_drones(make_swarm, connect) -> None:
    swarm = make_swarm(3, noise=0.0)
    links = [connect(uri) for uri in swarm.uris]
    for scf, mask in zip(links, (0b01, 0b10, 0b11), strict=True):
        scf.cf.high_level_commander.set_group_mask(mask)
    for scf in links:
        scf.cf.high_level_commander.takeoff(0.5, 1.0, group_mask=0b10)
    time.sleep(1.5)
    heights = swarm.snapshot().pos[:, 2]
    assert heights[0] == 0.0
    assert heights[1] == pytest.approx(0.5, abs=0.03)
    assert heights[2] == pytest.approx(0.5, abs=0.03)
    assert int(links[1].cf.param.get_value("hlCommander.groupmask")) in (0, 0b10)  # cached at connect
    for scf in links:
        scf.cf.high_level_commander.stop(group_mask=0b01)
    time.sleep(0.2)
    assert swarm.snapshot().motors_on.tolist() == [False, True, False]


def test_one_broadcast_datagram_reaches_every_drone_at_once_unanswered(make_swarm, connect) -> None:
    swarm = make_swarm(3, noise=0.0)
    links = [connect(uri) for uri in swarm.uris]
    for scf, mask in zip(links, (0b01, 0b10, 0b11), strict=True):
        scf.cf.high_level_commander.set_group_mask(mask)
    time.sleep(0.1)
    assert swarm.broadcast_uri is not None and swarm.broadcast_uri not in swarm.uris
    host, port = swarm.broadcast_uri.removeprefix("udp://").split(":")
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.settimeout(0.3)
    try:
        takeoff = struct.pack("<BBff?f", 7, 0b10, 0.5, 0.0, False, 1.0)  # takeoff_2 to group 0b10, port 8 channel 0
        sender.sendto(bytes([0x8C]) + takeoff, (host, int(port)))
        with pytest.raises(TimeoutError):
            sender.recvfrom(64)  # a broadcast is never acknowledged
    finally:
        sender.close()
    time.sleep(1.2)
    starts = swarm.plan_starts()
    assert starts[0] is None  # not in the group
    assert starts[1] is not None and starts[1] == starts[2]  # one datagram, one instant
    assert swarm.snapshot().pos[1:, 2] == pytest.approx([0.5, 0.5], abs=0.03)


def test_zero_setpoint_on_close_cuts_motors(make_swarm, connect) -> None:
    swarm = make_swarm(1, noise=0.0)
    scf = connect(swarm.uris[0])
    scf.cf.high_level_commander.takeoff(0.5, 1.0)
    time.sleep(0.5)
    assert swarm.snapshot().motors_on[0]
    scf.cf.commander.send_setpoint(0, 0, 0, 0)
    time.sleep(0.1)
    assert not swarm.snapshot().motors_on[0]


def test_supervisor_reports_flight_and_disarm_cuts_motors(make_swarm, connect) -> None:
    swarm = make_swarm(1, noise=0.0)
    cf = connect(swarm.uris[0]).cf
    assert within(WAIT, lambda: cf.supervisor.is_armed) and not within(WAIT, lambda: cf.supervisor.is_flying)
    cf.high_level_commander.takeoff(0.5, 1.0)
    time.sleep(0.3)
    assert within(WAIT, lambda: cf.supervisor.is_flying)
    assert within(WAIT, lambda: cf.supervisor.hl_control_active)
    time.sleep(1.0)
    assert within(WAIT, lambda: cf.supervisor.hl_traj_finished)
    cf.supervisor.send_arming_request(False)
    time.sleep(0.3)
    assert not within(WAIT, lambda: cf.supervisor.is_armed)
    assert not swarm.snapshot().motors_on[0]


def test_truth_keeps_the_simulated_clock_when_a_tick_runs_late(make_swarm) -> None:
    """A tick run late (a loaded machine) is still the state at its own simulated instant: the truth log is stamped
    on the clock the drones' log packets use, one planner period apart, so it lines up with the logged estimate."""
    swarm = make_swarm(1)
    tick, calls = swarm.swarm.tick, [0]

    def slow_tick() -> None:
        calls[0] += 1
        if calls[0] == 20:
            time.sleep(0.1)  # well under the simulator's skip-ahead lag: it catches up instead
        tick()

    swarm.swarm.tick = slow_tick
    time.sleep(0.5)
    truth = swarm.truth()
    assert calls[0] > 40 and len(truth.unix) > 40
    assert np.allclose(np.diff(truth.unix), swarm.swarm.period, atol=1e-6)


def test_a_late_simulation_catches_up_and_its_clock_never_jumps(make_swarm, connect) -> None:
    """Ticks held up far longer than a tick (the whole simulator descheduled on a loaded machine) make the drone's
    data late, never its clock: the log timestamps stay one period apart, the simulation catches up with wall time
    (it used to skip ahead, leaving the drones' clocks behind the PC's for good), the lag is reported, and a
    command sent while the simulation is behind acts at the instant it was sent."""
    swarm = make_swarm(1, noise=0.0)
    cf = connect(swarm.uris[0]).cf
    stalls: list[int] = []
    tick = swarm.swarm.tick

    def late_tick() -> None:
        if stalls and swarm.swarm.ticks == stalls[0]:
            stalls.pop(0)
            time.sleep(0.4)  # past the 0.25 s after which the simulator used to skip ahead
        tick()

    samples: list[tuple[int, float]] = []
    config = LogConfig("clock", period_in_ms=10)
    config.add_variable("stateEstimate.z")
    cf.log.add_config(config)
    config.data_received_cb.add_callback(lambda ts, _d, _c: samples.append((ts, time.monotonic())))
    config.start()
    wait_for_samples = time.monotonic() + WAIT
    while len(samples) < 20 and time.monotonic() < wait_for_samples:
        time.sleep(0.01)
    swarm.swarm.tick = late_tick
    now = swarm.swarm.ticks
    stalls.extend([now + 10, now + 60, now + 110])
    while stalls and time.monotonic() < wait_for_samples + WAIT:
        time.sleep(0.01)
    time.sleep(0.1)
    sent = swarm.clock()
    cf.high_level_commander.takeoff(0.5, 1.0)  # sent while the simulation is still catching up
    caught_up = time.monotonic() + WAIT
    while (lag := swarm.load()[1] - swarm.load()[0]) > 0.05 and time.monotonic() < caught_up:
        time.sleep(0.01)
    time.sleep(0.2)
    config.stop()

    assert not stalls and lag <= 0.05, f"still {lag:.2f} s behind wall time"  # caught up, not skipped ahead
    (t_begin,) = swarm.plan_starts()
    assert t_begin is not None and abs(t_begin - sent) < 0.05  # the take-off acted when it was sent
    stamps = np.array([ts for ts, _ in samples]) / 1000.0
    assert np.allclose(np.diff(stamps), 0.01, atol=1e-6)  # the drone's clock ran on, tick by tick
    arrival = np.array([a for _, a in samples])
    offset = arrival - stamps  # PC - drone: the latency on top of a constant; the drone clock kept pace with the PC
    assert np.median(offset[-10:]) - offset.min() < 0.2
    lagged = swarm.lag()
    assert lagged.matters and lagged.worst > 0.35 and lagged.behind > 0.3
