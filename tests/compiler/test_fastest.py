"""`--fastest`: toppra's optimum under the verifier's limits (|a| as a norm, between gridpoints too, every drone),
the finer-grid candidate, and the flight near the optimum along its own paths."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from _compiler_cases import crossing

from compiler import compile_schedule, fastest, knobs, timewarp
from compiler.grid import step_grid
from compiler.layout import SEED, coarsest
from core import bezier
from core.model import Limits
from core.trajectory import MAX_POLY4D_PIECES, Trajectory

LINE = np.linspace(0.0, 1.0, 8)  # Bézier weights of a constant-speed line


def _line(p0: list[float], p1: list[float], profile: np.ndarray = LINE) -> np.ndarray:
    """Control points (3, 8) from p0 to p1 with the given Bézier time profile."""
    a, b = np.array(p0, dtype=float), np.array(p1, dtype=float)
    return a[:, None] + (b - a)[:, None] * profile[None, :]


def _accelerations(ctrl: np.ndarray, durations: np.ndarray, prof: timewarp.Profile) -> np.ndarray:
    """|a| (N, drones) of every drone at both ends of every toppra stage, on the stage's own path acceleration."""
    path = timewarp.StackedPath(ctrl, durations)
    s = prof.s
    u = np.diff(prof.sd**2) / (2 * np.diff(s))
    out = []
    for at, x in ((s[:-1], prof.sd[:-1] ** 2), (s[1:], prof.sd[1:] ** 2)):
        d1 = path(at, 1).reshape(len(at), -1, 3)
        d2 = path(at, 2).reshape(len(at), -1, 3)
        out.append(np.linalg.norm(d1 * u[:, None, None] + d2 * x[:, None, None], axis=2))
    return np.maximum(*out)


def test_toppra_bounds_the_acceleration_norm_not_each_axis() -> None:
    # a diagonal line: per axis each of x and y may take amax (|a| = √2 amax); the norm allows amax in all
    ctrl = _line([0, 0, 1], [1, 1, 1])[None, None]
    lim = Limits(vmax=5.0, amax=1.0)
    bang = 2 * np.sqrt(np.sqrt(2.0) / lim.amax)  # rest to rest at amax along √2 m
    total = float(timewarp.optimal_durations(ctrl, np.array([1.0]), lim).sum())
    assert bang * 0.985 <= total <= bang * 1.01
    assert float(timewarp.toppra_durations(ctrl, np.array([1.0]), lim).sum()) < 0.9 * bang  # the relaxation


def test_toppra_holds_the_limit_at_both_ends_of_every_stage() -> None:
    # a path that leaves rest (the seed's profile): checked only at gridpoints, toppra jumps to speed at once
    ctrl = _line([0, 0, 1], [1, 0, 1], SEED)[None, None]
    lim = Limits(vmax=5.0, amax=1.0)
    prof = timewarp.toppra_profile(ctrl, np.array([1.0]), lim)
    assert prof is not None
    assert _accelerations(ctrl, np.array([1.0]), prof).max() <= lim.amax * (1 + 1e-5)
    assert prof.t[-1] >= 2 * np.sqrt(1.0 / lim.amax) * 0.985  # no faster than bang-bang along the segment


def test_toppra_adds_every_drone_that_binds() -> None:
    # five straight drones rank first (|X'| + |X''| = 1 per unit s); a sixth on a tight arc (0.3 + 0.6) binds
    # at their cruise speed: centripetal 0.6·ṡ² > amax at ṡ = 1
    w, r, m = 2.0, 0.15, 6
    u = np.linspace(0, 1, 60)
    arc = []
    for k in range(m):
        pts = np.stack([r * np.cos(w * (k + u)), r * np.sin(w * (k + u)), np.ones_like(u)], axis=1)
        arc.append(np.linalg.lstsq(bezier.derivative_weights(u, 0), pts, rcond=None)[0].T)
    lines = [[_line([k, y, 1], [k + 1, y, 1]) for k in range(m)] for y in range(5)]
    ctrl = np.array([*lines, arc])  # (6, m, 3, 8)
    lim = Limits(vmax=1.0, amax=0.5)
    assert timewarp.FIRST_DRONES < 6  # the arc's drone is not among the first rows
    prof = timewarp.toppra_profile(ctrl, np.ones(m), lim)
    assert prof is not None
    acc = _accelerations(ctrl, np.ones(m), prof)
    assert acc.max() <= lim.amax / np.cos(np.pi / timewarp.SIDES) * (1 + 1e-6)  # the rows' polygon around |a|
    assert np.argmax(acc.max(axis=0)) == 5  # the arc binds


