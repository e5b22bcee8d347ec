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


def _row(method: str, mean: float | None, **kw: object) -> dict[str, object]:
    base = {"scenario": "s", "method": method, "noise": 0.03, "drones": 2, "mean_error": mean, "mse": 0.001,
            "max_error": 0.1, "path_deviation": 0.02, "max_path_deviation": 0.05, "arrival_error": 0.01,
            "min_separation": 2.0, "min_clearance": 0.1, "duration": 8.0, "planned_duration": 8.2,
            "peak_acceleration": 1.0, "safe": True}
    return {**base, **kw}


def test_headline_ratios_and_failures(bench) -> None:
    rows = [_row("goto", 0.05), _row("linear", 0.02), _row("smooth", 0.004)]
    md = bench.markdown(rows, (0.03,), 1.0)
    assert "| s | 2 | 0.050 | 0.020 | 0.004 | 0.20 | 0.08 | 2.00 / 2.00 / 2.00 | 0.100 | yes |" in md
    failed = bench.Failed("s", "smooth", 0.03, "compile smooth: infeasible").row()
    md = bench.markdown([*rows[:2], failed], (0.03,), 1.0)
    assert "| s | 2 | 0.050 | 0.020 | — | — | — | 2.00 / 2.00 / — | — | failed |" in md
    assert "failed: compile smooth: infeasible" in md


def test_projection_drops_the_flat_axis(bench) -> None:
    def flown(path: np.ndarray):
        intent = ScheduleIntent(np.array([[0, 1, *path[0], *path[1]]]), TimeWarp.identity(1.0))
        m = Mission("a", intent, path, path[-1], np.ones(3), 0.1)
        return bench.Flown("s", "goto", 0.0, None, 0.0, (), (m,), np.zeros(1))

    vertical = np.array([[0.0, 0.5, 0.2], [1.0, 0.5, 1.5]])
    horizontal = np.array([[0.0, 0.0, 1.0], [1.0, 2.0, 1.0]])
    assert bench._projection(flown(vertical)) == (0, 2)
    assert bench._projection(flown(horizontal)) == (0, 1)
