"""N simulated Crazyflies stepped together: planners and estimator at 100 Hz, controller and physics at 500 Hz.

This is the one simulation core; the UDP server (`sim.server`) and the fast-forward API (`sim.fastforward`)
both drive it, so they fly identically. Time `t` is simulation seconds since the swarm was created.
"""

from __future__ import annotations

import numpy as np

from core.errors import InputError
from sim import pptraj
from sim.batch import Batch
from sim.commands import Command
from sim.controller import Mellinger
from sim.downwash import downwash_acceleration
from sim.dynamics import Dynamics, roll_pitch_of, yaw_of
from sim.estimator import FLYING_HYSTERESIS, ExactEstimator, KalmanEstimator
from sim.faults import Faults
from sim.localisation import DEFAULT_LOCALISATION, Localisation, anchors_around, preset
from sim.memory import TRAJECTORY_MEMORY_SIZE
from sim.params import CRAZYFLIE_21, GRAVITY, Vehicle
from sim.planner import Planner, State

_SAME_TICK = 1e-9  # s: a command this close after a tick's time runs at that tick


class Swarm:
    """The state of n drones and the code that advances it; not thread-safe (the server holds a lock).

    `localisation` is a preset name (sim.localisation.PRESETS) or a Localisation; `noise` (m) replaces its white
    measurement σ (positions, or ranges for Loco), None keeps the preset's calibrated value, and 0 makes ideal
    drones: the estimate is the true state and the motors have no thrust noise. `downwash` switches the drones'
    airflow on each other (sim.downwash). `anchors` (k, 3) m places the Loco anchors (default: around the starts,
    `sim.localisation.anchors_around`; `box_anchors(arena)` when the flight space is known). `exact_estimate`
    gives the controller the true state (and rates) whatever the noise: an experiment's switch, to tell the
    estimator's share of an error from the rest. `batch` flies independent copies side by side (sim.batch): per
    drone its flight (downwash stays within it), thrust noise and downwash strength.
    """

    def __init__(
        self,
        positions: np.ndarray,
        *,
        noise: float | None = None,
        localisation: str | Localisation = DEFAULT_LOCALISATION,
        seed: int = 0,
        vehicle: Vehicle = CRAZYFLIE_21,
        faults: Faults | None = None,
        downwash: bool = True,
        anchors: np.ndarray | None = None,
        exact_estimate: bool = False,
        batch: Batch | None = None,
    ) -> None:
        positions = np.asarray(positions, dtype=float)
        if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) == 0:
            raise InputError(f"positions: expected shape (n, 3) with n ≥ 1, got {positions.shape}")
        self.n = len(positions)
        self.faults = faults or Faults()
        self.faults.check(self.n)
        self.vehicle = vehicle
        self.period = 1.0 / vehicle.rates.planner_hz
        self.substeps = vehicle.rates.physics_hz // vehicle.rates.planner_hz
        self.dt = self.period / self.substeps
        self.ticks = 0
        self.memories = [bytearray(TRAJECTORY_MEMORY_SIZE) for _ in range(self.n)]
        self.planners = [Planner(memory) for memory in self.memories]
        self.dynamics = Dynamics(vehicle.quad, positions + self.faults.offsets(self.n))
        self.controller = Mellinger(self.n, vehicle.quad, vehicle.gains)
        self.rng = np.random.default_rng(seed)
        loc = preset(localisation) if isinstance(localisation, str) else localisation
        self.localisation = loc if noise is None else loc.with_noise(noise)
        self.ideal = noise == 0
        self.exact = self.ideal or exact_estimate
        self.downwash = downwash
        if batch is not None:
            batch.check(self.n)
        self.batch = batch
        self.thrust_noise: float | np.ndarray = (
            0.0 if self.ideal else vehicle.quad.thrust_noise if batch is None else
            np.asarray(batch.thrust_noise, dtype=float)[:, None])
        self.estimator: ExactEstimator | KalmanEstimator = (
            ExactEstimator(self.n) if self.exact else
            KalmanEstimator(self.dynamics.pos.copy(), self.dynamics.quat, self.localisation,
                            anchors_around(positions) if anchors is None else np.asarray(anchors, dtype=float),
                            self.period, self.rng, self.substeps))
        self.est_pos, self.est_vel = self.dynamics.pos.copy(), self.dynamics.vel.copy()
        self.last_thrust = np.full(self.n, -np.inf)  # s, when each drone's motors last ran (the supervisor's isFlying)
        self.sp_pos = self.est_pos.copy()
        self.sp_vel = np.zeros((self.n, 3))
        self.sp_acc = np.zeros((self.n, 3))
        self.sp_yaw = np.zeros(self.n)
        self.motors_on = np.zeros(self.n, dtype=bool)
        self.flight_time = np.zeros(self.n)
        self._pending: list[tuple[int, Command]] = []  # commands received before the simulation reached their time
        for i, planner in enumerate(self.planners):  # idle planners track the estimate from the start
            planner.remember(self.est_pos[i].copy(), self.est_vel[i].copy(), 0.0)

    @property
    def t(self) -> float:
        """Simulation time (s) of the next planner tick."""
        return self.ticks * self.period

    @property
    def est_quat(self) -> np.ndarray:
        """The estimated attitude (n, 4) (w, x, y, z): the filter's, or the true one for ideal drones."""
        return self.estimator.q if isinstance(self.estimator, KalmanEstimator) else self.dynamics.quat

    @property
    def yaw(self) -> np.ndarray:
        """Estimated yaw (n,) rad (stateEstimate.yaw; the planner's yaw when idle)."""
        return yaw_of(self.est_quat)

    @property
    def roll_pitch(self) -> tuple[np.ndarray, np.ndarray]:
        """Estimated roll and pitch (n,) rad (stateEstimate.roll/pitch)."""
        return roll_pitch_of(self.est_quat)

    @property
    def vbat(self) -> np.ndarray:
        """Battery voltage (n,) V: discharge with flight time, sag under load (≥ empty), or the fault's value."""
        battery = self.vehicle.battery
        load = self.dynamics.motors.sum(axis=1) / (4 * self.vehicle.quad.max_motor_thrust)
        volts = battery.full - battery.drain_per_second * self.flight_time - battery.sag_at_full_thrust * load
        volts = np.maximum(volts, battery.empty)
        for i, value in self.faults.vbat.items():
            volts[i] = value
        return volts

    def apply(self, drone: int, command: Command) -> bool:
        """Give one drone a high-level command, executed at `command.t`; False if it is refused or ignored. A
        command from later than the next tick (received while the simulation runs behind wall time) waits for
        the tick that reaches its time and counts as accepted."""
        if command.t > self.t + _SAME_TICK:
            self._pending.append((drone, command))
            return True
        return self.planners[drone].apply(command)

    def reset_estimation(self, drone: int) -> None:
        """Restart a drone's estimator at its true position (kalman.resetEstimation)."""
        which = np.zeros(self.n, dtype=bool)
        which[drone] = True
        self.estimator.reset(which, self.dynamics.pos, self.dynamics.quat)
        self.est_pos[drone], self.est_vel[drone] = self.dynamics.pos[drone], 0.0

    def external_position(self, drone: int, pos: np.ndarray, sigma: float, quat: np.ndarray | None = None) -> None:
        """An external position (m) for one drone from the link (extpos), fused at the next tick with σ `sigma` m,
        and for a pose (extpose) its orientation `quat` (w, x, y, z) with σ locSrv.extQuatStdDev; a non-finite one
        is dropped, as the firmware's estimator would be poisoned by it."""
        pos = np.asarray(pos, dtype=float)
        if quat is not None:
            quat = np.asarray(quat, dtype=float)
            norm = float(np.linalg.norm(quat)) if quat.shape == (4,) and np.all(np.isfinite(quat)) else 0.0
            quat = quat / norm if norm > 0.5 else None  # an unusable orientation: the position alone
        if pos.shape == (3,) and np.all(np.isfinite(pos)) and sigma > 0:
            self.estimator.external(drone, pos, sigma, quat)

    def tick(self) -> None:
        """One planner period: new set-points at `t`, then the controller and physics sub-steps."""
        t = self.t
        if self._pending:
            due = [(i, c) for i, c in self._pending if c.t <= t + _SAME_TICK]
            self._pending = [(i, c) for i, c in self._pending if c.t > t + _SAME_TICK]
            for i, command in due:
                self.planners[i].apply(command)
        yaw = self.yaw
        segments = [p.tick(t, self.est_pos[i], self.est_vel[i], float(yaw[i])) for i, p in enumerate(self.planners)]
        chosen = [(i, s) for i, s in enumerate(segments) if s is not None]
        active = np.zeros(self.n, dtype=bool)
        sp_jerk = np.zeros((self.n, 3))
        sp_yaw_rate = np.zeros(self.n)
        if chosen:
            index = np.array([i for i, _ in chosen])
            active[index] = True
            coeffs = np.stack([s.coeffs for _, s in chosen])
            flat = pptraj.evaluate(coeffs, t - np.array([s.origin for _, s in chosen]))
            self.sp_pos[index], self.sp_vel[index], self.sp_acc[index] = flat.pos, flat.vel, flat.acc
            self.sp_yaw[index], sp_jerk[index], sp_yaw_rate[index] = flat.yaw, flat.jerk, flat.yaw_rate
            for k, i in enumerate(index):
                self.planners[i].remember(flat.pos[k].copy(), flat.vel[k].copy(), float(flat.yaw[k]))
        self.motors_on = active
        self.last_thrust[active] = t
        self.controller.reset(~active)
        self.controller.set_target(self.sp_pos, self.sp_vel, self.sp_acc, sp_jerk, self.sp_yaw, sp_yaw_rate)
        dyn = self.dynamics
        self._disturb()
        vel_before, rot_before = dyn.vel.copy(), dyn.rot
        kalman = self.estimator if isinstance(self.estimator, KalmanEstimator) else None
        gyro_sum = np.zeros((self.n, 3))
        for _ in range(self.substeps):
            if kalman is None:  # the exact estimate: the true attitude and rates
                rot, gyro = dyn.rot, dyn.omega
            else:  # the firmware's: the filter's attitude (held between ticks) and the gyro's reading
                rot, gyro = kalman.rot, kalman.gyro(dyn.omega)
                gyro_sum += gyro
            thrust, torque = self.controller.update(self.dt, self.est_pos, self.est_vel, rot, gyro)
            cmd = dyn.motor_targets(thrust, torque)
            cmd[~active] = 0.0
            dyn.step(self.dt, cmd)
            if self.exact:
                self.est_pos, self.est_vel = dyn.pos.copy(), dyn.vel.copy()
        if kalman is not None:  # the accelerometer reads the tick's mean specific force, in the body frame
            force = (dyn.vel - vel_before) / self.period
            force[:, 2] += GRAVITY
            force = np.einsum("nji,nj->ni", 0.5 * (rot_before + dyn.rot), force)
            flying = t - self.last_thrust < FLYING_HYSTERESIS
            self.est_pos, self.est_vel = kalman.step(dyn.pos, force, gyro_sum / self.substeps, flying, active)
        self.flight_time += active * self.period
        self.ticks += 1

    def _disturb(self) -> None:
        """This tick's outside influences: the motors' thrust noise walks on, the downwash follows the drones."""
        dyn, quad = self.dynamics, self.vehicle.quad
        if np.any(self.thrust_noise):
            decay = np.exp(-self.period / quad.thrust_noise_time)
            shock = self.rng.standard_normal(dyn.thrust_error.shape)
            dyn.thrust_error = decay * dyn.thrust_error + self.thrust_noise * np.sqrt(1.0 - decay**2) * shock
        if self.downwash and self.n > 1:
            ratio = dyn.motors.sum(axis=1) / (quad.mass * GRAVITY)
            if self.batch is None:
                dyn.external = downwash_acceleration(dyn.pos, ratio)
            else:
                dyn.external = downwash_acceleration(dyn.pos, ratio * self.batch.downwash, self.batch.flight)

    def states(self) -> list[State]:
        """Planner state of every drone."""
        return [p.state for p in self.planners]
