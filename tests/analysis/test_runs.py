"""Run folders built from a real compiled bundle and logs of known flights: eval, plot, animate, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from analysis.runs import evaluate_run, load_run
from analysis.show import animate, plot_bundle, plot_run
from compiler.pipeline import compile_schedule
from core.errors import InputError
from formats.boox import read_schedule
from formats.bundle import read_bundle
from formats.scene import load_scene
from mapf.validate import validate
from mapfly.cli import main

MAPS = Path(__file__).resolve().parents[2] / "maps"
OFFSET = np.array([0.0, 0.0, 0.04])  # every drone flies 4 cm above its trajectory


@pytest.fixture(scope="module")
def thesis():
    """The thesis' 4.1b schedule (two drones, 0.2 m/s) on its scene."""
    problem = load_scene(MAPS / "aviary_4_1b.yaml")
    return read_schedule(MAPS / "thesis_4_1b.schedule", problem)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory, thesis) -> Path:
    """A run folder: the linear bundle, and per drone a 50 Hz log of its trajectory shifted by OFFSET."""
    root = tmp_path_factory.mktemp("run")
    compile_schedule(thesis, mode="linear").write(root / "bundle")
    bundle = read_bundle(root / "bundle")
    t = np.arange(-1.0, bundle.duration + 1.0, 0.02)
    drones = []
    for d in bundle.drones:
        pos = d.trajectory.eval(t, 0)[:, :3] + OFFSET
        vel = d.trajectory.eval(t, 1)[:, :3]
        rows = "\n".join(",".join(f"{x:.6f}" for x in r) for r in np.column_stack([t, pos, vel]))
        (root / f"{d.name}.csv").write_text("t,x,y,z,vx,vy,vz\n" + rows + "\n")
        drones.append({"name": d.name, "uri": None, "outcome": "ok", "log": f"{d.name}.csv", "reason": None})
    meta = {"bundle_sha256": bundle.sha256, "mode": "linear", "drones": drones, "started_at": 0.0,
            "start_skew_ms": 0.0, "outcome": "ok", "reason": None}
    (root / "run.json").write_text(json.dumps(meta))
    return root


def test_known_offset_is_the_tracking_error(run_dir: Path, thesis) -> None:
    m = evaluate_run(run_dir)
    assert [d.name for d in m.drones] == ["1", "2"]
    for d in m.drones:
        assert d.tracking.avg == pytest.approx(0.04, abs=1e-5)
        assert d.tracking.max == pytest.approx(0.04, abs=1e-5)
        assert d.tracking.mse == pytest.approx(0.0016, abs=1e-6)
        assert d.path_deviation.avg == pytest.approx(0.04, abs=1e-5)
        assert d.arrival_error == pytest.approx(0.04, abs=1e-5)
    # The same shift for both drones leaves their separation as scheduled: the exact check agrees at 100 Hz.
    assert m.min_separation == pytest.approx(validate(thesis).min_separation, abs=0.01)


def test_schedule_and_trajectory_references_agree_for_a_linear_bundle(run_dir: Path) -> None:
    a, b = evaluate_run(run_dir, "schedule"), evaluate_run(run_dir, "trajectory")
    assert a.tracking.avg == pytest.approx(b.tracking.avg, abs=1e-4)


def test_eval_cli_json(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", str(run_dir), str(run_dir), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    run = out["runs"][0]
    assert {"avg", "mse", "max"} <= set(run["drones"][0])
    assert run["drones"][0]["avg"] == pytest.approx(0.04, abs=1e-5)
    assert run["min_separation"] > 1 and "min_clearance" in run
    assert out["best_and_worst"]["worst_avg"]["avg"] == pytest.approx(0.04, abs=1e-5)


def test_eval_cli_bad_folder_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "run.json" in err[0]


def test_plots_of_run_and_bundle(run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plot", str(run_dir), "-o", str(tmp_path / "run.png"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["png"] == str(tmp_path / "run.png")
    plot_bundle(run_dir / "bundle", tmp_path / "bundle.png")
    plot_run(run_dir, tmp_path / "sched.png", "schedule")
    for name in ("run.png", "bundle.png", "sched.png"):
        with Image.open(tmp_path / name) as im:
            assert im.size == (1600, 850)


def test_animate_run(run_dir: Path, tmp_path: Path) -> None:
    with Image.open(animate(run_dir, tmp_path / "swarm.gif", max_frames=4)) as im:
        assert im.n_frames == 4


def test_unlogged_drone_is_skipped_a_missing_named_log_and_all_missing_are_errors(run_dir: Path,
                                                                                   tmp_path: Path) -> None:
    import shutil

    part = tmp_path / "partial"
    shutil.copytree(run_dir, part)
    (part / "2.csv").unlink()
    with pytest.raises(InputError, match="cannot read flight log") as exc:
        load_run(part)
    assert exc.value.file == str(part / "2.csv")
    meta = json.loads((part / "run.json").read_text())
    for d in meta["drones"]:
        d["log"] = None  # as a dry run writes it: no log named
    (part / "run.json").write_text(json.dumps(meta))
    assert [d.name for d in load_run(part).evaluate().drones] == ["1"]
    (part / "1.csv").unlink()
    with pytest.raises(InputError, match="no drone of the bundle has a flight log"):
        load_run(part).evaluate()


def test_package_exports_the_demo_api(run_dir: Path) -> None:
    import analysis

    assert analysis.evaluate_run(run_dir).tracking.avg == pytest.approx(0.04, abs=1e-5)
    assert callable(analysis.plot_run) and callable(analysis.plot_bundle) and callable(analysis.animate)
    with pytest.raises(AttributeError):
        _ = analysis.no_such_name


def test_plot_cli_default_output_sits_beside_the_folder(tmp_path: Path, run_dir: Path) -> None:
    import shutil

    folder = tmp_path / "run.2026-12-13T22.00"
    shutil.copytree(run_dir / "bundle", folder)
    assert main(["plot", str(folder)]) == 0
    assert (tmp_path / "run.2026-12-13T22.00.png").is_file()


def test_plot_cli_rejects_a_non_folder_and_bad_suffix(tmp_path: Path, run_dir: Path) -> None:
    assert main(["plot", str(tmp_path)]) == 2
    assert main(["plot", str(run_dir), "-o", str(tmp_path / "x.jpg")]) == 2
    assert main(["plot", str(run_dir), "--animate", str(tmp_path / "x.mp4")]) == 2


def test_a_run_cut_short_is_judged_up_to_the_abort(run_dir: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut"
    cut.mkdir()
    for f in run_dir.iterdir():
        (cut / f.name).symlink_to(f)
    meta = json.loads((run_dir / "run.json").read_text())
    (cut / "run.json").unlink()
    (cut / "run.json").write_text(json.dumps({**meta, "outcome": "failed", "aborted_at": 4.0}))
    assert load_run(cut).flown_duration == 4.0
    assert evaluate_run(cut).duration == pytest.approx(4.0)
    assert evaluate_run(run_dir).duration == pytest.approx(load_run(run_dir).bundle.duration)
    (cut / "run.json").write_text(json.dumps({**meta, "aborted_at": -1.0}))
    with pytest.raises(InputError, match="cut before its start"):
        evaluate_run(cut)