def test_finer_grid_and_layout() -> None:
    sch = crossing()
    grid = step_grid(sch)
    fine = fastest.subdivide(grid, 3)
    assert fine.n_steps == 3 * grid.n_steps and np.allclose(fine.times[::3], grid.times)
    assert np.allclose(fine.p0[:, ::3], grid.p0) and np.allclose(fine.p1[:, 2::3], grid.p1)
    mid = (fine.times[:-1] + fine.times[1:]) / 2
    assert np.allclose((fine.p0 + fine.p1) / 2, sch.positions(mid), atol=1e-9)  # scheduled positions, linear
    keep = np.array([MAX_POLY4D_PIECES - 6, MAX_POLY4D_PIECES - 6])
    lay = fastest.fine_layout(fine, keep)
    first = np.argmax(fine.active, axis=1) > 0
    assert np.all(lay.n_pieces + first <= MAX_POLY4D_PIECES - keep)
    assert np.all(lay.n_pieces > coarsest(fine).n_pieces)  # pieces were added
    assert not np.any(lay.cuts & ~fine.active)


def test_flown_optimum_splits_the_drones_pieces_at_each_others_boundaries() -> None:
    lim = Limits(vmax=5.0, amax=1.0)
    line = np.zeros((2, 4, 8))
    line[0, :3] = _line([0, 0, 1], [0.5, 0.5, 1])
    line[1, :3] = _line([0.5, 0.5, 1], [1, 1, 1])
    hold = np.zeros((1, 4, 8))
    hold[0, :3] = np.array([3.0, 3.0, 1.0])[:, None]
    trajs = [Trajectory.from_bezier(line, np.array([0.5, 0.5])), Trajectory.from_bezier(hold, np.array([0.4]))]
    bang = 2 * np.sqrt(np.sqrt(2.0) / lim.amax)
    assert fastest.flown_optimum(trajs, lim) == pytest.approx(bang, rel=0.015)


def test_fastest_flies_near_the_optimum_along_its_own_paths() -> None:
    sch = crossing()
    default = compile_schedule(sch)
    fast = compile_schedule(sch, fastest=True)
    assert fast.verification.ok and fast.duration <= default.duration
    assert fast.optimal_duration is not None
    assert fast.optimal_duration <= fast.duration <= 1.10 * fast.optimal_duration


def test_on_large_qps_the_finer_grid_goes_first_and_the_retiming_only_while_far(monkeypatch) -> None:
    """Above Knobs.fine_first_vars the finer grid runs first, and the retimed pipeline (its toppra rounds and
    solves) only when the finer grid's flight is still more than fine_ratio × its optimum; the flight is the one
    the other order finds when the finer grid wins (here forced on the crossing: its QP is small)."""
    sch = crossing()
    stages: list[str] = []
    both = compile_schedule(sch, fastest=True, progress=lambda s, f: stages.append(s))
    assert "fine" in stages and "retime2" in stages  # the small-QP order: the retimed pipeline, then the finer grid
    monkeypatch.setattr(knobs, "KNOBS", replace(knobs.KNOBS, fine_first_vars=0))
    del stages[:]
    first = compile_schedule(sch, fastest=True, progress=lambda s, f: stages.append(s))
    assert stages.index("fine") < stages.index("verify") and "retime2" not in stages
    assert first.verification.ok and first.duration <= both.duration + 1e-9
    assert first.optimal_duration is not None and first.duration <= knobs.KNOBS.fine_ratio * first.optimal_duration
    monkeypatch.setattr(knobs, "KNOBS", replace(knobs.KNOBS, fine_first_vars=0, fine_ratio=0.5))  # always far
    del stages[:]
    again = compile_schedule(sch, fastest=True, progress=lambda s, f: stages.append(s))
    assert stages.index("fine") < stages.index("retime2") and again.duration <= first.duration + 1e-9
