"""Geometric primitives of the compiler against brute force: segment distances, segment–box closest points, and
the obstacle halfspaces of the corridors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from compiler.corridor import _obstacle_halfspaces, segment_box_closest
from compiler.relative import closest_points
from core.model import Box, Scene

coords = st.lists(st.floats(-2, 2, allow_nan=False), min_size=12, max_size=12)


@settings(max_examples=200, deadline=None)
@given(coords, st.booleans())
def test_segment_segment_distance_matches_dense_sampling(v: list[float], degenerate: bool) -> None:
    a0, a1, b0, b1 = (np.array(v[k : k + 3]) for k in range(0, 12, 3))
    if degenerate:
        b1 = b0.copy()  # a point, the case that once returned the wrong end
    pa, pb = closest_points(a0[None], a1[None], b0[None], b1[None])
    d = float(np.linalg.norm(pb - pa))
    s = np.linspace(0, 1, 401)
    pts_a = a0 + s[:, None] * (a1 - a0)
    pts_b = b0 + s[:, None] * (b1 - b0)
    brute = np.linalg.norm(pts_a[:, None] - pts_b[None], axis=2).min()
    assert d <= brute + 1e-6  # segments shorter than 1e-6 count as points
    assert d >= brute - 2e-2 * (np.linalg.norm(a1 - a0) + np.linalg.norm(b1 - b0)) - 1e-9


@settings(max_examples=100, deadline=None)
@given(coords)
def test_segment_box_closest_points(v: list[float]) -> None:
    a, b = np.array(v[:3]), np.array(v[3:6])
    lo = np.minimum(v[6:9], v[9:12])
    hi = lo + 0.1 + np.abs(np.array(v[9:12]) - np.array(v[6:9]))
    p, q = segment_box_closest(a[None], b[None], lo[None], hi[None])
    s = np.linspace(0, 1, 2001)
    pts = a + s[:, None] * (b - a)
    brute = np.linalg.norm(pts - np.clip(pts, lo, hi), axis=1).min()
    assert abs(np.linalg.norm(p - q) - brute) <= 1e-3
    assert np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12)


@settings(max_examples=300, deadline=None)
@given(coords, st.floats(0.05, 0.3))
@example([1.15, -0.5, 1.15, 1.15, 1.5, 1.15, 0.0, 0.0, 0.0, 0.9, 0.9, 0.9], 0.2)  # along an edge, 0.212 from it
def test_obstacle_halfspace_keeps_the_radius_from_the_whole_box(v: list[float], r: float) -> None:
    """For a segment that keeps r from a box (a schedule that validates), the corridor’s halfspace holds both ends
    (the seed is feasible) and every point it admits keeps r from the box — also past an edge or a corner, where
    the box inflated by r on every axis reaches beyond the rounded envelope the schedule keeps."""
    a, b = np.array(v[:3]), np.array(v[3:6])
    lo = np.minimum(v[6:9], v[9:12])
    hi = lo + 0.1 + np.abs(np.array(v[9:12]) - np.array(v[6:9]))
    p, q = segment_box_closest(a[None], b[None], lo[None], hi[None])
    if np.linalg.norm(p - q) < r + 1e-6:
        return  # the schedule itself would come too close: refused before any QP
    scene = Scene(Box([-5.0, -5.0, -5.0], [5.0, 5.0, 5.0]), (Box(lo, hi),))
    seg = lambda x: x[None, None]  # noqa: E731 - one drone, one step
    _, _, nrm, off = _obstacle_halfspaces(seg(a), seg(b), seg(np.minimum(a, b) - 9), seg(np.maximum(a, b) + 9),
                                          np.array([r]), scene)
    assert len(off) == 1
    n, o = nrm[0], float(off[0])
    assert n @ a >= o - 1e-9 and n @ b >= o - 1e-9
    support = float(np.maximum(n * lo, n * hi).sum())  # the box's farthest reach along n
    assert o - support >= r - 1e-9  # distance from the halfspace to the box


def test_verifier_separation_is_exact_against_brute_force() -> None:
    """The chunk screening must not change the minimum: compare with every pair at every sample."""
    from compiler.verify import _separation
    from core.bodies import separation_radii

    rng = np.random.default_rng(11)
    n, t = 12, 1000
    walk = np.cumsum(rng.normal(scale=0.02, size=(n, t, 3)), axis=1) + rng.uniform(0, 3, size=(n, 1, 3))
    radii = np.tile([0.12, 0.12, 0.3], (n, 1))
    got, _ = _separation([], walk, radii, np.arange(t) * 0.01)
    ii, jj = np.triu_indices(n, 1)
    d = (walk[ii] - walk[jj]) / separation_radii(radii[ii], radii[jj])[:, None, :]
    assert got == pytest.approx(np.sqrt((d**2).sum(axis=2)).min(), rel=1e-12)
