"""One import serves a lab script: options, results, verdicts and errors come from `mapfly`; API errors name the
API's arguments; an unsolvable plan says why in `PlanResult.reason`."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

import mapfly

MAPS = Path(__file__).resolve().parents[2] / "maps"


def test_every_name_is_the_stages_own_and_typed() -> None:
    source = Path(mapfly.__file__).read_text()
    checked = {a.name for node in ast.walk(ast.parse(source)) if isinstance(node, ast.ImportFrom) for a in node.names}
    assert set(mapfly.__all__) == set(mapfly._HOMES) <= checked  # every name also seen by a type checker
    for name, home in mapfly._HOMES.items():
        assert getattr(mapfly, name) is getattr(importlib.import_module(home), name)
    for name in ("CompileOptions", "FlightOptions", "PlanResult", "CompileResult", "RunResult", "RunMetrics",
                 "judge_run", "MapflyError", "InputError", "InfeasibleError", "PlanningError", "FlightError"):
        assert name in mapfly.__all__
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        mapfly.nope  # noqa: B018


def test_import_mapfly_stays_light() -> None:
    code = ("import sys, mapfly; print(sorted(m for m in ('compiler', 'uploader', 'analysis', 'numpy') "
            "if m in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True).stdout.strip() == "[]"


def test_unsolvable_plan_says_why(tmp_path: Path) -> None:
    scene = tmp_path / "s.yaml"
    scene.write_text("arena: {size: [3, 3, 2]}\nroadmap:\n  lattice: {spacing: 0.3}\nagents:\n"
                     "  - {name: a, start: {near: [0.3, 0.3, 0.5]}, goal: [2.4, 2.4, 0.55]}\n"
                     "  - {name: b, start: {near: [0.9, 0.3, 0.5]}, goal: [2.4, 2.4, 1.15]}\n")
    planned = mapfly.plan(mapfly.load(scene=scene))
    assert planned.status == mapfly.PlanStatus.UNSOLVABLE
    assert planned.reason is not None and "0.600 m apart" in planned.reason
    solved = mapfly.plan(mapfly.load(scene=MAPS / "aviary_4_1b.yaml"))
    assert solved.solved and solved.reason is None


def test_api_errors_name_api_arguments(tmp_path: Path) -> None:
    planned = mapfly.plan(mapfly.load(scene=MAPS / "aviary_4_1b.yaml"))
    assert planned.schedule is not None
    bundle = mapfly.compile(planned.schedule, mapfly.CompileOptions(mode="linear")).write(tmp_path / "bundle")
    full = tmp_path / "run"
    full.mkdir()
    (full / "notes.txt").write_text("a run of yesterday\n")
    with pytest.raises(mapfly.InputError) as err:
        mapfly.simulate(bundle, run_dir=full)
    assert "choose another run_dir=" in str(err.value) and "--" not in str(err.value)
    assert err.value.file == str(full)
    with pytest.raises(mapfly.InputError, match=r"only=: no drone 'nine'"):
        mapfly.fly(bundle, sim=True, only=["nine"], run_dir=tmp_path / "r2")
