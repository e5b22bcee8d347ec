"""Take-off and landing as planned motions, checked exactly before any motor spins.

Every drone climbs straight up from its pad (where it sits) to its start height, then moves to its start at
that height, and after the trajectories descends straight down from its goal to the floor. In each of these
stages every drone flies the firmware's rest-to-rest profile over the same duration (a drone that does not move
holds still), so the relative motion of any two drones is a straight segment traversed monotonically: its
smallest ellipsoid-normalised distance is the distance of that segment from the origin, scaled by the pair's
separation radii (`core.bodies.separation_radii`) grown by the bundle's margin — exact, whatever the profile.
(Staggering vertical moves in time cannot help: two vertical columns are as far apart at every height as at
their closest, so two drones whose columns are too close — one pad for two, a drone landing onto another — are
unsafe in any order.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compiler.verify import SEP_TOL  # the shortfall of the normalised separation the verifier allows
from core.bodies import separation_radii


@dataclass(frozen=True)
class Conflict:
    """Drones a and b (indices) come to `separation` (1.0 = touching) in stage `stage`, `fraction` through it."""

    a: int
    b: int
    stage: int
    fraction: float
    separation: float


def stage_separation(frm: np.ndarray, to: np.ndarray, radii: np.ndarray, grow: float = 0.0
                     ) -> tuple[float, Conflict | None]:
    """Smallest normalised separation over stages where each drone moves straight from frm[s, i] to to[s, i]
    (s, n, 3) on one shared monotone profile, every pair's envelope grown by `grow` m (the compile's margin, as
    `compiler.verify` grows it); the worst pair as a Conflict if it is below 1 − SEP_TOL."""
    n = frm.shape[1]
    if n < 2:
        return float("inf"), None
    ii, jj = np.triu_indices(n, 1)
    c = separation_radii(radii[ii], radii[jj]) + grow  # (p, 3)
    r0 = (frm[:, ii] - frm[:, jj]) / c  # (s, p, 3): relative position at the stage's start, scaled
    r1 = (to[:, ii] - to[:, jj]) / c
    d = r1 - r0
    dd = np.einsum("spk,spk->sp", d, d)
    u = np.clip(np.divide(-np.einsum("spk,spk->sp", r0, d), dd, out=np.zeros_like(dd), where=dd > 0), 0.0, 1.0)
    dist = np.linalg.norm(r0 + u[..., None] * d, axis=-1)  # (s, p)
    s, p = np.unravel_index(int(np.argmin(dist)), dist.shape)
    best = float(dist[s, p])
    if best >= 1 - SEP_TOL:
        return best, None
    return best, Conflict(int(ii[p]), int(jj[p]), int(s), float(u[s, p]), best)
