"""Bundles for the uploader's flights, planned and compiled by the real planner and compiler once per session
(for every xdist worker, `_once`).

- thesis4: the thesis' aviary (Fig. 4.1b, obstacle over vertices 3 and 4), four drones at the first four vertices
  of its path 0-1-2-5-8-7-6, each moving two vertices on (the map is a path, so order must be kept).
- thesis8: the full 3 x 3 grid of Fig. 4.1a, eight drones on its ring, each moving one vertex on; its trajectories
  re-encoded by the compiler in the firmware's compressed format, so one flight exercises that path too.
  Both keep motion capture's error budget (`core.errorbudget`), so `mapfly go` flies them without an override.
- aviary8: the 3D mission maps/aviary_3d_8.yaml (eight drones) with its stored smtcbsr schedule (tests/uploader/data).
- aviary4: maps/aviary_3d.yaml with its first four drones.
- aviary_margin (its own fixture, a Bundle): maps/aviary_3d_margin.yaml, where drones pass one above the other
  (the scene of issue 21: an abort straight down is unsafe there), with its verified abort contingency.
  These three keep the scenes' margins (0, 0, 3 cm), below the budget: their flights pass --below-budget.
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from compiler import compile_schedule
from core.errorbudget import default_margin
from core.model import Limits, Problem
from core.trajectory import Trajectory
from formats.boox import read_schedule
from formats.bundle import Bundle, read_bundle, seal
from formats.scene import load_scene
from mapf.planning import plan

ROOT = Path(__file__).resolve().parents[2]
MAPS = ROOT / "maps"
DATA = Path(__file__).resolve().parent / "data"


def _compile(problem: Problem, folder: Path) -> Path:
    result = plan(problem)
    assert result.schedule is not None, result.status
    return compile_schedule(result.schedule, mode="linear").write(folder).path


def _compressed(bundle: Path) -> Path:
    """Rewrite a poly4d bundle's .bin files in the compressed format (same trajectories, whole-ms durations)."""
    path = bundle / "manifest.json"
    manifest = json.loads(path.read_text())
    for d in manifest["drones"]:
        data = Trajectory.from_poly4d_bytes((bundle / d["bin"]).read_bytes(), d["pieces"]).compressed_bytes()
        (bundle / d["bin"]).write_bytes(data)
        d["format"], d["bytes"], d["sha256"] = "compressed", len(data), hashlib.sha256(data).hexdigest()
    path.write_text(json.dumps(seal(manifest), indent=1))
    return bundle


def _shifted(problem: Problem, ring: list[int], n: int, step: int) -> Problem:
    """n drones at ring[0..n-1], each going `step` vertices further along `ring` (wrapping), keeping the margin
    motion capture's error budget asks at the scene's limits (what `mapfly go` requires)."""
    a0 = problem.agents[0]
    agents = tuple(dataclasses.replace(a0, name=str(i + 1), start=ring[i], goal=ring[(i + step) % len(ring)], uri=None)
                   for i in range(n))
    lim = problem.limits or Limits()
    return Problem(problem.roadmap, agents, problem.scene, problem.limits, default_margin("mocap", lim.vmax, lim.amax))


def _once(tmp_path_factory: pytest.TempPathFactory, name: str, build: Callable[[Path], object]) -> Path:
    """The folder `build` fills, built once per test session for every process: the first xdist worker to ask builds
    it under the session's shared temporary folder while holding a lock; the others wait on the lock and reuse it
    (the real-time worker then seldom compiles, see tests/conftest.py)."""
    base = tmp_path_factory.getbasetemp()
    base = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    folder = base / f"shared-{name}"
    with open(base / f"shared-{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (folder / ".built").exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
            build(folder)
            (folder / ".built").touch()
    return folder


def _bundles(out: Path) -> None:
    thesis_b = load_scene(MAPS / "aviary_4_1b.yaml")
    thesis_a = load_scene(MAPS / "aviary_4_1a.yaml")
    aviary = load_scene(MAPS / "aviary_3d.yaml")
    aviary8 = load_scene(MAPS / "aviary_3d_8.yaml")
    _compile(_shifted(thesis_b, [0, 1, 2, 5, 8, 7, 6], 4, 2), out / "thesis4")
    _compressed(_compile(_shifted(thesis_a, [0, 1, 2, 5, 8, 7, 6, 3], 8, 1), out / "thesis8"))
    _compile(Problem(aviary.roadmap, aviary.agents[:4], aviary.scene, aviary.limits), out / "aviary4")
    compile_schedule(read_schedule(DATA / "aviary_3d_8.schedule", aviary8), mode="linear").write(out / "aviary8")


@pytest.fixture(scope="session")
def bundles(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = _once(tmp_path_factory, "bundles", _bundles)
    return {name: out / name for name in ("thesis4", "thesis8", "aviary4", "aviary8")}


def _aviary_margin(out: Path) -> None:
    result = plan(load_scene(MAPS / "aviary_3d_margin.yaml"), algorithm="prioritized")
    assert result.schedule is not None
    compile_schedule(result.schedule).write(out / "bundle")


@pytest.fixture(scope="session")
def aviary_margin(tmp_path_factory: pytest.TempPathFactory) -> Bundle:
    return read_bundle(_once(tmp_path_factory, "aviary_margin", _aviary_margin) / "bundle")
