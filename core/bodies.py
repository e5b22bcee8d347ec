"""Bodies and the envelope a pair of them must keep apart: the separation geometry every package checks against.

Separation limit of agents a, b with ellipsoid radii ra, rb (spheres: all three equal): their centres must stay
outside the Minkowski sum of the two ellipsoids. For proportional shapes (spheres of any radii, identical
ellipsoids) that sum is the ellipsoid with radii ra + rb, and the check is exact. For other (mixed) shapes we use
the outer ellipsoid c² = (1 + 1/p)·ra² + (1 + p)·rb² with p = ‖ra‖/‖rb‖ (Kurzhanski's bound, trace-minimal), which
contains the true sum: conservative, and equal to ra + rb whenever the shapes are proportional.
"""

from __future__ import annotations

import numpy as np


def separation_radii(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """Radii (…, 3) of an ellipsoid containing the Minkowski sum of axis-aligned ellipsoids ra and rb (…, 3)."""
    p = np.linalg.norm(ra, axis=-1, keepdims=True) / np.linalg.norm(rb, axis=-1, keepdims=True)
    return np.sqrt((1 + 1 / p) * ra**2 + (1 + p) * rb**2)
