"""A gentle figure-8 (peak speed ≈ 1 m/s) as poly4d pieces, shared by the UDP and fast-forward tests."""

from __future__ import annotations

import numpy as np

from sim import pptraj

AMPLITUDE = (0.6, 0.3)  # m, x and y
HEIGHT = 1.0  # m
DURATION = 11.0  # s
PIECES = 11


def phase(t: np.ndarray) -> np.ndarray:
    """Rest-to-rest phase 0 → 2π over DURATION, so the curve starts and ends at rest."""
    s = np.clip(t / DURATION, 0.0, 1.0)
    return 2 * np.pi * (35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7)


def position(t: np.ndarray) -> np.ndarray:
    """Points (k, 3) m of the figure-8 at times t (k,) s from its start."""
    p = phase(np.asarray(t, dtype=float))
    return np.column_stack([AMPLITUDE[0] * np.sin(p), AMPLITUDE[1] * np.sin(2 * p), np.full_like(p, HEIGHT)])


def pieces() -> list[pptraj.Piece]:
    """Least-squares degree-7 fits, one per second."""
    out = []
    length = DURATION / PIECES
    for i in range(PIECES):
        tau = np.linspace(0.0, length, 60)
        points = position(i * length + tau)
        coeffs = np.zeros((4, 8))
        for axis in range(3):
            coeffs[axis] = np.polynomial.polynomial.polyfit(tau, points[:, axis], 7)
        out.append(pptraj.Piece(coeffs=coeffs, duration=length))
    return out


def poly4d_bytes() -> bytes:
    """The pieces in trajectory memory layout (33 float32 each)."""
    return pptraj.pack_poly4d(pieces())
