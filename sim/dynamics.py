"""Rigid-body quadrotor dynamics for n drones at once: motor lag and thrust limits, drag, ground contact.

Frames: world z up, body x forward. Attitude is a unit quaternion in (w, x, y, z) order, kept together
with its body-to-world matrix `rot`. Integration is semi-implicit Euler at the controller rate (500 Hz by default).
"""

from __future__ import annotations

import numpy as np

from sim.controller import cross, dot
from sim.params import GRAVITY, Quadrotor


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of unit quaternions (n, 4) in (w, x, y, z) order."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = np.empty((len(q), 3, 3))
    r[:, 0, 0], r[:, 0, 1], r[:, 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r[:, 1, 0], r[:, 1, 1], r[:, 1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r[:, 2, 0], r[:, 2, 1], r[:, 2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return r


def yaw_of(q: np.ndarray) -> np.ndarray:
    """Yaw angles (n,) rad of quaternions (n, 4)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def roll_pitch_of(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch angles (n,) rad of quaternions (n, 4)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch


def yaw_quat(yaw: np.ndarray) -> np.ndarray:
    """Level quaternions (n, 4) with the given yaw angles (n,)."""
    half = 0.5 * np.asarray(yaw, dtype=float)
    zero = np.zeros_like(half)
    return np.stack([np.cos(half), zero, zero, np.sin(half)], axis=1)


class Dynamics:
    """Physical state of n drones: position, velocity (world, m, m/s), attitude, body rates (rad/s), motors (N)."""

    def __init__(self, quad: Quadrotor, positions: np.ndarray, yaw: np.ndarray | None = None) -> None:
        n = len(positions)
        self.quad = quad
        self.pos = np.array(positions, dtype=float).reshape(n, 3)
        self.vel = np.zeros((n, 3))
        self.quat = yaw_quat(np.zeros(n) if yaw is None else yaw)
        self.omega = np.zeros((n, 3))
        self.motors = np.zeros((n, 4))
        self.pos[:, 2] = np.maximum(self.pos[:, 2], 0.0)
        self.rot = quat_to_rot(self.quat)  # body-to-world matrices (n, 3, 3), kept in step with `quat`
        self.inertia = np.array(quad.inertia)
        self.drag = np.array(quad.drag)
        self.allocation = quad.allocation()
        self.mixer = np.linalg.inv(self.allocation)
        self.alpha = 0.0
        self._alpha_dt = 0.0

    def motor_targets(self, thrust: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """Per-motor thrust commands (n, 4) N for a wrench, clipped to what the motors can give."""
        wrench = np.concatenate([thrust[:, None], torque], axis=1)
        return np.minimum(np.maximum(wrench @ self.mixer.T, 0.0), self.quad.max_motor_thrust)

    def step(self, dt: float, motor_cmd: np.ndarray) -> None:
        """Advance by `dt` s with per-motor thrust commands (n, 4) N (0 = motors off)."""
        if dt != self._alpha_dt:
            self.alpha, self._alpha_dt = 1.0 - np.exp(-dt / self.quad.motor_time_constant), dt
        self.motors += self.alpha * (motor_cmd - self.motors)
        wrench = self.motors @ self.allocation.T
        thrust, torque = wrench[:, 0], wrench[:, 1:]
        speed = np.sqrt(dot(self.vel, self.vel))[:, None]
        acc = self.rot[:, :, 2] * (thrust / self.quad.mass)[:, None] - self.drag * speed * self.vel / self.quad.mass
        acc[:, 2] -= GRAVITY
        ang_acc = (torque - cross(self.omega, self.inertia * self.omega)) / self.inertia

        self.vel += acc * dt
        self.pos += self.vel * dt
        self.omega += ang_acc * dt
        self._rotate(dt)
        self._ground_contact()

    def _rotate(self, dt: float) -> None:
        """q ← q ⊗ exp(ω dt / 2) with ω in the body frame, then renormalise."""
        rate = np.sqrt(dot(self.omega, self.omega))
        half = 0.5 * rate * dt
        w2 = np.cos(half)
        v2 = self.omega * (np.sin(half) / np.maximum(rate, 1e-12))[:, None]
        w1, v1 = self.quat[:, 0], self.quat[:, 1:]
        q = np.empty_like(self.quat)
        q[:, 0] = w1 * w2 - dot(v1, v2)
        q[:, 1:] = w1[:, None] * v2 + w2[:, None] * v1 + cross(v1, v2)
        self.quat = q / np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]
        self.rot = quat_to_rot(self.quat)

    def _ground_contact(self) -> None:
        """The floor at z = 0 stops the fall; a drone resting on it sits level and still."""
        below = self.pos[:, 2] <= 0.0
        if not below.any():
            return
        self.pos[below, 2] = 0.0
        self.vel[below] = 0.0
        self.omega[below] = 0.0
        self.quat[below] = yaw_quat(yaw_of(self.quat[below]))
        self.rot[below] = quat_to_rot(self.quat[below])
