"""Mellinger geometric controller, vectorised across drones (controller_mellinger.c, in acceleration units).

Input: the state estimate and the planner's position/velocity/acceleration/jerk set-points; output: collective
thrust (N) and body torques (N·m). The desired body rates come from the jerk by differential flatness, as the
firmware's poly4d_eval computes them for the set-point.
"""

from __future__ import annotations

import numpy as np

from sim.params import GRAVITY, MellingerGains, Quadrotor

_E3 = np.array([0.0, 0.0, 1.0])
_I1, _I2 = np.array([1, 2, 0]), np.array([2, 0, 1])
_LEVI_CIVITA = np.zeros((3, 3, 3))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _LEVI_CIVITA[_i, _j, _k], _LEVI_CIVITA[_j, _i, _k] = 1.0, -1.0
_CROSS = _LEVI_CIVITA.reshape(9, 3)  # (a ⊗ b) flattened @ _CROSS = a × b


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (n, 3) arrays, as one outer product and one matrix product (np.cross and
    component-wise formulas cost several times more numpy calls for the small n of a swarm)."""
    return (a[:, :, None] * b[:, None, :]).reshape(len(a), 9) @ _CROSS


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products (n,) of (n, 3) arrays."""
    return (a * b).sum(axis=1)


def normalize(v: np.ndarray) -> np.ndarray:
    """Rows of `v` scaled to unit length."""
    return v / np.maximum(np.sqrt(dot(v, v)), 1e-9)[:, None]


class Mellinger:
    """Position + attitude controller for n drones; keeps the position error integral between calls.

    `set_target` takes a new planner set-point (100 Hz); `update` runs the control law (500 Hz).
    """

    def __init__(self, n: int, quad: Quadrotor, gains: MellingerGains) -> None:
        self.mass = quad.mass
        self.kp = np.array([gains.kp_xy, gains.kp_xy, gains.kp_z])
        self.kd = np.array([gains.kd_xy, gains.kd_xy, gains.kd_z])
        self.ki = np.array([gains.ki_xy, gains.ki_xy, gains.ki_z])
        self.i_range = np.array([gains.i_range_xy, gains.i_range_xy, gains.i_range_z])
        self.kr = np.array([gains.kr_xy, gains.kr_xy, gains.kr_z])
        self.kw = np.array([gains.kw_xy, gains.kw_xy, gains.kw_z])
        self.max_horizontal = GRAVITY * np.tan(gains.max_tilt)
        self.inertia = np.array(quad.inertia)
        self.integral = np.zeros((n, 3))
        self.sp_pos = np.zeros((n, 3))
        self.sp_vel = np.zeros((n, 3))
        self.sp_acc = np.zeros((n, 3))
        self.sp_heading = np.tile([1.0, 0.0, 0.0], (n, 1))
        self.omega_des = np.zeros((n, 3))

    def reset(self, which: np.ndarray) -> None:
        """Clear the integral of the drones selected by the boolean mask (motors off, firmware controller reset)."""
        self.integral[which] = 0.0

    def set_target(
        self, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, jerk: np.ndarray, yaw: np.ndarray, yaw_rate: np.ndarray
    ) -> None:
        """New set-points (n, 3) and yaw (n,) rad; the desired body rates follow from the jerk by flatness."""
        self.sp_pos, self.sp_vel, self.sp_acc = pos, vel, acc
        self.sp_heading = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
        thrust = acc + GRAVITY * _E3
        z_body = normalize(thrust)
        y_body = normalize(cross(z_body, self.sp_heading))
        x_body = cross(y_body, z_body)
        jerk_orth = jerk - dot(jerk, z_body)[:, None] * z_body
        h_w = jerk_orth / np.sqrt(dot(thrust, thrust))[:, None]
        self.omega_des = np.stack([-dot(h_w, y_body), dot(h_w, x_body), z_body[:, 2] * yaw_rate], axis=1)

    def update(
        self, dt: float, pos: np.ndarray, vel: np.ndarray, rot: np.ndarray, omega: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Thrust (n,) N and torques (n, 3) N·m from estimated pos/vel (n, 3), attitude (n, 3, 3), rates (n, 3)."""
        err_p = self.sp_pos - pos
        self.integral = np.minimum(np.maximum(self.integral + err_p * dt, -self.i_range), self.i_range)
        acc = self.sp_acc + self.kp * err_p + self.kd * (self.sp_vel - vel) + self.ki * self.integral
        horizontal = np.sqrt(acc[:, 0] ** 2 + acc[:, 1] ** 2)
        if horizontal.max() > self.max_horizontal:  # tilt limit, rarely active
            acc[:, :2] *= (self.max_horizontal / np.maximum(horizontal, self.max_horizontal))[:, None]
        acc[:, 2] = np.maximum(acc[:, 2] + GRAVITY, 0.1 * GRAVITY)
        thrust = self.mass * dot(acc, rot[:, :, 2])

        z_des = normalize(acc)
        y_des = normalize(cross(z_des, self.sp_heading))
        rot_des = np.empty_like(rot)
        rot_des[:, :, 0], rot_des[:, :, 1], rot_des[:, :, 2] = cross(y_des, z_des), y_des, z_des
        m = np.transpose(rot_des, (0, 2, 1)) @ rot  # R_desᵀ R; Rᵀ R_des is its transpose
        err_r = 0.5 * (m[:, _I2, _I1] - m[:, _I1, _I2])  # vee(m - mᵀ)
        err_w = omega - np.einsum("nji,nj->ni", m, self.omega_des)
        return thrust, self.inertia * (-self.kr * err_r - self.kw * err_w)
