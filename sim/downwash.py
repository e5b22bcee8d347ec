"""Downwash: the air a flying Crazyflie pushes down, acting as a downward force on drones beneath it.

An empirical envelope, not a flow simulation. Directly below a drone hovering at full weight, the force on the
drone beneath is F0 · exp(−dz / DECAY) of its weight, spread sideways as a Gaussian jet whose width grows with
the distance below (b = B0 + SPREAD · dz), scaled by the upper drone's thrust over its weight, and growing over
the first RAMP below the rotors as the jet forms. Constants chosen to match the magnitudes reported for
Crazyflies: Jain et al. 2019 (ICUAS, "Modeling of aerodynamic disturbances for proximity flight of multirotors")
and Shi et al. 2020 (Neural-Swarm) measured downward forces of a large fraction of the weight within ≈ 0.15 m
below and a few per cent beyond ≈ 0.4 m, narrow sideways (≈ 0.1 m); Hönig et al. 2018 set the planner's
ellipsoid (0.12 m sideways, 0.30 m vertical radius) where the lower drone's tracking stays acceptable. Here
a drone straight below feels ≈ 50 % of its weight at 0.10 m, 34 % at 0.15 m, 10 % at 0.30 m, 2 % at 0.50 m;
0.15 m to the side of a drone 0.15 m above, < 4 %. The constants are this reading of the reported magnitudes,
not a fit to data.
"""

from __future__ import annotations

import numpy as np

from sim.params import GRAVITY

F0 = 1.2  # fraction of the lower drone's weight, the envelope's scale
DECAY = 0.12  # m, vertical distance over which the force falls by a factor e
B0 = 0.07  # m, jet half-width at the rotors (≈ arm + propeller radius)
SPREAD = 0.2  # jet widening per metre below
RAMP = 0.05  # m below the rotors over which the jet forms


def downwash_acceleration(pos: np.ndarray, thrust_ratio: np.ndarray, group: np.ndarray | None = None) -> np.ndarray:
    """Vertical acceleration (n, 3) m/s² (≤ 0, z only) each drone gets from the jets of the drones above it.

    `pos` (n, 3) m; `thrust_ratio` (n,) each drone's total thrust over its weight (0 with motors off); with `group`
    (n,) a drone feels only the drones of its own group (independent flights in one simulation, sim.batch).
    """
    dz = pos[None, :, 2] - pos[:, None, 2]  # [j, i]: how far drone i is above drone j
    d = pos[None, :, :2] - pos[:, None, :2]
    r2 = (d * d).sum(axis=2)
    above = np.maximum(dz, 0.0)
    width = B0 + SPREAD * above
    share = np.exp(-r2 / (width * width)) * np.minimum(above / RAMP, 1.0) * np.exp(-above / DECAY)
    if group is not None:
        share *= group[None, :] == group[:, None]
    acc = np.zeros_like(pos)
    acc[:, 2] = -GRAVITY * F0 * (share * thrust_ratio[None, :]).sum(axis=1)
    return acc
