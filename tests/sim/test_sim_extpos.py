"""External position over the real cflib: the simulated drone fuses extpos, extpose and the packed forms as its
position measurement (preset 'external'), and without them its estimate's variance grows."""

from __future__ import annotations

import struct
import time

import numpy as np
import pytest
from cflib.crtp.crtpstack import CRTPPacket

from sim.mocap import SimMocap

pytestmark = pytest.mark.realtime


def _stream(send, seconds: float, rate: float = 100.0) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        send()
        time.sleep(1.0 / rate)


def _raw(cf, channel: int, data: bytes) -> None:
    pk = CRTPPacket()
    pk.port, pk.channel, pk.data = 6, channel, data
    cf.send_packet(pk)


def test_extpos_is_the_position_measurement_and_its_absence_shows(make_swarm, connect) -> None:
    swarm = make_swarm(1, localisation="external", seed=3)
    scf = connect(swarm.uris[0])
    target = np.array([0.2, -0.1, 0.05])  # where the "motion capture" says the drone is (it sits at the origin)
    _stream(lambda: scf.cf.extpos.send_extpos(*target), 1.0)
    est = swarm.snapshot().est_pos[0]
    assert np.linalg.norm(est - target) < 0.01, est
    fused = swarm.swarm.estimator.variance[0].max()
    assert fused < 1e-4
    time.sleep(1.0)  # nothing arrives: the IMU alone, the variance grows
    assert swarm.swarm.estimator.variance[0].max() > 10 * fused


def test_extpose_and_packed_positions_are_fused_by_id(make_swarm, connect) -> None:
    swarm = make_swarm(2, localisation="external", seed=4)
    scf = connect(swarm.uris[1])
    mine, other = swarm.radio_id(1), swarm.radio_id(0)
    _stream(lambda: scf.cf.extpos.send_extpose(0.7, 0.1, 0.0, 0.0, 0.0, 0.0, 1.0), 1.2)
    assert np.linalg.norm(swarm.snapshot().est_pos[1] - [0.7, 0.1, 0.0]) < 0.02
    # channel 2: packed positions in mm, the item for another id ignored
    packed = struct.pack("<Bhhh", other, 5000, 5000, 5000) + struct.pack("<Bhhh", mine, 300, -200, 100)
    _stream(lambda: _raw(scf.cf, 2, packed), 2.5)  # the EKF's step response to a 0.5 m jump settles in ≈ 2 s
    assert np.linalg.norm(swarm.snapshot().est_pos[1] - [0.3, -0.2, 0.1]) < 0.02
    # generic channel, EXT_POSE_PACKED (type 9): id, mm, compressed quaternion
    pose = bytes([9]) + struct.pack("<BhhhI", mine, 500, 0, 0, 0)
    _stream(lambda: _raw(scf.cf, 1, pose), 2.5)
    assert np.linalg.norm(swarm.snapshot().est_pos[1] - [0.5, 0.0, 0.0]) < 0.02


def test_the_sim_mocap_sees_true_poses_late_and_noisy(make_swarm) -> None:
    swarm = make_swarm(2, localisation="external")
    mocap = SimMocap(swarm, ["a", "b"], noise=0.001, lose={1: 0.0})
    frames = [mocap.wait_frame() for _ in range(50)]
    assert all(set(f) == {"a"} for f in frames)  # b's motors have run 0 s ≥ 0 s: lost from the first frame
    pos = np.array([f["a"][0] for f in frames])
    assert 0.0003 < pos.std(axis=0).mean() < 0.003 and np.linalg.norm(pos.mean(axis=0)) < 0.002
    mocap.close()
    assert mocap.wait_frame() == {}
