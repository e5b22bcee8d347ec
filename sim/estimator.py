"""The state estimate: the firmware's error-state extended Kalman filter, batched over all drones as numpy arrays.

In the manner of kalman_core.c (Mueller et al. 2015; Mueller, Hehn, D'Andrea 2016), per drone: the state is the
world position, the body-frame velocity and three attitude errors around a nominal quaternion (9 states, P (9, 9)).
Every planner tick (100 Hz, the firmware's PREDICT_RATE) it predicts from a simulated BMI088 gyro and accelerometer
(their readings averaged over the tick, as the firmware's sub-samplers do). While flying (motors over idle within
the last 2 s, supervisor.c) only the accelerometer's thrust axis is used, since it measures thrust, not tilt; on the
ground all three axes are, and the attitude reverts slowly to its initial level quaternion (attitudeReversion).
Process noise is added as the firmware adds it on each 1 kHz loop, (procNoiseAcc · 1 ms)² per loop. Then the
localisation system's measurements (`sim.localisation`) are fused as scalar updates with the firmware's σ:
positions (mm_position.c), ranges (mm_distance.c, after lpsTwrTag.c's outlier rejection) or range differences
(mm_tdoa.c with outlierFilterTdoa.c's integrator), and the extpos/extpose packets received over the link
(`external`, crtp_localization_service.c: the pose's orientation as three attitude-error updates, mm_pose.c).
After the updates the attitude error is moved into the quaternion and its covariance rotated (kalmanCoreFinalize;
as there, an error below 0.1 mrad on every axis is dropped, not applied: small tilt errors in flight stay); the
covariance is kept symmetric and bounded (1e-6 ≤ diagonal, entries ≤ 100) and a state out of bounds (|position|
> 100 m, |velocity| > 10 m/s, kalman_supervisor.c) restarts the filter. The controller sees the filter's position,
velocity and attitude, held between ticks as the firmware's stabilizer sees them, and the gyro's rates at 500 Hz.
The simulated drones were switched on a while ago: their filters start after 3 s on the floor (SWITCHED_ON).
kalman.resetEstimation restarts one at the true position with σ 0.1 m, as if kalman.initialX/Y/Z had been set to
the pad (the firmware's default 100 m sideways leaves a post-reset transient of tens of centimetres with Loco,
which the uploader's variance-only convergence check does not wait out); velocity and attitude σ are the firmware's.
`ExactEstimator` is the ideal drone's (noise 0): the true state at every step.

The IMU (Bosch BMI088 data sheet BST-BMI088-DS001, typical values): gyro noise density 0.014 °/s/√Hz after the
firmware's 80 Hz low-pass; zero-rate offset ±1 °/s, which the firmware's still-calibration removes (sensors_
bmi088_bmp3xx.c), leaving the calibration's own residual (the gyro's noise in its 116 Hz band averaged over the
512 still samples: σ 0.014 °/s; its drift with temperature, 0.015 °/s/K, is left out); accelerometer noise
density 175 µg/√Hz and zero-g offset ±20 mg (taken as 2 σ: σ 10 mg per axis), of which the firmware's accScale
calibration at rest removes the vertical part at hover (simulated as the firmware does it, a scale so the still
reading is 1 g); on the floor the horizontal offset tilts the estimate (the filter explains it by gravity).
Propeller vibration adds to the accelerometer in flight (ACC_VIBRATION, an assumption: σ 0.1 m/s² per 10 ms mean
after the 30 Hz low-pass). Which figures these choices calibrate to: sim.localisation.CALIBRATION.
"""

from __future__ import annotations

import numpy as np

from sim.controller import cross
from sim.dynamics import quat_multiply, quat_to_rot
from sim.localisation import Localisation, Measures
from sim.params import GRAVITY

