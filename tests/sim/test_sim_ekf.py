"""The simulated firmware EKF on its own (no flight): attitude from the IMU and position updates, the flying mode's
use of the accelerometer, the firmware's outlier filters and the fusion of an external pose."""

from __future__ import annotations

import numpy as np
import pytest

from sim.estimator import KalmanEstimator, rotate_by
from sim.localisation import box_anchors, preset
from sim.params import GRAVITY

pytestmark = pytest.mark.timeout(60)

N = 4
HOVER = np.tile([0.5, -0.3, 1.0], (N, 1))
LEVEL = np.tile([1.0, 0.0, 0.0, 0.0], (N, 1))
STILL = np.tile([0.0, 0.0, GRAVITY], (N, 1))  # a level drone's specific force, hovering or on the floor


def _filter(localisation: str = "mocap", seed: int = 0) -> KalmanEstimator:
    est = KalmanEstimator(HOVER.copy(), LEVEL, preset(localisation), box_anchors([-2, -2, 0], [2, 2, 3]), 0.01,
                          np.random.default_rng(seed), 5)
    est.acc_bias[:], est.acc_scale[:], est.gyro_bias[:] = 0.0, 1.0, 0.0  # unbiased sensors unless a test says
    est.q[:], est.S[:, 3:] = LEVEL, 0.0  # and no tilt left from the biased sensors it was switched on with
    est._finalize()
    return est


def _run(est: KalmanEstimator, seconds: float, *, flying: bool, force: np.ndarray = STILL) -> None:
    """Hold every drone still at HOVER and level for `seconds`, feeding the filter its sensors."""
    fly = np.full(N, flying)
    for _ in range(round(seconds / est.dt)):
        est.step(HOVER, force, est.gyro(np.zeros((N, 3))), fly, fly)


def _tilt(est: KalmanEstimator) -> np.ndarray:
    """Per drone, the estimated attitude's tilt from level (deg): the angle of its body z from the world's."""
    return np.degrees(np.arccos(np.clip(est.rot[:, 2, 2], -1.0, 1.0)))


def _tilted(est: KalmanEstimator, degrees: float) -> None:
    est.q = rotate_by(est.q, np.tile([np.radians(degrees), 0.0, 0.0], (N, 1)))
    est.rot = np.stack([np.eye(3)] * N)
    est._finalize()  # the matrix follows the quaternion


def test_a_still_drone_keeps_level_with_a_biased_gyro() -> None:
    """On the floor the accelerometer sees gravity in all three axes: a gyro offset of 1 °/s per axis (the BMI088's
    uncalibrated zero-rate offset) would tilt the integrated attitude 14° in 10 s; the filter's estimate, started
    3° off, converges to a steady lag of about a degree instead (the filter has no gyro-bias state)."""
    est = _filter()
    est.gyro_bias[:] = np.radians([1.0, -1.0, 0.0])
    _tilted(est, 3.0)
    _run(est, 5.0, flying=False)
    halfway = _tilt(est)
    _run(est, 5.0, flying=False)
    assert np.all(_tilt(est) < 1.5), _tilt(est)
    assert np.all(np.abs(_tilt(est) - halfway) < 0.1)
    assert np.all(np.linalg.norm(est.S[:, :3] - HOVER, axis=1) < 0.01)


def test_a_tilt_error_in_flight_is_corrected_by_position_updates_alone() -> None:
    """Flying, the accelerometer measures thrust, not tilt: a tilt error shows only as the drift it would cause,
    which the position measurements see. With them it is corrected; without any (no extpos packets) it stays."""
    measured, blind = _filter("mocap"), _filter("external")
    for est in (measured, blind):
        _tilted(est, 2.0)
        _run(est, 5.0, flying=True)
    assert np.all(_tilt(measured) < 0.4), _tilt(measured)
    assert np.all(_tilt(blind) > 1.8), _tilt(blind)


