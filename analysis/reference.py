"""What a drone was meant to do at each flight instant: the schedule through the time warp, or a trajectory.

A reference ("intent") maps flight times t (n,) — seconds since the synchronised start — to positions (n, 3).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from core.errors import ModelError


class Intent(Protocol):
    """Anything that says where a drone should be at flight times t (n,): positions (n, 3), metres."""

    def position(self, t: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class TimeWarp:
    """The shared monotone piecewise-linear map from schedule time s to flight time t (knots (m, 2) of [s, t])."""

    knots: np.ndarray

    def __post_init__(self) -> None:
        k = np.asarray(self.knots, dtype=float).reshape(-1, 2)
        if len(k) < 2 or np.any(np.diff(k[:, 0]) <= 0) or np.any(np.diff(k[:, 1]) < 0):
            raise ModelError("time warp: expected ≥ 2 knots [s, t] with s increasing and t non-decreasing")
        k.setflags(write=False)
        object.__setattr__(self, "knots", k)

    @classmethod
    def identity(cls, end: float) -> TimeWarp:
        """Flight time equals schedule time on [0, end]."""
        return cls(np.array([[0.0, 0.0], [max(end, 1e-9), max(end, 1e-9)]]))

    def flight_time(self, s: np.ndarray) -> np.ndarray:
        """t for schedule times s (clamped to the knots' range)."""
        return np.interp(s, self.knots[:, 0], self.knots[:, 1])

    def schedule_time(self, t: np.ndarray) -> np.ndarray:
        """s for flight times t (the inverse map; clamped)."""
        return np.interp(t, self.knots[:, 1], self.knots[:, 0])


@dataclass(frozen=True, eq=False)
class ScheduleIntent:
    """A drone's schedule rows (k, 8) [t0, t1, x0, y0, z0, x1, y1, z1] flown at constant velocity, through a warp."""

    rows: np.ndarray
    warp: TimeWarp

    def __post_init__(self) -> None:
        rows = np.asarray(self.rows, dtype=float).reshape(-1, 8)
        if len(rows) == 0:
            raise ModelError("schedule reference: expected at least one action")
        rows.setflags(write=False)
        object.__setattr__(self, "rows", rows)

    @property
    def knots(self) -> tuple[np.ndarray, np.ndarray]:
        """Schedule times (k+1,) and positions (k+1, 3) the drone passes at constant velocity in between."""
        return np.concatenate([self.rows[:1, 0], self.rows[:, 1]]), np.vstack([self.rows[:1, 2:5], self.rows[:, 5:8]])

    @property
    def path(self) -> np.ndarray:
        """The scheduled path as a polyline (k+1, 3) (waits repeat a vertex)."""
        return self.knots[1]

    def position(self, t: np.ndarray) -> np.ndarray:
        s = self.warp.schedule_time(np.asarray(t, dtype=float))
        times, points = self.knots
        return np.stack([np.interp(s, times, points[:, a]) for a in range(3)], axis=-1)


class _Evaluable(Protocol):
    def eval(self, t: np.ndarray, order: int = 0) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class TrajectoryIntent:
    """A compiled trajectory (anything with `eval(t, order) -> (n, 4)`, e.g. core.trajectory.Trajectory)."""

    trajectory: _Evaluable

    def position(self, t: np.ndarray) -> np.ndarray:
        return np.asarray(self.trajectory.eval(np.asarray(t, dtype=float), 0))[:, :3]