# The firmware's filter settings (kalman_core_params_defaults.h, estimator_kalman.c, lpsTwrTag.c, mm_*.c).
PROC_NOISE_ACC = np.array([0.5, 0.5, 1.0])  # m/s², procNoiseAcc_xy, _xy, _z
MEAS_NOISE_GYRO = np.array([0.1, 0.1, 0.1])  # rad/s, measNoiseGyro_rollpitch, _rollpitch, _yaw
LOOP_HZ = 1000  # the estimator task's loop, where process noise is added
INITIAL_SIGMA = np.array([0.1, 0.1, 0.1, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01])  # m (the pad), m/s, rad: a reset
ATTITUDE_REVERSION = 0.001  # per prediction, on the ground (the Lighthouse deck turns it off)
MAX_COVARIANCE, MIN_COVARIANCE = 100.0, 1e-6
SYMMETRISE_EVERY = 100  # ticks between removals of P's rounding asymmetry (the firmware does it every update)
MAX_POSITION, MAX_VELOCITY = 100.0, 10.0  # m, m/s: kalman_supervisor.c's bounds
EXT_QUAT_STD = 4.5e-3  # rad, locSrv.extQuatStdDev
SWITCHED_ON = 3.0  # s the simulated drones' filters have run before the simulation starts
FLYING_HYSTERESIS = 2.0  # s of low thrust before the supervisor says the drone no longer flies
TWR_HISTORY, TWR_OUTLIER = 32, 4.0  # lpsTwrTag.c: ranges kept per anchor, rejection at 4 σ of them
TDOA_INTEGRATOR = 300.0  # ms, outlierFilterTdoa.c's integrator; it opens below 10 %, closes above 90 %

# The simulated BMI088 (see the module docstring for the sources).
GYRO_DENSITY = np.radians(0.014)  # rad/s/√Hz
GYRO_BANDWIDTH = 80.0  # Hz, the firmware's gyro low-pass cut-off
GYRO_BIAS = np.radians(0.014)  # rad/s, σ per axis of the offset the still-calibration leaves
ACC_DENSITY = 175e-6 * GRAVITY  # m/s²/√Hz
ACC_BIAS = 0.010 * GRAVITY  # m/s², σ per axis of the zero-g offset (the data sheet's typical ±20 mg as 2 σ)
ACC_VIBRATION = 0.1  # m/s², σ of the propellers' vibration in a 10 ms mean while the motors run (assumed)

_SKEW = np.zeros((3, 3, 3))  # v @ _SKEW = [v]×, the cross-product matrix
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _SKEW[_k, _i, _j], _SKEW[_k, _j, _i] = -1.0, 1.0
_SKEW9 = _SKEW.reshape(3, 9)
_DIAGONAL = slice(None, None, 10)  # the diagonal of a flattened 9 × 9 matrix


def _norm(v: np.ndarray) -> np.ndarray:
    """Lengths (n,) of rows (n, 3)."""
    return np.sqrt((v * v).sum(axis=1))


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices (n, 3, 3) of rows (n, 3): skew(a) @ b = a × b."""
    return (v @ _SKEW9).reshape(len(v), 3, 3)


def rotate_by(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """q ⊗ exp(v): the quaternions (n, 4) turned by the body-frame rotation vectors v (n, 3), renormalised."""
    angle = np.sqrt((v * v).sum(axis=1)) + 1e-6
    dq = np.empty_like(q)
    dq[:, 0] = np.cos(0.5 * angle)
    dq[:, 1:] = (np.sin(0.5 * angle) / angle)[:, None] * v
    out = quat_multiply(q, dq)
    return out / np.sqrt((out * out).sum(axis=1))[:, None]


def _scalar_update(S: np.ndarray, P: np.ndarray, ph: np.ndarray, innovation: np.ndarray, var: np.ndarray,
                   accept: np.ndarray | None = None) -> None:
    """kalmanCoreScalarUpdate in place on states S (n, 9) and covariances P (n, 9, 9), given P hᵀ (n, 9), the
    innovations (n,) and h P hᵀ + R (n,); only the drones in `accept` (n,) if given."""
    gain = ph / var[:, None]
    if accept is not None:
        gain *= accept[:, None]
    S += gain * innovation[:, None]
    P -= gain[:, :, None] * ph[:, None, :]


def _rotation_jacobian(d: np.ndarray) -> np.ndarray:
    """I − [d]× + [d]×²/2 (n, 3, 3), with [d]×² = d dᵀ − |d|² I: the second-order covariance rotation of Mueller,
    Hehn and D'Andrea 2016 for half-angles d (n, 3)."""
    J = 0.5 * d[:, :, None] * d[:, None, :] - skew(d)
    J.reshape(len(d), 9)[:, ::4] += (1.0 - 0.5 * (d * d).sum(axis=1))[:, None]
    return J


