"""Degree-7 Bernstein (Bézier) algebra on the unit interval: basis changes, sub-curves, derivatives, cost Hessians.

All matrices act on control points along their first axis: `ctrl` (8, …) → `M @ ctrl`. A piece of duration T
with control points P is p(t) = Σ P_i B_i(t / T); its power coefficients in raw seconds are (M_b2m @ P) / T^j.
"""

from __future__ import annotations

from functools import cache
from math import comb, factorial

import numpy as np

DEGREE = 7
SIZE = DEGREE + 1


def _b2m() -> np.ndarray:
    """M[j, i]: coefficient of u^j in the Bernstein polynomial B_i(u) of degree 7."""
    m = np.zeros((SIZE, SIZE))
    for j in range(SIZE):
        for i in range(j + 1):
            m[j, i] = comb(DEGREE, j) * comb(j, i) * (-1) ** (j - i)
    return m


#: Bernstein control points → monomial coefficients in u ∈ [0, 1], and back.
BERNSTEIN_TO_MONOMIAL = _b2m()
MONOMIAL_TO_BERNSTEIN = np.linalg.inv(BERNSTEIN_TO_MONOMIAL)
BERNSTEIN_TO_MONOMIAL.setflags(write=False)
MONOMIAL_TO_BERNSTEIN.setflags(write=False)
_POWERS = np.arange(SIZE)


def to_power(ctrl: np.ndarray, durations: np.ndarray) -> np.ndarray:
    """Control points (k, a, 8) over pieces of `durations` (k,) s → power coefficients (k, a, 8) in raw seconds."""
    mono = np.einsum("ji,kai->kaj", BERNSTEIN_TO_MONOMIAL, ctrl)
    return mono / np.asarray(durations, dtype=float)[:, None, None] ** _POWERS


def from_power(coeffs: np.ndarray, durations: np.ndarray) -> np.ndarray:
    """Power coefficients (k, a, 8) in raw seconds → Bernstein control points (k, a, 8)."""
    mono = coeffs * np.asarray(durations, dtype=float)[:, None, None] ** _POWERS
    return np.einsum("ij,kaj->kai", MONOMIAL_TO_BERNSTEIN, mono)


@cache
def split_matrix(u0: float, u1: float) -> np.ndarray:
    """S (8, 8): control points of the sub-curve on [u0, u1] ⊂ [0, 1] are S @ P (exact, linear in P)."""
    h = u1 - u0
    sub = np.zeros((SIZE, SIZE))  # monomial a_j u^j with u = u0 + h v → coefficients in v
    for j in range(SIZE):
        for k in range(j + 1):
            sub[k, j] = comb(j, k) * u0 ** (j - k) * h**k
    out = MONOMIAL_TO_BERNSTEIN @ sub @ BERNSTEIN_TO_MONOMIAL
    out.setflags(write=False)
    return out


_BINOM = np.array([[comb(j, k) for j in range(SIZE)] for k in range(SIZE)], dtype=float)  # [k, j] = C(j, k)
_KJ = np.arange(SIZE)[None, :] - np.arange(SIZE)[:, None]  # [k, j] = j - k


def split_matrices(u0: np.ndarray, u1: np.ndarray) -> np.ndarray:
    """Vectorised split_matrix: (r, 8, 8) for sub-intervals [u0, u1] (r,) ⊂ [0, 1]."""
    u0 = np.asarray(u0, dtype=float).reshape(-1)
    h = np.asarray(u1, dtype=float).reshape(-1) - u0
    k = np.arange(SIZE)
    sub = _BINOM * np.where(_KJ >= 0, u0[:, None, None] ** np.maximum(_KJ, 0), 0.0) * h[:, None, None] ** k[:, None]
    return MONOMIAL_TO_BERNSTEIN @ sub @ BERNSTEIN_TO_MONOMIAL


def derivative_weights(u: np.ndarray, order: int) -> np.ndarray:
    """(len(u), 8): weights of the control points in the `order`-th u-derivative at u."""
    j = np.arange(SIZE)
    fall = np.array([factorial(x) / factorial(x - order) if x >= order else 0.0 for x in j])
    mono = fall * np.asarray(u, dtype=float)[:, None] ** np.maximum(j - order, 0) * (j >= order)
    return mono @ BERNSTEIN_TO_MONOMIAL


@cache
def end_derivative_rows(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows (8,) giving the `order`-th derivative in u at u = 0 and at u = 1 from the control points."""
    scale = factorial(DEGREE) / factorial(DEGREE - order)
    start = np.zeros(SIZE)
    end = np.zeros(SIZE)
    for j in range(order + 1):
        c = comb(order, j) * (-1) ** (order - j) * scale
        start[j] += c
        end[DEGREE - order + j] += c
    start.setflags(write=False)
    end.setflags(write=False)
    return start, end


@cache
def cost_hessian(order: int) -> np.ndarray:
    """H (8, 8) with ∫₀¹ |d^order p / du^order|² du = Pᵀ H P for one axis of control points P."""
    q = np.zeros((SIZE, SIZE))
    for i in range(order, SIZE):
        for j in range(order, SIZE):
            ci = factorial(i) / factorial(i - order)
            cj = factorial(j) / factorial(j - order)
            q[i, j] = ci * cj / (i + j - 2 * order + 1)
    h = BERNSTEIN_TO_MONOMIAL.T @ q @ BERNSTEIN_TO_MONOMIAL
    h = (h + h.T) / 2
    h.setflags(write=False)
    return h


def elevate_linear(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Control points (…, 8) of the straight constant-velocity curve from p0 to p1 (…) as a degree-7 Bézier."""
    u = _POWERS / DEGREE
    return np.asarray(p0)[..., None] + (np.asarray(p1) - np.asarray(p0))[..., None] * u