def test_flying_the_accelerometer_is_used_along_thrust_only() -> None:
    """A sideways reading (0.5 m/s², e.g. an offset) tilts the estimate of a drone on the floor, which explains it
    by gravity, but not that of a flying one, whose filter uses the thrust axis alone."""
    sideways = STILL + np.array([0.5, 0.0, 0.0])
    ground, flying = _filter(), _filter()
    _run(ground, 5.0, flying=False, force=sideways)
    _run(flying, 5.0, flying=True, force=sideways)
    assert np.all(_tilt(ground) > 1.0), _tilt(ground)  # ≈ atan(0.5 / g) = 2.9° less what the reversion pulls back
    assert np.all(_tilt(flying) < 0.15), _tilt(flying)


def test_twr_outliers_are_rejected_as_the_loco_deck_does() -> None:
    """lpsTwrTag.c passes a range on only within 4 σ of the anchor's last 32 ranges: an empty history rejects the
    first, a settled one rejects a jump of 2 m; the estimate is not moved by it."""
    est = _filter("lps-twr")
    anchor = np.zeros(N, dtype=int)
    assert not est._twr_accept(anchor, np.full(N, 2.0)).any()
    rng = np.random.default_rng(1)
    for _ in range(40):
        est._twr_accept(anchor, 2.0 + 0.1 * rng.standard_normal(N))
    assert est._twr_accept(anchor, np.full(N, 2.1)).all()
    assert not est._twr_accept(anchor, np.full(N, 4.0)).any()

    est = _filter("lps-twr")
    _run(est, 4.0, flying=True)
    before = est.S[:, :3].copy()
    est.meas_bias[:] = 2.0  # every range of the next tick 2 m long
    _run(est, 0.01, flying=True)
    assert np.all(np.linalg.norm(est.S[:, :3] - before, axis=1) < 0.005)


def test_tdoa_outlier_integrator_opens_and_closes() -> None:
    """outlierFilterTdoa.c: impossible differences (longer than the anchors' baseline) are dropped; closed, a
    sample 1 m off is rejected; after a run of them the filter opens and lets everything through."""
    est = _filter("lps-tdoa")
    baseline = np.full(N, 4.0)
    assert not est._tdoa_accept(np.zeros(N), np.full(N, 5.0), baseline).any()
    for k in range(40):
        est.ticks = k
        est._tdoa_accept(np.zeros(N), np.ones(N), baseline)
    assert not est.tdoa_open.any()
    assert not est._tdoa_accept(np.ones(N), np.ones(N), baseline).any()
    for k in range(40, 80):
        est.ticks = k
        est._tdoa_accept(np.ones(N), np.ones(N), baseline)
    assert est.tdoa_open.all()
    assert est._tdoa_accept(np.ones(N), np.ones(N), baseline).all()


def test_an_external_pose_corrects_the_yaw_that_positions_cannot() -> None:
    """Hovering still, yaw is unobservable from positions: with extpos only a 10° yaw error stays, with extpose
    (the orientation as three attitude-error updates, σ locSrv.extQuatStdDev) it is corrected."""
    turned = np.tile([0.0, 0.0, np.radians(10.0)], (N, 1))
    for pose in (False, True):
        est = _filter("external")
        est.q = rotate_by(est.q, turned)
        est._finalize()
        for _ in range(200):
            for i in range(N):
                est.external(i, HOVER[i], 0.01, LEVEL[i] if pose else None)
            est.step(HOVER, STILL, est.gyro(np.zeros((N, 3))), np.ones(N, dtype=bool), np.ones(N, dtype=bool))
        yaw = np.degrees(2 * np.arctan2(est.q[:, 3], est.q[:, 0]))
        assert np.all(np.abs(yaw) < 0.5) if pose else np.all(np.abs(yaw) > 9.0), yaw
        assert np.all(np.linalg.norm(est.S[:, :3] - HOVER, axis=1) < 0.01)