class ExactEstimator:
    """The ideal drone's estimate: exactly the true state (zero variance)."""

    def __init__(self, n: int) -> None:
        self.variance = np.zeros((n, 3))

    def reset(self, which: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> None:
        """Nothing to forget."""

    def external(self, drone: int, pos: np.ndarray, sigma: float, quat: np.ndarray | None = None) -> None:
        """The exact estimate needs no external position."""


class KalmanEstimator:
    """The firmware's error-state EKF for n drones, with their simulated IMUs and one localisation system.

    `S` (n, 9) is [world position, body velocity, attitude error], `q` (n, 4) the nominal attitude (w, x, y, z),
    `rot` its matrix, `P` (n, 9, 9) the covariance. One seeded generator drives every simulated sensor error.
    """

    def __init__(self, pos: np.ndarray, quat: np.ndarray, loc: Localisation, anchors: np.ndarray, dt: float,
                 rng: np.random.Generator, substeps: int) -> None:
        n = len(pos)
        self.loc, self.anchors, self.dt, self.rng = loc, anchors, dt, rng
        self.ticks = 0
        self.S = np.zeros((n, 9))
        self.q = np.zeros((n, 4))
        self.q0 = np.zeros((n, 4))
        self.rot = np.zeros((n, 3, 3))
        self.P = np.zeros((n, 9, 9))
        self._A = np.tile(np.eye(9), (n, 1, 1))  # the prediction's Jacobian, its constant parts set once
        self.reset(np.ones(n, dtype=bool), pos, quat)
        loops = max(1, round(dt * LOOP_HZ))
        step = dt / loops
        self.Q = loops * np.concatenate([PROC_NOISE_ACC * step * step, PROC_NOISE_ACC * step,
                                         MEAS_NOISE_GYRO * step]) ** 2  # diagonal added per tick
        # the IMUs: biases, the accelerometer's calibration scale at rest, the gyro's noise per controller sample
        self.gyro_bias = rng.normal(0.0, GYRO_BIAS, size=(n, 3))
        self.acc_bias = rng.normal(0.0, ACC_BIAS, size=(n, 3))
        still = self.acc_bias + GRAVITY * np.array([0.0, 0.0, 1.0])
        self.acc_scale = np.sqrt((still * still).sum(axis=1)) / GRAVITY
        self.gyro_sigma = GYRO_DENSITY * np.sqrt(GYRO_BANDWIDTH * np.pi / 2)
        self.acc_sigma = ACC_DENSITY / np.sqrt(2 * dt)
        self.substeps = substeps
        self._gyro_noise, self._gyro_next = np.zeros((0, n, 3)), 0
        # the localisation system's true errors and the firmware's outlier filters
        width = 3 if loc.measures in (Measures.POSITION, Measures.EXTERNAL) else len(anchors)
        self.meas_bias = rng.normal(0.0, loc.bias, size=(n, width))
        self.history = np.repeat(pos[None], loc.latency + 1, axis=0)  # ring of the last true positions
        k = len(anchors)
        self.twr_ranges = np.zeros((n, k, TWR_HISTORY))
        self.twr_next = np.zeros((n, k), dtype=int)
        self.tdoa_integrator = np.zeros(n)
        self.tdoa_open = np.ones(n, dtype=bool)
        self.tdoa_last_ms = np.zeros(n)
        self._drone = np.arange(n)
        self._external: list[tuple[int, np.ndarray, float, np.ndarray | None]] = []  # received since the last tick
        self._switched_on(pos, quat)

    def _switched_on(self, pos: np.ndarray, quat: np.ndarray) -> None:
        """The drones were switched on a while ago: SWITCHED_ON s of the filter running on the floor, still, so
        its covariance has settled from the initial σ (the attitude's takes seconds)."""
        force = np.einsum("nji,j->ni", quat_to_rot(quat), np.array([0.0, 0.0, GRAVITY]))
        still, zero = np.zeros(len(pos), dtype=bool), np.zeros((len(pos), 3))
        for _ in range(round(SWITCHED_ON / self.dt)):
            self.step(pos, force, self.gyro(zero), still, still)

    @property
    def variance(self) -> np.ndarray:
        """Position variances (n, 3) m², logged as kalman.varPX/Y/Z."""
        return np.diagonal(self.P, axis1=1, axis2=2)[:, :3]

    @property
    def velocity(self) -> np.ndarray:
        """World-frame velocity estimates (n, 3) m/s (the body velocity turned by the attitude)."""
        return np.einsum("nij,nj->ni", self.rot, self.S[:, 3:6])

    def reset(self, which: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> None:
        """kalman.resetEstimation: restart the selected drones' filters at their true position, at rest, level at
        their true yaw, with INITIAL_SIGMA."""
        w, z = quat[which, 0], quat[which, 3]
        half = 0.5 * np.arctan2(2 * (w * z + quat[which, 1] * quat[which, 2]),
                                1 - 2 * (quat[which, 2] ** 2 + z * z))
        level = np.zeros((len(half), 4))
        level[:, 0], level[:, 3] = np.cos(half), np.sin(half)
        self.S[which] = 0.0
        self.S[which, :3] = pos[which]
        self.q[which] = self.q0[which] = level
        self.rot[which] = quat_to_rot(level)
        self.P[which] = np.diag(INITIAL_SIGMA**2)

    def external(self, drone: int, pos: np.ndarray, sigma: float, quat: np.ndarray | None = None) -> None:
        """An external position (m) received for `drone` with the σ (m) its locSrv.extPosStdDev says, and for a
        pose its orientation (w, x, y, z); fused at the next tick."""
        self._external.append((drone, np.asarray(pos, dtype=float), float(sigma),
                               None if quat is None else np.asarray(quat, dtype=float)))

    def gyro(self, omega: np.ndarray) -> np.ndarray:
        """One 500 Hz gyro reading (n, 3) rad/s of the true body rates `omega`: what the controller and, averaged
        over the tick, the filter get."""
        k = self._gyro_next
        if k == len(self._gyro_noise):  # a tick's worth of readings' noise drawn at once
            self._gyro_noise, k = self.gyro_sigma * self.rng.standard_normal((self.substeps, *omega.shape)), 0
        self._gyro_next = k + 1
        return omega + self.gyro_bias + self._gyro_noise[k]

    def step(self, pos: np.ndarray, force: np.ndarray, gyro: np.ndarray, flying: np.ndarray,
             motors_on: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One 100 Hz tick: predict with the accelerometer (the true specific force `force` (n, 3) m/s², body
        frame, mean over the tick, read by the simulated sensor here) and the mean gyro reading `gyro` (n, 3),
        flying or not (n,) as the supervisor says; fuse what the localisation system measured of the true `pos`
        (n, 3) and the external positions received; move the attitude error into the quaternion. `motors_on`
        (n,) adds the propellers' vibration. Returns the estimated position and world velocity (n, 3)."""
        slots = len(self.history)
        self.history[self.ticks % slots] = pos
        noise = self.acc_sigma + ACC_VIBRATION * motors_on
        acc = (force + self.acc_bias + noise[:, None] * self.rng.standard_normal(force.shape)) / self.acc_scale[:, None]
        self._predict(acc, gyro, flying)
        self.P.reshape(-1, 81)[:, _DIAGONAL] += self.Q
        if self._external:
            self._fuse_external()
        if self.loc.measures is not Measures.EXTERNAL and self.ticks % self.loc.every == 0:
            self._measure(self.history[(self.ticks + 1) % slots])  # `latency` ticks old
        self._finalize()
        self.ticks += 1
        return self.S[:, :3].copy(), self.velocity

    def _predict(self, acc: np.ndarray, gyro: np.ndarray, flying: np.ndarray) -> None:
        """predictDt: the linearised dynamics push P forward, then the state is integrated (kalman_core.c)."""
        dt, R = self.dt, self.rot
        p = self.S[:, 3:6]
        A = self._A  # the identity outside the blocks set here
        A[:, 0:3, 3:6] = R * dt
        A[:, 0:3, 6:9] = -(R @ skew(p)) * dt  # position from attitude error
        A[:, 3:6, 3:6] = np.eye(3) - skew(gyro) * dt  # body velocity from body velocity (the firmware's drag is 0)
        A[:, 3:6, 6:9] = -GRAVITY * dt * skew(R[:, 2, :])  # body velocity from attitude error (gravity's tilt)
        A[:, 6:9, 6:9] = _rotation_jacobian(0.5 * dt * gyro)
        self.P = A @ self.P @ np.transpose(A, (0, 2, 1))

        used = acc.copy()
        used[:, :2] *= ~flying[:, None]  # flying: the accelerometer measures thrust, along the body's z only
        step = p * dt + 0.5 * dt * dt * used
        self.S[:, :3] += (R @ step[:, :, None])[:, :, 0]
        self.S[:, 2] -= 0.5 * GRAVITY * dt * dt
        self.S[:, 3:6] = p + dt * (used - cross(gyro, p) - GRAVITY * R[:, 2, :])
        q = rotate_by(self.q, gyro * dt)
        ground = ~flying
        if ground.any():
            q[ground] = (1.0 - ATTITUDE_REVERSION) * q[ground] + ATTITUDE_REVERSION * self.q0[ground]
            q[ground] /= np.sqrt((q[ground] ** 2).sum(axis=1))[:, None]
        self.q = q

    def _update(self, h: np.ndarray, innovation: np.ndarray, sigma: float | np.ndarray,
                accept: np.ndarray | None = None) -> None:
        """kalmanCoreScalarUpdate of every drone at once: rows h (n, 9), innovations (n,); only the drones in
        `accept` (n,) if given."""
        ph = np.einsum("nij,nj->ni", self.P, h)
        self._gain(ph, innovation, sigma, np.einsum("ni,ni->n", h, ph), accept)

    def _gain(self, ph: np.ndarray, innovation: np.ndarray, sigma: float | np.ndarray, hph: np.ndarray,
              accept: np.ndarray | None = None) -> None:
        """Apply a scalar update given P hᵀ (n, 9) and h P hᵀ (n,)."""
        _scalar_update(self.S, self.P, ph, innovation, hph + sigma * sigma, accept)

    def _wander(self) -> None:
        """Advance the measurement bias's Ornstein–Uhlenbeck walk by one update."""
        if not np.isfinite(self.loc.bias_time) or self.loc.bias == 0:
            return
        decay = np.exp(-self.dt * self.loc.every / self.loc.bias_time)
        shock = self.rng.standard_normal(self.meas_bias.shape)
        self.meas_bias = decay * self.meas_bias + self.loc.bias * np.sqrt(1.0 - decay**2) * shock

    def _measure(self, truth: np.ndarray) -> None:
        loc = self.loc
        self._wander()
        n = len(truth)
        if loc.measures is Measures.POSITION:
            z = truth + self.meas_bias + loc.noise * self.rng.standard_normal(truth.shape)
            for axis in range(3):  # mm_position.c: h = e_axis, so P hᵀ is a column of P
                self._gain(self.P[:, :, axis].copy(), z[:, axis] - self.S[:, axis], loc.filter_sigma,
                           self.P[:, axis, axis])
            return
        k = len(self.anchors)
        for j in range(loc.per_update):
            first = (self.ticks * loc.per_update + j + self._drone) % k
            a = self.anchors[first]
            true_d = _norm(truth - a) + self.meas_bias[self._drone, first]
            est = self.S[:, :3] - a
            est_d = _norm(est)
            h = np.zeros((n, 9))
            h[:, :3] = est / np.maximum(est_d, 1e-6)[:, None]
            if loc.measures is Measures.RANGE:
                measured = true_d + loc.noise * self.rng.standard_normal(n)
                self._update(h, measured - est_d, loc.filter_sigma, self._twr_accept(first, measured))
                continue
            second = (first + 1) % k
            b = self.anchors[second]
            true_d -= _norm(truth - b) + self.meas_bias[self._drone, second]
            est_b = self.S[:, :3] - b
            est_db = _norm(est_b)
            h[:, :3] -= est_b / np.maximum(est_db, 1e-6)[:, None]
            measured = true_d + loc.noise * self.rng.standard_normal(n)
            error = measured - (est_d - est_db)
            baseline = _norm(a - b)
            self._update(h, error, loc.filter_sigma, self._tdoa_accept(error, measured, baseline))

    def _twr_accept(self, anchor: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """lpsTwrTag.c's outlier rejection: a range is passed on if it lies within 4 σ of the mean of the anchor's
        last 32 ranges (zeros at first); every range joins that history."""
        past = self.twr_ranges[self._drone, anchor]
        mean = past.sum(axis=1) / TWR_HISTORY
        spread = np.sqrt(np.maximum((past * past).sum(axis=1) - TWR_HISTORY * mean * mean, 0.0) / (TWR_HISTORY - 1))
        accept = np.abs(mean - measured) < TWR_OUTLIER * spread  # arm_std_f32: the sample standard deviation
        slot = (self.twr_next[self._drone, anchor] + 1) % TWR_HISTORY
        self.twr_next[self._drone, anchor] = slot
        self.twr_ranges[self._drone, anchor, slot] = measured
        return accept

    def _tdoa_accept(self, error: np.ndarray, measured: np.ndarray, baseline: np.ndarray) -> np.ndarray:
        """outlierFilterTdoa.c's integrator: impossible differences (longer than the anchors' baseline) are dropped;
        while the filter is open every sample passes, while closed those within 2.5 σ; it tracks how many samples
        were within 2 σ and opens when few were, closes again when most were."""
        sigma = self.loc.filter_sigma
        possible = measured**2 < baseline**2
        now = self.ticks * self.dt * 1000.0
        step = np.minimum(now - self.tdoa_last_ms, TDOA_INTEGRATOR / 10.0)
        good = np.abs(error) < 2.0 * sigma
        moved = np.clip(self.tdoa_integrator + np.where(good, step, -step), 0.0, TDOA_INTEGRATOR)
        self.tdoa_integrator = np.where(possible, moved, self.tdoa_integrator)
        accept = possible & (self.tdoa_open | (np.abs(error) < 2.5 * sigma))
        closes = possible & self.tdoa_open & (self.tdoa_integrator > 0.9 * TDOA_INTEGRATOR)
        opens = possible & ~self.tdoa_open & (self.tdoa_integrator < 0.1 * TDOA_INTEGRATOR)
        self.tdoa_open = (self.tdoa_open & ~closes) | opens
        self.tdoa_last_ms = np.where(possible, now, self.tdoa_last_ms)
        return accept

    def _fuse_external(self) -> None:
        """Fuse the external positions and poses received since the last tick: the k-th packet of every drone in
        pass k, each axis a scalar update of the drones that have one (mm_position.c, mm_pose.c)."""
        received, self._external = self._external, []
        count: dict[int, int] = {}
        passes: list[list[tuple[int, np.ndarray, float, np.ndarray | None]]] = []
        for item in received:
            k = count.get(item[0], 0)
            count[item[0]] = k + 1
            if k == len(passes):
                passes.append([])
            passes[k].append(item)
        for batch in passes:
            idx = np.array([b[0] for b in batch])
            z = np.array([b[1] for b in batch])
            sigma = np.array([b[2] for b in batch])
            P, S = self.P[idx], self.S[idx]
            for axis in range(3):
                ph = P[:, :, axis].copy()
                _scalar_update(S, P, ph, z[:, axis] - S[:, axis], ph[:, axis] + sigma * sigma)
            posed = [i for i, b in enumerate(batch) if b[3] is not None]
            if posed:
                error = self._orientation_error(self.q[idx[posed]], np.array([batch[i][3] for i in posed]))
                Pp, Sp = P[posed], S[posed]
                for axis in range(3):  # the firmware's innovation: the residual itself
                    ph = Pp[:, :, 6 + axis].copy()
                    _scalar_update(Sp, Pp, ph, error[:, axis], ph[:, 6 + axis] + EXT_QUAT_STD**2)
                P[posed], S[posed] = Pp, Sp
            self.P[idx], self.S[idx] = P, S

    @staticmethod
    def _orientation_error(q_ekf: np.ndarray, q_measured: np.ndarray) -> np.ndarray:
        """mm_pose.c's small-angle residual (n, 3) of q_measured ⊗ q_ekf⁻¹ (both (w, x, y, z)): 2 v / w."""
        w1, v1 = q_measured[:, 0], q_measured[:, 1:]
        w0, v0 = q_ekf[:, 0], -q_ekf[:, 1:]  # the inverse of a unit quaternion
        w = w1 * w0 - (v1 * v0).sum(axis=1)
        v = w1[:, None] * v0 + w0[:, None] * v1 + np.cross(v1, v0)
        return 2.0 * v / np.where(np.abs(w) > 1e-6, w, 1e-6)[:, None]

    def _finalize(self) -> None:
        """kalmanCoreFinalize: turn the nominal attitude by the attitude error, rotate the covariance with it, zero
        the error; keep P symmetric and bounded; restart a filter whose state left the supervisor's bounds."""
        v = self.S[:, 6:9]
        moved = (np.abs(v).max(axis=1) > 1e-4) & (np.abs(v).max(axis=1) < 10.0)
        if moved.any():
            v = v * moved[:, None]
            self.q = rotate_by(self.q, v)
            J = _rotation_jacobian(0.5 * v)
            self.P[:, 6:9, :] = J @ self.P[:, 6:9, :]
            self.P[:, :, 6:9] = self.P[:, :, 6:9] @ np.transpose(J, (0, 2, 1))
        self.S[:, 6:9] = 0.0
        self.rot = quat_to_rot(self.q)
        P = self.P
        if self.ticks % SYMMETRISE_EVERY == 0:  # the updates keep P symmetric to rounding; the rounding is removed
            P = 0.5 * (P + np.transpose(P, (0, 2, 1)))
        if not P.max() <= MAX_COVARIANCE:  # also NaN
            P = np.minimum(np.nan_to_num(P, nan=MAX_COVARIANCE), MAX_COVARIANCE)
        diagonal = P.reshape(-1, 81)[:, _DIAGONAL]
        if diagonal.min() < MIN_COVARIANCE:
            np.maximum(diagonal, MIN_COVARIANCE, out=diagonal)
        self.P = P
        if np.abs(self.S[:, :6]).max() <= MAX_VELOCITY:  # within both bounds (MAX_VELOCITY < MAX_POSITION)
            return
        out = (np.abs(self.S[:, :3]).max(axis=1) > MAX_POSITION) | (np.abs(self.S[:, 3:6]).max(axis=1) > MAX_VELOCITY)
        if out.any():
            truth = self.history[self.ticks % len(self.history)]
            self.reset(out, truth, self.q)
