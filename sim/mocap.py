"""A simulated motion-capture system over a running `SimSwarm`: every frame, each drone's true pose as a rigid body.

It stands where Vicon, OptiTrack or Qualisys stand in a lab: `wait_frame()` blocks until the next frame (at `rate`
Hz, wall clock) and returns {body name: (position (3,) m, quaternion (4,) qx, qy, qz, qw)}. Each frame shows the
poses of `latency` s ago with white noise of σ `noise` m on the positions (defaults: 0.5 mm and 10 ms, a Vicon
system's figures; the link's own delay comes on top, as in a lab). `lose` hides a drone's body for good once its
motors have run that many seconds (lost tracking mid-flight), `hidden` never shows a body at all, and `offset`
shows a body displaced (m) from its drone (a body defined off its drone's centre, or a miscalibrated system).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np

NOISE = 0.0005  # m, σ of a frame's position error (Vicon-class)
LATENCY = 0.01  # s from the instant a frame shows to the moment it is delivered
RATE = 100.0  # Hz, frames per second


class PoseSource(Protocol):
    """What the simulated mocap reads: `sim.server.SimSwarm.true_poses`."""

    def true_poses(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]: ...


class SimMocap:
    """Rigid bodies `names` (one per simulated drone, swarm order) seen in the simulated swarm `sim`."""

    def __init__(self, sim: PoseSource, names: Sequence[str], *, noise: float = NOISE, latency: float = LATENCY,
                 rate: float = RATE, lose: Mapping[int, float] | None = None, hidden: Sequence[int] = (),
                 offset: Mapping[int, Sequence[float]] | None = None, seed: int = 0) -> None:
        if not (noise >= 0 and latency >= 0 and 0 < rate <= 1000):
            raise ValueError(f"noise and latency must be ≥ 0 and rate 0..1000 Hz, got {noise}, {latency}, {rate}")
        self.sim, self.names = sim, list(names)
        self.noise, self.latency, self.rate = noise, latency, rate
        self.lose = dict(lose or {})
        self._lost: set[int] = set(hidden)
        self._offset = np.zeros((len(self.names), 3))
        for i, d in (offset or {}).items():
            self._offset[i] = d
        self._rng = np.random.default_rng(seed)
        self._history: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self._next = time.monotonic()
        self._closed = threading.Event()

    def wait_frame(self) -> dict[str, tuple[np.ndarray, np.ndarray | None]]:
        """Block until the next frame and return the bodies it sees (none once closed)."""
        self._next = max(self._next + 1.0 / self.rate, time.monotonic() - 1.0 / self.rate)
        if self._closed.wait(max(0.0, self._next - time.monotonic())):
            return {}
        now = time.monotonic()
        _, pos, quat, flown = self.sim.true_poses()
        self._lost |= {i for i, after in self.lose.items() if flown[i] >= after}
        self._history.append((now, pos, quat))
        while len(self._history) > 1 and self._history[1][0] <= now - self.latency:
            self._history.popleft()
        _, pos, quat = self._history[0]
        seen = pos + self._offset + self.noise * self._rng.standard_normal(pos.shape)
        return {name: (seen[i], quat[i]) for i, name in enumerate(self.names) if i not in self._lost}

    def close(self) -> None:
        """Stop: a waiting `wait_frame` returns an empty frame at once."""
        self._closed.set()
