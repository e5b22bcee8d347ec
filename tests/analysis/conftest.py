"""Shared fixtures of the analysis tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from compiler import compile_schedule
from formats.boox import read_schedule
from formats.scene import load_scene

MAPS = Path(__file__).resolve().parents[2] / "maps"


@pytest.fixture(scope="module")
def bundle_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The thesis' 4.1b schedule (two drones, spheres of 0.2 m: bodies touch at 0.4 m; obstacle sphere 0.15 m in
    the 1.8 m aviary) as a linear bundle."""
    problem = load_scene(MAPS / "aviary_4_1b.yaml")
    root = tmp_path_factory.mktemp("bundle")
    compile_schedule(read_schedule(MAPS / "thesis_4_1b.schedule", problem), mode="linear").write(root / "bundle")
    return root / "bundle"
