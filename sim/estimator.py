"""The state estimate: a Kalman filter in the manner of the firmware's, batched over all drones as numpy arrays.

Simplified from the firmware's error-state EKF (kalman_core.c, after Mueller et al. 2015): the state is position
and velocity (world frame, 6 per drone); the attitude estimate is exact (the firmware's attitude error states are
left out). Every planner tick (100 Hz, the firmware's prediction rate) the filter predicts from a simulated
accelerometer (the tick's mean specific force with white noise and a body-frame bias; rotated to the world by
the exact attitude and with gravity removed, what remains is the true acceleration plus the rotated bias and
the noise), adds the firmware's process noise (procNoiseAcc_xy 0.5, procNoiseAcc_z 1.0 m/s²), then fuses what
the localisation system delivered that tick (`sim.localisation`): positions (the internal mocap model, Lighthouse
crossing beams), ranges (Loco TWR) or range differences (Loco TDoA), each a scalar update with the firmware's
assumed σ; and, with any preset, the external positions received over the link since the last tick (extpos and
extpose packets, `external`), each fused as a position with σ locSrv.extPosStdDev, as the firmware's
crtp_localization_service enqueues them (the orientation of a pose is not fused: the attitude is exact here). The
controller sees the filter's output, held between ticks, as the firmware's 100 Hz position controller does.
For position and velocity the error-state and the direct form of the filter coincide (the error is reset into
the nominal state after every update), so the filter is written in the direct form.
`ExactEstimator` is the ideal drone's (noise 0): the true state at every step.
"""

from __future__ import annotations

import numpy as np

from sim.localisation import Localisation, Measures

ACC_NOISE = 0.1  # m/s², σ of one 100 Hz accelerometer sample (propeller vibration after the firmware's filter)
ACC_BIAS = 0.02  # m/s², σ of the residual accelerometer bias per body axis after the on-ground calibration
PROC_NOISE_ACC = np.array([0.5, 0.5, 1.0])  # m/s², the firmware's procNoiseAcc_xy, _xy, _z
INITIAL_SIGMA = np.array([0.1, 0.1, 0.1, 0.05, 0.05, 0.05])  # m, m/s: σ of the state right after a reset


class ExactEstimator:
    """The ideal drone's estimate: exactly the true state (zero variance)."""

    def __init__(self, n: int) -> None:
        self.variance = np.zeros((n, 3))

    def reset(self, which: np.ndarray, pos: np.ndarray, vel: np.ndarray) -> None:
        """Nothing to forget."""

    def external(self, drone: int, pos: np.ndarray, sigma: float) -> None:
        """The exact estimate needs no external position."""


