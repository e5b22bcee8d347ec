"""Independent flights flown side by side in one simulation, each drone departing from the nominal vehicle.

A Monte-Carlo campaign flies many seeded copies of one swarm; numpy's per-call overhead dominates a small swarm's
tick, so B copies stepped as one swarm of B·n drones cost little more than one (benchmarks/margin_mc.py). The
copies share nothing but the clock: a drone feels the downwash of drones of its own flight only, and every drone
has its own random streams already (sim.swarm.Swarm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.errors import InputError


@dataclass(frozen=True)
class Batch:
    """Per drone (n,): `flight` the copy it belongs to (downwash acts within a flight only), `thrust_noise` the
    relative σ of its motors' thrust error (the vehicle's nominal is sim.params.Quadrotor.thrust_noise) and
    `downwash` the scale of the force its jet exerts on the drones below it (1 nominal, sim.downwash)."""

    flight: np.ndarray
    thrust_noise: np.ndarray
    downwash: np.ndarray

    def check(self, n: int) -> None:
        """InputError unless every field has one finite, non-negative value per drone of an n-drone swarm."""
        for name in ("flight", "thrust_noise", "downwash"):
            value = np.asarray(getattr(self, name))
            if value.shape != (n,) or not np.all(np.isfinite(value)) or np.any(value < 0):
                raise InputError(f"batch {name}: expected {n} finite values ≥ 0, got shape {value.shape}")
