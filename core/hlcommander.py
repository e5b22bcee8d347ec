"""The firmware high-level commander's planning math (planner.c, pptraj.c): the polynomial a go_to, take-off or land
plans from the commander's current state, as pure functions.

The simulator's planner (`sim.planner`) flies exactly these polynomials; the compiler (`compiler.contingency`)
plans and verifies abort manoeuvres with them offline. A plan is one piece: coefficients (4, 8) of x, y, z (m) and
yaw (rad) in ascending powers of the seconds since the command's receipt, valid for its duration, after which the
commander holds the end point at rest.
"""

from __future__ import annotations

import numpy as np

AXES = 4  # x, y, z, yaw
SIZE = 8  # degree 7


def normalize_radians(angle: float) -> float:
    """Wrap an angle to [-π, π) (firmware normalize_radians)."""
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def shortest_signed_angle(start: float, goal: float) -> float:
    """Signed angle (rad) of the shortest rotation from `start` to `goal`."""
    return normalize_radians(goal - start)


def poly7_nojerk(
    duration: float,
    start: tuple[np.ndarray, np.ndarray, np.ndarray],
    end: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> np.ndarray:
    """Degree-7 polynomials matching position, velocity, acceleration and zero jerk at both ends.

    `start` and `end` are (value, first, second derivative) arrays of shape (4,) for x, y, z, yaw; returns
    (4, 8). The closed form is the firmware's poly7_nojerk; with zero end derivatives it is the rest-to-rest
    profile p0 + Δ(35s⁴ − 84s⁵ + 70s⁶ − 20s⁷), s = t / T.
    """
    x0, dx0, ddx0 = (np.asarray(a, dtype=float) for a in start)
    xf, dxf, ddxf = (np.asarray(a, dtype=float) for a in end)
    out = np.zeros((AXES, SIZE))
    if duration <= 0.0:
        out[:, 0], out[:, 1], out[:, 2] = xf, dxf, ddxf / 2
        return out
    t = duration
    out[:, 0] = x0
    out[:, 1] = dx0
    out[:, 2] = ddx0 / 2
    out[:, 4] = -(5 * (14 * x0 - 14 * xf + 8 * t * dx0 + 6 * t * dxf + 2 * t**2 * ddx0 - t**2 * ddxf)) / (2 * t**4)
    out[:, 5] = (84 * x0 - 84 * xf + 45 * t * dx0 + 39 * t * dxf + 10 * t**2 * ddx0 - 7 * t**2 * ddxf) / t**5
    out[:, 6] = -(140 * x0 - 140 * xf + 72 * t * dx0 + 68 * t * dxf + 15 * t**2 * ddx0 - 13 * t**2 * ddxf) / (
        2 * t**6
    )
    out[:, 7] = (2 * (10 * x0 - 10 * xf + 5 * t * dx0 + 5 * t * dxf + t**2 * ddx0 - t**2 * ddxf)) / t**7
    return out


def vertical(last_pos: np.ndarray, last_yaw: float, height: float, yaw: float, use_current_yaw: bool,
             duration: float) -> np.ndarray:
    """The piece a take-off or land to `height` (m, absolute) plans: rest to rest from the last set-point's
    position straight up or down (planner.c plan_takeoff / plan_land; the current velocity is not used)."""
    goal_yaw = last_yaw if use_current_yaw else yaw
    curr_yaw = normalize_radians(last_yaw)
    goal_yaw = curr_yaw + shortest_signed_angle(curr_yaw, normalize_radians(goal_yaw))
    start = np.append(last_pos, curr_yaw)
    end = np.append(np.asarray(last_pos)[:2], [height, goal_yaw])
    zero = np.zeros(4)
    return poly7_nojerk(duration, (start, zero, zero), (end, zero, zero))


def go_to(pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, yaw: float, yaw_rate: float, target: np.ndarray,
          target_yaw: float, duration: float, relative: bool = False, linear: bool = False) -> np.ndarray:
    """The piece a go_to plans from the commander's state (set-point position, velocity, acceleration, yaw and
    yaw rate) to `target` (m) and `target_yaw` (rad), at rest there after `duration` s (planner.c plan_go_to);
    `relative` adds the current position and yaw, `linear` flies at constant velocity (duration must be > 0)."""
    target = np.asarray(target, dtype=float)
    pos = np.asarray(pos, dtype=float)
    if relative:
        target, target_yaw = target + pos, target_yaw + yaw
    curr_yaw = normalize_radians(yaw)
    delta_yaw = shortest_signed_angle(curr_yaw, normalize_radians(target_yaw))
    start_value = np.append(pos, curr_yaw)
    end_value = np.append(target, curr_yaw + delta_yaw)
    if linear:
        rate = np.append((target - pos) / duration, delta_yaw / duration)
        start = (start_value, rate, np.zeros(4))
        end = (end_value, rate, np.zeros(4))
    else:
        start = (start_value, np.append(vel, yaw_rate), np.append(acc, 0.0))
        end = (end_value, np.zeros(4), np.zeros(4))
    return poly7_nojerk(duration, start, end)
