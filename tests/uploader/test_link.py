"""CrazyflieLink against simulated drones over cflib/UDP: every wait ends, with a reason naming the URI."""

from __future__ import annotations

import time

import numpy as np
import pytest

from sim.faults import Faults
from sim.server import SimSwarm, find_free_base_port
from uploader.errors import LinkError
from uploader.link import CrazyflieLink

pytestmark = pytest.mark.realtime


@pytest.fixture
def swarm():
    """Two simulated drones; drone 1 stops answering 1 s after start."""
    with SimSwarm(positions=np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]]), base_port=find_free_base_port(2),
                  noise=0.0, faults=Faults(silence={1: 1.0})) as sim:
        yield sim


def _connected(uri: str, timeout: float = 1.0) -> CrazyflieLink:
    link = CrazyflieLink(uri, timeout=timeout)
    link.connect()
    return link


def test_unreachable_port_fails_fast() -> None:
    link = CrazyflieLink(f"udp://127.0.0.1:{find_free_base_port(1)}", timeout=3.0)
    t0 = time.monotonic()
    with pytest.raises(LinkError, match=r"udp://127\.0\.0\.1:\d+: (connection failed|no answer)"):
        link.connect()
    assert time.monotonic() - t0 < 6.0  # the timeout plus closing the link (cflib joins its threads)


def test_a_drone_that_never_answers_times_out() -> None:
    with SimSwarm(positions=np.zeros((1, 3)), base_port=find_free_base_port(1),
                  faults=Faults(silence={0: 0.0})) as mute:
        link = CrazyflieLink(mute.uris[0], timeout=0.5)
        t0 = time.monotonic()
        with pytest.raises(LinkError, match=r"no answer within 0\.5 s"):
            link.connect()
        assert time.monotonic() - t0 < 4.0  # the timeout plus closing the link


def test_a_drone_that_falls_silent_times_out_instead_of_hanging(swarm) -> None:
    link = _connected(swarm.uris[1])
    try:
        link.start_logging(100)
        time.sleep(0.1)
        assert link.silent_for < 0.1
        time.sleep(max(0.0, 1.1 - swarm.clock()))
        with pytest.raises(LinkError, match=r"no answer within 1 s while setting hlCommander\.groupmask"):
            link.set_param("hlCommander.groupmask", 3)
        with pytest.raises(LinkError, match="trajectory upload stalled for 1 s"):
            link.write_trajectory(bytes(100))
        assert link.silent_for > 1.0  # no log packet since it fell silent
    finally:
        link.close()


def test_upload_read_back_params_and_logs(swarm) -> None:
    link = _connected(swarm.uris[0])
    try:
        assert link.trajectory_memory_size == 4096
        data = bytes(np.random.default_rng(1).integers(0, 256, 1000, dtype=np.uint8))
        seen: list[int] = []
        link.write_trajectory(data, seen.append)
        assert seen[-1] == 1000 and seen == sorted(seen) and len(seen) > 10
        assert link.read_trajectory(1000) == data
        assert bytes(swarm.swarm.memories[0][:1000]) == data
        with pytest.raises(LinkError, match="refused the trajectory write"):
            link.write_trajectory(bytes(4100))  # past the end of the memory: the drone answers EIO
        link.set_param("hlCommander.groupmask", 5)
        assert swarm.swarm.planners[0].group_mask == 5 and link.param("hlCommander.groupmask") == "5"
        with pytest.raises(LinkError, match="not in the drone's TOC"):
            link.set_param("nosuch.param", 1)
        assert link.has_param("kalman.resetEstimation") and not link.has_param("nosuch.param")
        samples: list[tuple[float, np.ndarray]] = []
        link.set_sink(lambda t, s: samples.append((t, s)))
        link.start_logging(10)
        time.sleep(0.5)
        link.set_sink(None)
        t, state = link.state
        assert np.allclose(state, [0, 0, 0, 0, 0, 0]) and abs(t - time.monotonic()) < 0.05
        assert 35 <= len(samples) <= 60  # 100 Hz for 0.5 s
        stamps = np.array([s[0] for s in samples])
        assert np.all(np.diff(stamps) > 0.005) and np.all(np.diff(stamps) < 0.03)
        health = link.health
        assert health.shape[1] == 4 and np.allclose(health[:, 3], 4.15, atol=0.01)
    finally:
        link.close()


def test_drones_refused_for_one_reason_are_named_together() -> None:
    from uploader.errors import PreflightError

    reasons = {str(i): f"radio://0/80/2M/E7E7E7E70{i}: Cannot find a Crazyradio Dongle" for i in range(1, 4)}
    reasons["4"] = "battery 3.50 V below 3.80 V"
    message = str(PreflightError(reasons))
    assert message == "drones 1, 2, 3: Cannot find a Crazyradio Dongle; drone 4: battery 3.50 V below 3.80 V"
    assert str(PreflightError({"1": reasons["1"]})) == f"drone 1: {reasons['1']}"
