"""Linear baseline and bundle I/O: what the seed flew, written atomically and read back exactly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from compiler import compile_schedule
from core.errors import InputError
from core.model import Limits
from formats.bundle import read_bundle
from formats.crazyswarm_csv import read_trajectory


def test_linear_follows_the_schedule(crossing_schedule) -> None:
    r = compile_schedule(crossing_schedule, mode="linear")
    assert r.mode == "linear" and r.duration == pytest.approx(3.5)
    t = np.linspace(0, 3.5, 71)
    want = crossing_schedule.positions(t)
    for i, d in enumerate(r.drones):
        assert np.allclose(d.trajectory.eval(t)[:, :3], want[i], atol=1e-5)
    assert r.drones[1].n_pieces == 3  # wait, move, move
    assert r.verification.min_separation == pytest.approx(4.1667, abs=1e-3)
    assert r.verification.max_speed == pytest.approx(1.0, rel=1e-5)
    # unsmoothed: velocity steps of 1 m/s over one 10 ms planner tick
    assert r.verification.max_accel == pytest.approx(100.0, rel=1e-3)


def test_linear_stretches_to_the_speed_limit(crossing_schedule) -> None:
    r = compile_schedule(crossing_schedule, mode="linear", limits=Limits(vmax=0.5, amax=2.0))
    assert r.duration == pytest.approx(7.0)
    assert r.verification.max_speed <= 0.5 + 1e-6
    assert r.time_warp[-1].tolist() == pytest.approx([3.5, 7.0])


def test_bundle_round_trip(crossing_schedule, tmp_path) -> None:
    r = compile_schedule(crossing_schedule, mode="linear")
    path = r.write(tmp_path / "b").path
    b = read_bundle(path)
    assert [d.name for d in b.drones] == ["1", "2"]
    assert b.duration == pytest.approx(r.duration)
    assert b.manifest.mode == "linear" and b.manifest.tube is None
    assert b.raw["drones"][0]["csv"] == "1.csv" and b.manifest.file_names()[0] == ("1.csv", "1.bin")
    for d, rd in zip(b.drones, r.drones, strict=True):
        assert d.data == rd.data and d.format == "poly4d"
        assert np.array_equal(d.trajectory.coeffs, rd.trajectory.coeffs)
        assert np.allclose(read_trajectory(path / f"{d.name}.csv").coeffs, d.trajectory.coeffs)
        assert d.schedule.shape[1] == 8
    assert b.scene is not None and b.scene.arena.hi.tolist() == [2.5, 2.5, 2.0]
    # rewriting replaces atomically and leaves no temporary folders
    r.write(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]
    assert read_bundle(path).sha256 == b.sha256


def test_bad_bundles_name_the_file(crossing_schedule, tmp_path) -> None:
    path = compile_schedule(crossing_schedule, mode="linear").write(tmp_path / "b").path
    (path / "2.bin").write_bytes((path / "2.bin").read_bytes()[:-4])
    with pytest.raises(InputError, match=r"2\.bin"):
        read_bundle(path)
    man = json.loads((path / "manifest.json").read_text())
    del man["time_warp"]
    (path / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(InputError, match=r"manifest\.json: missing time_warp"):
        read_bundle(path)
    (path / "manifest.json").write_text("{")
    with pytest.raises(InputError, match=r"manifest\.json"):
        read_bundle(path)
    with pytest.raises(InputError, match=r"expected a bundle folder .* not there"):
        read_bundle(tmp_path / "nothing")
    (path / "manifest.json").unlink()
    with pytest.raises(InputError, match=r"manifest\.json: cannot read"):
        read_bundle(path)
