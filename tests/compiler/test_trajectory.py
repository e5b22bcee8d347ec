"""Trajectory model: evaluation (incl. exactly at the end), Bézier form, poly4d, compressed and CSV round trips."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import bezier
from core.errors import InputError, ModelError
from core.trajectory import POLY4D_BYTES, Trajectory


def chained(rng: np.random.Generator, k: int, durations: np.ndarray) -> Trajectory:
    """A random C0 trajectory of k pieces (each piece starts where the previous ended)."""
    ctrl = rng.uniform(-2, 2, size=(k, 4, 8))
    for j in range(1, k):
        ctrl[j, :, 0] = ctrl[j - 1, :, -1]
    return Trajectory.from_bezier(ctrl, durations)


def test_bezier_round_trip_and_ends() -> None:
    rng = np.random.default_rng(1)
    ctrl = rng.normal(size=(3, 4, 8))
    d = np.array([0.4, 1.3, 2.0])
    tr = Trajectory.from_bezier(ctrl, d)
    assert np.allclose(tr.to_bezier(), ctrl, atol=1e-10)
    # a Bézier piece starts at its first and ends at its last control point
    starts = tr.starts
    left = tr.eval(starts[:-1] + 0.0)
    assert np.allclose(left, ctrl[:, :, 0])
    assert np.allclose(tr.eval(np.array([tr.duration]))[0], ctrl[-1, :, -1])
    # first derivative at a piece start: 7 (P1 - P0) / T
    v0 = tr.eval(np.array([0.0]), 1)[0]
    assert np.allclose(v0, 7 * (ctrl[0, :, 1] - ctrl[0, :, 0]) / d[0])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.01, 5.0), min_size=1, max_size=12), st.integers(0, 2**31 - 1))
def test_eval_exactly_at_end_and_beyond(durations: list[float], seed: int) -> None:
    """The Crazyswarm2 trap: evaluating at the accumulated end time must give the last point, never fail."""
    tr = chained(np.random.default_rng(seed), len(durations), np.array(durations))
    end = tr.duration
    at_end = tr.eval(np.array([end, float(np.sum(np.float32(durations)))]))
    assert np.all(np.isfinite(at_end))
    assert np.allclose(at_end[0], tr.to_bezier()[-1, :, -1], atol=1e-8)
    beyond = tr.eval(np.array([end + 1.0, end + 100.0]), 0)
    assert np.allclose(beyond, at_end[0], atol=1e-8)
    for order in (1, 2, 3, 4):
        assert np.all(tr.eval(np.array([end + 1e-6, end + 5.0]), order) == 0.0)
    assert np.allclose(tr.eval(np.array([-1.0]))[0], tr.coeffs[0, :, 0])


def test_derivatives_match_finite_differences() -> None:
    tr = chained(np.random.default_rng(3), 4, np.array([0.5, 0.8, 1.1, 0.7]))
    t = np.linspace(0.05, tr.duration - 0.05, 37)
    h = 1e-5
    for order in range(1, 5):
        fd = (tr.eval(t + h, order - 1) - tr.eval(t - h, order - 1)) / (2 * h)
        ok = np.abs(fd - tr.eval(t, order)) <= 1e-3 * (1 + np.abs(fd))
        # away from joints (derivatives may jump there in a random C0 trajectory)
        near_joint = np.min(np.abs(t[:, None] - tr.starts[None, 1:-1]), axis=1) < 2 * h
        assert np.all(ok[~near_joint])


def test_split_matrix_gives_the_sub_curve() -> None:
    rng = np.random.default_rng(4)
    ctrl = rng.normal(size=(1, 4, 8))
    tr = Trajectory.from_bezier(ctrl, np.array([2.0]))
    sub = np.einsum("ij,aj->ai", bezier.split_matrix(0.25, 0.75), ctrl[0])
    part = Trajectory.from_bezier(sub[None], np.array([1.0]))
    t = np.linspace(0, 1, 11)
    assert np.allclose(part.eval(t), tr.eval(0.5 + t), atol=1e-9)


def test_cost_hessian_is_the_integral() -> None:
    p = np.random.default_rng(5).normal(size=8)
    tr = Trajectory.from_bezier(np.tile(p, (1, 4, 1)), np.array([1.0]))
    t = np.linspace(0, 1, 20001)
    for order in (2, 4):
        val = tr.eval(t, order)[:, 0]
        assert p @ bezier.cost_hessian(order) @ p == pytest.approx(np.trapezoid(val**2, t), rel=1e-6)


def test_poly4d_layout_and_round_trip() -> None:
    tr = chained(np.random.default_rng(6), 5, np.array([0.5, 1.0, 0.25, 2.0, 1.5]))
    data = tr.poly4d_bytes()
    assert len(data) == 5 * POLY4D_BYTES
    raw = np.frombuffer(data, dtype="<f4").reshape(5, 33)
    assert np.allclose(raw[:, 32], tr.durations)  # duration last
    assert np.allclose(raw[2, 8:16], tr.coeffs[2, 1], rtol=1e-6)  # y coefficients second
    back = Trajectory.from_poly4d_bytes(data, 5)
    assert np.allclose(back.coeffs, tr.coeffs.astype(np.float32), rtol=0, atol=0)
    with pytest.raises(ModelError):
        Trajectory.from_poly4d_bytes(data[:-1], 5)


def test_compressed_round_trip_quantises_to_mm() -> None:
    tr = chained(np.random.default_rng(7), 6, np.array([0.5, 1.0, 0.25, 2.0, 1.5, 0.001]))
    data = tr.compressed_bytes()
    back = Trajectory.from_compressed_bytes(data)
    assert back.n_pieces == 6
    assert np.allclose(back.durations, tr.durations)
    assert np.abs(back.to_bezier()[:, :3] - tr.to_bezier()[:, :3]).max() <= 0.5e-3 + 1e-12
    assert data[-3:] == b"\0\0\0"  # explicit zero-duration terminator
    # all four axes degree-7: 8 start + per segment 3 + 4 * 7 * 2 bytes + 3 terminator
    assert len(data) == 8 + 6 * (3 + 56) + 3


def test_compressed_uses_small_types_for_holds_and_lines() -> None:
    ctrl = np.zeros((3, 4, 8))
    ctrl[0, :3] = bezier.elevate_linear(np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 1.0]))
    ctrl[1, :3] = np.array([1.0, 0.0, 1.0])[:, None]
    ctrl[2, :3] = bezier.elevate_linear(np.array([1.0, 0.0, 1.0]), np.array([1.0, 1.0, 1.0]))
    tr = Trajectory.from_bezier(ctrl, np.array([1.0, 0.5, 1.0]))
    data = tr.compressed_bytes()
    # start 8; move in x: 3 + 2 (x linear); hold: 3; move in y: 3 + 2; terminator 3
    assert len(data) == 8 + 5 + 3 + 5 + 3
    back = Trajectory.from_compressed_bytes(data)
    t = np.linspace(0, 2.5, 26)
    assert np.allclose(back.eval(t), tr.eval(t), atol=1e-9)


def test_compressed_rejects_sub_millisecond_durations() -> None:
    tr = chained(np.random.default_rng(8), 2, np.array([0.5, 0.2505]))
    with pytest.raises(ModelError, match="milliseconds"):
        tr.compressed_bytes()


def test_csv_round_trip_and_bad_rows(tmp_path) -> None:
    from formats import crazyswarm_csv

    tr = chained(np.random.default_rng(9), 3, np.array([0.5, 1.0, 0.75]))
    p = tmp_path / "t.csv"
    p.write_text(crazyswarm_csv.format_trajectory(tr))
    back = crazyswarm_csv.read_trajectory(p)
    assert np.array_equal(back.coeffs, tr.coeffs) and np.array_equal(back.durations, tr.durations)
    lines = p.read_text().splitlines()
    p.write_text("\n".join([*lines[:2], "1.0,2.0,x", *lines[2:]]))
    with pytest.raises(InputError, match=r"t\.csv:3: expected 33"):
        crazyswarm_csv.read_trajectory(p)
    p.write_text("duration,a,b\n")
    with pytest.raises(InputError, match=r"t\.csv:1:"):
        crazyswarm_csv.read_trajectory(p)
