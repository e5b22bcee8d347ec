"""Candidate landing spots: a horizontal grid around the point below a drone, nearest first. One grid for the
uploader's pads and landing spots (compiler.pads) and the compiler's abort contingency (compiler.contingency)."""

from __future__ import annotations

import numpy as np

#: Grid step (m) of the candidate spots and the farthest (m) a spot may be from below the drone.
STEP, REACH = 0.3, 1.8


def offsets() -> np.ndarray:
    """Candidate horizontal offsets (k, 2), nearest first (ties in a fixed order): (0, 0) first."""
    r = round(REACH / STEP)
    g = np.arange(-r, r + 1) * STEP
    xy = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    xy = xy[np.linalg.norm(xy, axis=1) <= REACH + 1e-9]
    return xy[np.lexsort((np.arctan2(xy[:, 1], xy[:, 0]), np.round(np.linalg.norm(xy, axis=1), 9)))]
