"""Metrics against closed-form answers on known inputs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis.metrics import (
    error_stats,
    hover_stats,
    min_separation,
    peak_acceleration,
    polyline_distance,
)
from analysis.reference import ScheduleIntent, TimeWarp


def test_error_stats_are_the_seeds_avg_mse_max() -> None:
    s = error_stats(np.array([0.1, 0.2, 0.3, 0.4]))
    assert s.avg == pytest.approx(0.25)
    assert s.mse == pytest.approx((0.01 + 0.04 + 0.09 + 0.16) / 4)
    assert s.max == pytest.approx(0.4)
    assert s.samples == 4


def test_error_stats_of_nothing_is_nan_not_zero() -> None:
    s = error_stats(np.zeros(0))
    assert s.samples == 0 and np.isnan(s.avg)


def test_polyline_distance_closed_form() -> None:
    # An L-shaped path: (0,0,0) → (1,0,0) → (1,1,0).
    path = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.0]])
    pts = np.array([[0.5, -0.3, 0], [2, 0.5, 0], [-1, 0, 0], [0.5, 0.5, 0.4], [1, 0, 0]])
    expected = [0.3, 1.0, 1.0, np.hypot(0.5, 0.4), 0.0]
    assert polyline_distance(pts, path) == pytest.approx(expected)


def test_polyline_distance_single_vertex_and_repeated_vertices() -> None:
    pts = np.array([[3.0, 4.0, 0.0]])
    assert polyline_distance(pts, np.zeros((1, 3))) == pytest.approx([5.0])
    assert polyline_distance(pts, np.zeros((3, 3))) == pytest.approx([5.0])  # waits: zero-length segments


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=9, max_size=9), st.floats(0, 1))
def test_polyline_distance_zero_on_the_path_and_below_any_vertex(coords: list[float], s: float) -> None:
    v = np.array(coords).reshape(3, 3)
    on_path = v[1] + s * (v[2] - v[1])
    assert polyline_distance(on_path[None], v)[0] == pytest.approx(0.0, abs=1e-9)
    p = np.array([[1.0, -2.0, 0.5]])
    assert polyline_distance(p, v)[0] <= np.linalg.norm(v - p, axis=1).min() + 1e-12


def test_min_separation_is_ellipsoid_normalised() -> None:
    t = np.linspace(0, 1, 11)
    a = np.zeros((11, 3))
    b = np.zeros((11, 3))
    b[:, 2] = 1.2 - t  # closes vertically from 1.2 m to 0.2 m
    c = np.zeros((11, 3))
    c[:, 0] = 5.0
    radii = np.array([[0.12, 0.12, 0.3]] * 3)
    sep = min_separation(t, np.stack([a, b, c]), radii)
    assert sep.value == pytest.approx(0.2 / 0.6)  # two identical ellipsoids: limit 2 × 0.3 m vertically
    assert sep.pair == (0, 1)
    assert sep.time == pytest.approx(1.0)


def test_min_separation_of_one_drone_is_infinite() -> None:
    sep = min_separation(np.arange(3.0), np.zeros((1, 3, 3)), np.ones((1, 3)))
    assert sep.value == np.inf and sep.pair is None


def test_hover_stats_centre_and_spread() -> None:
    ring = np.array([[1, 0, 1], [-1, 0, 1], [0, 1, 1], [0, -1, 1.0]]) * [0.05, 0.05, 1] + [1, 1, 0]
    h = hover_stats(ring)
    assert h.centre == pytest.approx([1, 1, 1])
    assert h.stats.avg == pytest.approx(0.05) and h.stats.max == pytest.approx(0.05)
    assert h.stats.mse == pytest.approx(0.0025)


def test_peak_acceleration_of_constant_acceleration() -> None:
    t = np.linspace(0, 2, 201)
    v = np.stack([1.5 * t, np.zeros_like(t), -2.0 * t], axis=1)
    assert peak_acceleration(t, v) == pytest.approx(2.5)


def test_schedule_intent_through_a_time_warp() -> None:
    # Move 0 → 1 m in x over s ∈ [0, 2], wait until s = 3; flight time runs twice as slow.
    rows = np.array([[0, 2, 0, 0, 1, 1, 0, 1], [2, 3, 1, 0, 1, 1, 0, 1.0]])
    warp = TimeWarp(np.array([[0, 0], [3, 6.0]]))
    intent = ScheduleIntent(rows, warp)
    p = intent.position(np.array([0, 2, 4, 6, 9.0]))
    assert p[:, 0] == pytest.approx([0, 0.5, 1, 1, 1])
    assert p[:, 2] == pytest.approx([1] * 5)
    assert intent.path == pytest.approx(np.array([[0, 0, 1], [1, 0, 1], [1, 0, 1.0]]))
    assert warp.flight_time(warp.schedule_time(np.array([1.7]))) == pytest.approx([1.7])
