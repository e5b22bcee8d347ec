"""N simulated Crazyflies stepped together: planners at 100 Hz, estimator, controller and physics at 500 Hz.

This is the one simulation core; the UDP server (`sim.server`) and the fast-forward API (`sim.fastforward`)
both drive it, so they fly identically. Time `t` is simulation seconds since the swarm was created.
"""

from __future__ import annotations

import numpy as np

from sim import pptraj
from sim.commands import Command
from sim.controller import Mellinger
from sim.dynamics import Dynamics, roll_pitch_of, yaw_of
from sim.estimator import DEFAULT_NOISE, NoisyEstimator
from sim.faults import Faults
from sim.memory import TRAJECTORY_MEMORY_SIZE
from sim.params import CRAZYFLIE_21, Vehicle
from sim.planner import Planner, State


class Swarm:
    """The state of n drones and the code that advances it; not thread-safe (the server holds a lock)."""

    def __init__(
        self,
        positions: np.ndarray,
        *,
        noise: float = DEFAULT_NOISE,
        seed: int = 0,
        vehicle: Vehicle = CRAZYFLIE_21,
        faults: Faults | None = None,
    ) -> None:
        positions = np.asarray(positions, dtype=float)
        if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) == 0:
            raise ValueError(f"positions must have shape (n, 3) with n ≥ 1, got {positions.shape}")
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
        self.estimator = NoisyEstimator(self.n, noise, np.random.default_rng(seed))
        self.est_pos, self.est_vel = self.estimator.estimate(0.0, self.dynamics.pos, self.dynamics.vel)
        self.sp_pos = self.est_pos.copy()
        self.sp_vel = np.zeros((self.n, 3))
        self.sp_acc = np.zeros((self.n, 3))
        self.sp_yaw = np.zeros(self.n)
        self.motors_on = np.zeros(self.n, dtype=bool)
        self.flight_time = np.zeros(self.n)
        for i, planner in enumerate(self.planners):  # idle planners track the estimate from the start
            planner.remember(self.est_pos[i].copy(), self.est_vel[i].copy(), 0.0)

    @property
    def t(self) -> float:
        """Simulation time (s) of the next planner tick."""
        return self.ticks * self.period

    @property
    def yaw(self) -> np.ndarray:
        """Attitude yaw (n,) rad; the attitude estimate is exact."""
        return yaw_of(self.dynamics.quat)

    @property
    def roll_pitch(self) -> tuple[np.ndarray, np.ndarray]:
        """Attitude roll and pitch (n,) rad."""
        return roll_pitch_of(self.dynamics.quat)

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
        """Give one drone a high-level command (executed at `command.t`); False if it is refused or ignored."""
        return self.planners[drone].apply(command)

    def reset_estimation(self, drone: int) -> None:
        """Restart a drone's estimator (the bias goes back to zero)."""
        which = np.zeros(self.n, dtype=bool)
        which[drone] = True
        self.estimator.reset(which)

    def tick(self) -> None:
        """One planner period: new set-points at `t`, then the controller and physics sub-steps."""
        t = self.t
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
        self.controller.reset(~active)
        self.controller.set_target(self.sp_pos, self.sp_vel, self.sp_acc, sp_jerk, self.sp_yaw, sp_yaw_rate)
        dyn = self.dynamics
        for _ in range(self.substeps):
            thrust, torque = self.controller.update(self.dt, self.est_pos, self.est_vel, dyn.rot, dyn.omega)
            cmd = dyn.motor_targets(thrust, torque)
            cmd[~active] = 0.0
            dyn.step(self.dt, cmd)
            self.est_pos, self.est_vel = self.estimator.estimate(self.dt, dyn.pos, dyn.vel)
        self.flight_time += active * self.period
        self.ticks += 1

    def states(self) -> list[State]:
        """Planner state of every drone."""
        return [p.state for p in self.planners]
