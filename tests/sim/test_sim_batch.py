"""Independent flights in one simulation (sim.batch): no downwash between them, each drone its own thrust noise
and jet strength."""

from __future__ import annotations

import numpy as np
import pytest

from core.errors import InputError
from sim.batch import Batch
from sim.commands import GoTo, Takeoff
from sim.fastforward import fly

pytestmark = pytest.mark.timeout(60)

#: drone 0 hovers at 1 m, drone 1 comes to wait 0.15 m straight above it (inside its downwash envelope)
PLAN = [[Takeoff(0.0, 1.0, 2.0)], [Takeoff(0.0, 1.15, 2.0), GoTo(2.5, 0.0, 0.0, 1.15, 0.0, 2.0)]]
STARTS = [[0.0, 0.0, 0.0], [-1.0, 0.5, 0.0]]


def _dip(batch: Batch | None) -> float:
    """Drone 0's largest height error (m) once it hovers, drone 1 above it from 4.5 s."""
    flown = fly(PLAN, STARTS, noise=0.0, duration=8.0, batch=batch)
    return float(np.abs(flown.pos[0, flown.t > 3.0, 2] - 1.0).max())


def test_drones_of_other_flights_do_not_push_and_the_jet_scales() -> None:
    ones = np.ones(2)
    same = _dip(Batch(np.array([0, 0]), 0.008 * ones, ones))
    assert same > 0.04  # one flight: the upper drone's jet pushes the lower one down
    assert _dip(Batch(np.array([0, 1]), 0.008 * ones, ones)) < 0.001  # two flights: nothing between them
    assert _dip(Batch(np.array([0, 0]), 0.008 * ones, np.array([1.0, 2.0]))) > same + 0.01  # a stronger jet


def test_each_drone_has_its_own_thrust_noise() -> None:
    plan = [[Takeoff(0.0, 1.0, 2.0)], [Takeoff(0.0, 1.0, 2.0)]]
    batch = Batch(np.array([0, 1]), np.array([0.0, 0.05]), np.ones(2))
    flown = fly(plan, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], localisation="mocap", exact_estimate=True, duration=8.0,
                batch=batch)
    hover = flown.t > 3.0
    error = np.linalg.norm(flown.pos[:, hover] - flown.sp_pos[:, hover], axis=2).max(axis=1)
    assert error[0] < 0.002 < 0.01 < error[1]


def test_a_batch_needs_one_value_per_drone() -> None:
    with pytest.raises(InputError, match="batch thrust_noise"):
        fly(PLAN, STARTS, duration=1.0, batch=Batch(np.array([0, 1]), np.array([0.008]), np.ones(2)))
