"""Fixtures of the CLI convention tests: the thesis schedule compiled into a bundle, and a run folder that flew it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from _cli_helpers import SCHEDULE, THESIS

from mapfly import exitcodes
from mapfly.cli import main


@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The thesis schedule compiled (linear, fast) into a bundle folder."""
    out = tmp_path_factory.mktemp("bundle") / "b"
    assert main(["compile", *THESIS, SCHEDULE, "-o", str(out), "--mode", "linear"]) == exitcodes.OK
    return out


@pytest.fixture()
def run_dir(tmp_path: Path, bundle: Path) -> Path:
    """A run folder of two drones that flew the bundle exactly (logs sampled from their trajectories)."""
    from formats.bundle import read_bundle

    root = tmp_path / "run"
    shutil.copytree(bundle, root / "bundle")
    b = read_bundle(root / "bundle")
    t = np.arange(0.0, b.duration, 0.05)
    drones = []
    for d in b.drones:
        rows = np.column_stack([t, d.trajectory.eval(t, 0)[:, :3], d.trajectory.eval(t, 1)[:, :3]])
        (root / f"{d.name}.csv").write_text("t,x,y,z,vx,vy,vz\n" + "\n".join(",".join(map(str, r)) for r in rows))
        drones.append({"name": d.name, "uri": None, "outcome": "ok", "log": f"{d.name}.csv", "reason": None})
    (root / "run.json").write_text(json.dumps({"bundle_sha256": b.sha256, "mode": "linear", "drones": drones}))
    return root
