"""Flying a subset of a bundle (`go --only`): the others stay on their pads, and a subset whose flight would come
near a grounded drone is refused before anything connects."""

from __future__ import annotations

import json

import numpy as np
import pytest

from formats.bundle import read_bundle
from mapfly import exitcodes
from mapfly.cli import main
from uploader import FlightOptions, fly
from uploader.simlink import simulate

pytestmark = pytest.mark.realtime

QUICK = FlightOptions(takeoff_speed=0.8, land_speed=0.8, settle=0.3, log_rate=50)


def test_a_clear_subset_flies_and_the_others_stay_on_their_pads(bundles, tmp_path) -> None:
    bundle = read_bundle(bundles["thesis4"])
    with simulate(bundle, noise=0.0) as sim:
        before = sim.swarm.snapshot().pos
        result = fly(bundles["thesis4"], sim.uris, QUICK, run_dir=tmp_path / "run", only=["3", "4"])
        truth = sim.swarm.truth()
    assert result.ok, result.reason
    assert [d.name for d in result.drones] == ["3", "4"]
    assert np.abs(truth.pos[:2] - before[:2, None]).max() < 1e-6  # drones 1 and 2 never moved
    assert truth.pos[2:, :, 2].max() > 0.5  # 3 and 4 flew
    for i in (2, 3):
        np.testing.assert_allclose(truth.pos[i, -1, :2], bundle.drones[i].goal[:2], atol=0.05)
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert [d["name"] for d in meta["drones"]] == ["3", "4"]


def test_a_subset_that_comes_near_a_grounded_drone_is_refused_before_connecting(bundles, tmp_path, capsys) -> None:
    """Drones 1 and 2 move on along the path to where 3 and 4 start: drone 1 would land on drone 3's pad."""
    dead = ["udp://127.0.0.1:9", "udp://127.0.0.1:10", "udp://127.0.0.1:11", "udp://127.0.0.1:12"]
    code = main(["go", str(bundles["thesis4"]), "--uris", *dead, "--only", "1", "2", "--run-dir", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip()
    assert code == exitcodes.PREFLIGHT_FAILED and len(err.splitlines()) == 1, err
    assert "--only: drone 1 comes within separation 0.00 (1 = touching) of drone 3 sitting on its pad" in err
    assert "during landing; fly drone 3 too" in err
    assert not (tmp_path / "r").exists()
    code = main(["go", str(bundles["thesis4"]), "--uris", *dead, "--only", "9"])
    assert code == exitcodes.BAD_INPUT and "--only: no drone '9' in the bundle (it has 1, 2, 3, 4)" in \
        capsys.readouterr().err