class KalmanEstimator:
    """Position/velocity Kalman filter for n drones fusing a simulated IMU and one localisation system.

    `x` (n, 6) is the estimated [position, velocity], `P` (n, 6, 6) its covariance. One seeded generator
    drives every simulated sensor error.
    """

    def __init__(self, pos: np.ndarray, loc: Localisation, anchors: np.ndarray, dt: float,
                 rng: np.random.Generator) -> None:
        n = len(pos)
        self.loc, self.anchors, self.dt, self.rng = loc, anchors, dt, rng
        self.ticks = 0
        self.x = np.concatenate([pos, np.zeros((n, 3))], axis=1)
        self.P = np.tile(np.diag(INITIAL_SIGMA**2), (n, 1, 1))
        self.acc_bias = rng.normal(0.0, ACC_BIAS, size=(n, 3))
        width = 3 if loc.measures in (Measures.POSITION, Measures.EXTERNAL) else len(anchors)
        self.meas_bias = rng.normal(0.0, loc.bias, size=(n, width))
        self.history = np.repeat(pos[None], loc.latency + 1, axis=0)  # ring of the last true positions
        self.F = np.eye(6)
        self.F[:3, 3:] = dt * np.eye(3)
        q = np.concatenate([PROC_NOISE_ACC * dt * dt, PROC_NOISE_ACC * dt]) ** 2
        self.Q = np.diag(q)
        self._drone = np.arange(n)
        self._external: list[tuple[int, np.ndarray, float]] = []  # (drone, position, σ) received since the last tick

    @property
    def variance(self) -> np.ndarray:
        """Position variances (n, 3) m², logged as kalman.varPX/Y/Z."""
        return np.diagonal(self.P, axis1=1, axis2=2)[:, :3]

    def reset(self, which: np.ndarray, pos: np.ndarray, vel: np.ndarray) -> None:
        """kalman.resetEstimation: restart the selected drones' filters at their true position, at rest."""
        self.x[which, :3], self.x[which, 3:] = pos[which], 0.0
        self.P[which] = np.diag(INITIAL_SIGMA**2)

    def external(self, drone: int, pos: np.ndarray, sigma: float) -> None:
        """An external position (m) received for `drone` with the σ (m) its locSrv.extPosStdDev says; fused at
        the next tick."""
        self._external.append((drone, np.asarray(pos, dtype=float), float(sigma)))

    def step(self, pos: np.ndarray, acc: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One 100 Hz tick: predict with the accelerometer (true mean acceleration `acc` (n, 3) over the tick,
        attitude `rot` (n, 3, 3)), then fuse the localisation system's measurement of the true `pos` (n, 3).
        Returns the estimated position and velocity (n, 3)."""
        slots = len(self.history)
        self.history[self.ticks % slots] = pos
        measured = acc + np.einsum("nij,nj->ni", rot, self.acc_bias) + ACC_NOISE * self.rng.standard_normal(acc.shape)
        self._predict(measured)
        if self._external:
            self._fuse_external()
        if self.loc.measures is not Measures.EXTERNAL and self.ticks % self.loc.every == 0:
            self._measure(self.history[(self.ticks + 1) % slots])  # `latency` ticks old
            self.P = 0.5 * (self.P + np.transpose(self.P, (0, 2, 1)))  # keep it symmetric against rounding
        self.ticks += 1
        return self.x[:, :3].copy(), self.x[:, 3:].copy()

    def _predict(self, acc: np.ndarray) -> None:
        dt = self.dt
        self.x[:, :3] += self.x[:, 3:] * dt + 0.5 * dt * dt * acc
        self.x[:, 3:] += acc * dt
        self.P = self.F @ self.P @ self.F.T + self.Q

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
            for axis in range(3):  # h = e_axis: P hᵀ is a column of P
                self._gain(self.P[:, :, axis].copy(), z[:, axis] - self.x[:, axis], loc.filter_sigma,
                           self.P[:, axis, axis])
            return
        k = len(self.anchors)
        for j in range(loc.per_update):
            first = (self.ticks * loc.per_update + j + self._drone) % k
            a = self.anchors[first]
            true_d = np.linalg.norm(truth - a, axis=1) + self.meas_bias[self._drone, first]
            est = self.x[:, :3] - a
            est_d = np.linalg.norm(est, axis=1)
            h = np.zeros((n, 6))
            h[:, :3] = est / np.maximum(est_d, 1e-6)[:, None]
            if loc.measures is Measures.RANGE_DIFFERENCE:
                second = (first + 1) % k
                b = self.anchors[second]
                true_d -= np.linalg.norm(truth - b, axis=1) + self.meas_bias[self._drone, second]
                est_b = self.x[:, :3] - b
                est_db = np.linalg.norm(est_b, axis=1)
                est_d -= est_db
                h[:, :3] -= est_b / np.maximum(est_db, 1e-6)[:, None]
            measured = true_d + loc.noise * self.rng.standard_normal(n)
            self._update(h, measured - est_d, loc.filter_sigma)

    def _fuse_external(self) -> None:
        """Fuse the external positions received since the last tick: the k-th packet of every drone in pass k,
        each axis a scalar update of the drones that have one."""
        received, self._external = self._external, []
        count: dict[int, int] = {}
        passes: list[list[tuple[int, np.ndarray, float]]] = []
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
            P, x = self.P[idx], self.x[idx]
            for axis in range(3):
                ph = P[:, :, axis].copy()
                gain = ph / (ph[:, axis] + sigma * sigma)[:, None]
                x += gain * (z[:, axis] - x[:, axis])[:, None]
                P -= gain[:, :, None] * ph[:, None, :]
            self.P[idx], self.x[idx] = 0.5 * (P + np.transpose(P, (0, 2, 1))), x

    def _update(self, h: np.ndarray, innovation: np.ndarray, sigma: float) -> None:
        """Scalar measurement update of every drone at once: rows h (n, 6), innovations (n,)."""
        ph = np.einsum("nij,nj->ni", self.P, h)
        self._gain(ph, innovation, sigma, np.einsum("ni,ni->n", h, ph))

    def _gain(self, ph: np.ndarray, innovation: np.ndarray, sigma: float, hph: np.ndarray) -> None:
        """Apply a scalar update given P hᵀ (n, 6) and h P hᵀ (n,)."""
        gain = ph / (hph + sigma * sigma)[:, None]
        self.x += gain * innovation[:, None]
        self.P -= gain[:, :, None] * ph[:, None, :]
