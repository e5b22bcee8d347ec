"""Faults on demand, for testing what uses the swarm: silent drones, packet loss, low battery, misplaced drones.

Times are simulation seconds since the swarm started (the server's clock, also the log timestamps), not since
take-off. Drone indices are 0-based positions in the swarm.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from core.errors import InputError


@dataclass(frozen=True)
class Faults:
    """Which drones misbehave and how; the default is a healthy swarm.

    silence: drone → time (s) from which it neither answers nor sends anything (it keeps flying its plan).
    packet_loss: probability that any one datagram to or from a drone is dropped (every drone).
    vbat: drone → battery voltage (V) it reports, constant (a low battery).
    start_offset: drone → (dx, dy, dz) m added to its start position, away from where the plan expects it.
    lose_start: drones that never receive a start-trajectory packet (it is dropped on the way in).
    lose_land: drones that never receive a land command (every one is dropped on the way in: they fly on, or hover).
    """

    silence: Mapping[int, float] = field(default_factory=dict)
    packet_loss: float = 0.0
    vbat: Mapping[int, float] = field(default_factory=dict)
    start_offset: Mapping[int, tuple[float, float, float]] = field(default_factory=dict)
    lose_start: frozenset[int] = frozenset()
    lose_land: frozenset[int] = frozenset()

    def __post_init__(self) -> None:
        if not 0.0 <= self.packet_loss < 1.0:
            raise InputError(f"packet_loss: expected a probability in [0, 1), got {self.packet_loss}")

    def check(self, n: int) -> None:
        """Raise InputError if a fault names a drone outside 0..n-1."""
        for name, table in (("silence", self.silence), ("vbat", self.vbat), ("start_offset", self.start_offset),
                            ("lose_start", self.lose_start), ("lose_land", self.lose_land)):
            bad = [i for i in table if not 0 <= i < n]
            if bad:
                raise InputError(f"{name} names drone(s) {bad}, the swarm has {n} (0..{n - 1})")

    def is_silent(self, drone: int, t: float) -> bool:
        """Whether the drone has stopped answering at time `t` (s)."""
        return drone in self.silence and t >= self.silence[drone]

    def offsets(self, n: int) -> np.ndarray:
        """Start position offsets (n, 3) m."""
        out = np.zeros((n, 3))
        for i, offset in self.start_offset.items():
            out[i] = offset
        return out
