"""Lattice roadmaps: exact capsule-vs-box clearance, neighbour counts, and no kept edge ever touching an obstacle."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.errors import ModelError
from core.model import Box, Scene
from formats.boox import read_map
from mapf.lattice import lattice_roadmap, segment_box_distance

MAPS = Path(__file__).resolve().parents[2] / "maps"
small = st.integers(-2000, 2000).map(lambda k: k / 1000)
vec = st.tuples(small, small, small).map(np.array)


def _sampled_distance(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray, n: int = 20001) -> float:
    s = np.linspace(0, 1, n)[:, None]
    return float(Box(lo, hi).distance(a + s * (b - a)).min())


@settings(max_examples=200, deadline=None)
@given(vec, vec, vec, st.tuples(*(st.integers(1, 1500),) * 3).map(lambda x: np.array(x) / 1000))
def test_segment_box_distance_is_exact(a: np.ndarray, b: np.ndarray, lo: np.ndarray, size: np.ndarray) -> None:
    hi = lo + size
    d = float(segment_box_distance(a, b, lo, hi))
    sampled = _sampled_distance(a, b, lo, hi)
    step = float(np.linalg.norm(b - a)) / 20000
    assert d <= sampled + 1e-9  # never above a real distance (so never keeps a colliding edge)
    assert d >= sampled - step  # and not below the sampled minimum by more than the sampling step


def test_segment_box_distance_known_cases() -> None:
    lo, hi = np.full(3, -0.5), np.full(3, 0.5)
    assert segment_box_distance(np.array([-1, 0, 2.0]), np.array([1, 0, 2.0]), lo, hi) == pytest.approx(1.5)
    assert segment_box_distance(np.array([-2, 0, 0.0]), np.array([2, 0, 0.0]), lo, hi) == 0.0  # through it
    # Passing a corner diagonally: closest to the edge x = y = 0.5 at distance 1/√2 (from the line x + y = 2).
    assert segment_box_distance(np.array([2, 0, 0.0]), np.array([0, 2, 0.0]), lo, hi) == pytest.approx(
        np.sqrt(2) / 2)
    assert segment_box_distance(np.array([1, 1, 1.0]), np.array([1, 1, 1.0]), lo, hi) == pytest.approx(
        np.sqrt(3) / 2)  # a point


@pytest.mark.parametrize("conn", [6, 18, 26])
def test_empty_arena_has_every_neighbour(conn: int) -> None:
    sc = Scene(Box([0, 0, 0], [2.0, 1.5, 1.0]))
    rm = lattice_roadmap(sc, 0.5, conn)
    shape = (5, 4, 3)
    assert rm.n_vertices == np.prod(shape)
    offsets = [d for d in itertools.product((-1, 0, 1), repeat=3) if 0 < np.abs(d).sum() <= {6: 1, 18: 2, 26: 3}[conn]]
    expected = sum(np.prod([n - abs(k) for n, k in zip(shape, d, strict=True)]) for d in offsets) // 2
    assert len(rm.edges) == expected
    np.testing.assert_allclose(rm.edge_lengths.max(), 0.5 * np.sqrt({6: 1, 18: 2, 26: 3}[conn]))


def test_thesis_grid_is_the_one_layer_lattice() -> None:
    """Fig. 4.1a (3 × 3, spacing 0.6 m, inset 0.4 m, at 1.0 m) with the thesis' vertex numbering."""
    sc = Scene(Box([0, 0, 0], [1.8, 1.8, 2.0]))
    rm = lattice_roadmap(sc, 0.6, 6, obstacle_radius=0.2, inset=0.4, heights=[1.0])
    ref = read_map(MAPS / "aviary_4_1a.mapR")
    np.testing.assert_array_equal(rm.positions, ref.positions)
    np.testing.assert_array_equal(rm.edges, ref.edges)


def test_default_lattice_is_centred_and_inside_the_reach_of_the_body() -> None:
    rm = lattice_roadmap(Scene(Box([0, 0, 0], [1.8, 1.8, 2.0])), 0.3, 6, obstacle_radius=0.15)
    assert sorted(set(rm.positions[:, 0].tolist())) == pytest.approx([0.15, 0.45, 0.75, 1.05, 1.35, 1.65])
    assert sorted(set(rm.positions[:, 2].tolist())) == pytest.approx([0.25, 0.55, 0.85, 1.15, 1.45, 1.75])


boxes = st.lists(
    st.tuples(st.integers(0, 2500), st.integers(0, 2500), st.integers(0, 1500), st.integers(100, 1200),
              st.integers(100, 1200), st.integers(100, 1500)),
    min_size=1, max_size=3,
)


@settings(max_examples=25, deadline=None)
@given(boxes, st.sampled_from([6, 18, 26]), st.integers(50, 300), st.sampled_from([0.35, 0.5]))
def test_kept_edges_clear_and_dropped_edges_collide(spec: list, conn: int, r_mm: int, spacing: float) -> None:
    r = r_mm / 1000
    obstacles = tuple(Box(np.array(b[:3]) / 1000, (np.array(b[:3]) + np.array(b[3:])) / 1000) for b in spec)
    sc = Scene(Box([0, 0, 0], [3.0, 3.0, 2.0]), obstacles)
    rm = lattice_roadmap(sc, spacing, conn, obstacle_radius=r)
    full = lattice_roadmap(Scene(sc.arena), spacing, conn, obstacle_radius=r)
    s = np.linspace(0, 1, 201)[None, :, None]
    a, b = rm.positions[rm.edges[:, 0]], rm.positions[rm.edges[:, 1]]
    pts = a[:, None] + s * (b - a)[:, None]
    assert np.all(sc.clearance(pts) >= r - 1e-9), "a kept edge's swept sphere touches a box or leaves the arena"
    # Exactness: an edge of the obstacle-free lattice between two kept vertices is dropped only if it truly collides.
    kept = {tuple(p) for p in rm.positions.round(6).tolist()}
    kept_edges = {frozenset((tuple(rm.positions[i].round(6)), tuple(rm.positions[j].round(6))))
                  for i, j in rm.edges.tolist()}
    for i, j in full.edges.tolist():
        pi, pj = tuple(full.positions[i].round(6)), tuple(full.positions[j].round(6))
        if pi in kept and pj in kept and frozenset((pi, pj)) not in kept_edges:
            d = segment_box_distance(full.positions[i], full.positions[j], sc.obstacle_lo, sc.obstacle_hi).min()
            assert d < r


def test_bad_parameters_raise() -> None:
    sc = Scene(Box([0, 0, 0], [1, 1, 1]))
    with pytest.raises(ModelError, match="connectivity"):
        lattice_roadmap(sc, 0.5, 8)
    with pytest.raises(ModelError, match="spacing"):
        lattice_roadmap(sc, 0.0)
