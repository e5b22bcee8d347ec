"""The tracking benchmark's reporting on known rows (the flights themselves run in benchmarks/tracking.py)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.evaluate import Mission
from analysis.reference import ScheduleIntent, TimeWarp

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "tracking.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("tracking_benchmark", _PATH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _row(method: str, mean: float | None, timing: str = "equal", **kw: object) -> dict[str, object]:
    base = {"scenario": "s", "method": method, "timing": timing, "localisation": "mocap", "drones": 2,
            "mean_error": mean, "mse": 0.001, "max_error": 0.1, "setpoint_error": 0.01, "setpoint_deviation": 0.0,
            "path_deviation": 0.02, "max_path_deviation": 0.05, "arrival_error": 0.01, "min_separation": 2.0,
            "min_clearance": 0.1, "duration": 8.0, "planned_duration": 8.2, "peak_acceleration": 1.0, "safe": True}
    return {**base, **kw}


def test_headline_ratios_native_table_and_failures(bench) -> None:
    rows = [_row("goto", 0.05, setpoint_deviation=0.04), _row("linear", 0.02), _row("smooth", 0.004),
            _row("goto", 0.06, "native", planned_duration=4.0), _row("linear", 0.04, "native", planned_duration=4.0)]
    md = bench.markdown(rows, ("mocap",), {"mocap": {"avg": 0.0031, "error": 0.0058}}, 1.0)
    assert ("| s | 2 | 8.2 | 0.050 | 0.020 | 0.004 | 0.20 | 0.08 | 0.010 / 0.010 / 0.010 | 0.040 / 0.000 / 0.000 "
            "| 2.00 / 2.00 / 2.00 | 0.100 | yes |") in md
    assert "| s | 4.0 | 0.060 | 4.0 | 0.040 | 8.2 | 0.004 | 0.10 | 0.07 |" in md
    assert "mocap AVG 0.31 cm, error 0.58 cm" in md
    failed = bench.Failed("s", "smooth", "equal", "mocap", "compile smooth: infeasible").row()
    md = bench.markdown([*rows[:2], failed, *rows[3:]], ("mocap",), {}, 1.0)
    assert ("| s | 2 | — | 0.050 | 0.020 | — | — | — | 0.010 / 0.010 / — | 0.040 / 0.000 / — | 2.00 / 2.00 / — "
            "| — | failed |") in md
    assert "failed: compile smooth: infeasible" in md


def test_linear_steps_fly_the_schedule_through_a_warp(bench) -> None:
    """At equal timing the linear baseline's set-point is exactly the schedule through the smooth bundle's warp
    (what the smooth flight's safety was verified against), however uneven the warp."""
    from sim.commands import Takeoff
    from sim.fastforward import fly

    rows = np.array([[0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0], [1.0, 2.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0],
                     [2.0, 3.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.5]])
    warp = TimeWarp(np.array([[0.0, 0.0], [0.5, 1.5], [3.0, 4.0]]))
    commands = [Takeoff(0.0, 1.0, 0.5), *bench._linear_steps(rows, warp, 1.0)]
    flown = fly([commands], [[0.0, 0.0, 0.0]], noise=0.0, duration=6.0)
    t = flown.t - 1.0
    inside = (t >= 0) & (t <= 4.0)
    intended = ScheduleIntent(rows, warp).position(t[inside])
    assert np.abs(flown.sp_pos[0, inside] - intended).max() < 1e-6
    steps = bench._goto_steps(rows, warp, 1.0)
    assert [round(c.t, 6) for c in steps] == [1.0, 3.0, 4.0]  # t0 + the warped step starts 0, 2, 3


def test_projection_drops_the_flat_axis(bench) -> None:
    def flown(path: np.ndarray):
        intent = ScheduleIntent(np.array([[0, 1, *path[0], *path[1]]]), TimeWarp.identity(1.0))
        m = Mission("a", intent, path, path[-1], np.ones(3), 0.1)
        return bench.Flown("s", "goto", "equal", "mocap", None, 0.0, 0.0, 0.0, (), (m,), np.zeros(1))

    vertical = np.array([[0.0, 0.5, 0.2], [1.0, 0.5, 1.5]])
    horizontal = np.array([[0.0, 0.0, 1.0], [1.0, 2.0, 1.0]])
    assert bench._projection(flown(vertical)) == (0, 2)
    assert bench._projection(flown(horizontal)) == (0, 1)
