"""The safety verdict: truth decides when the simulator logged it; the estimate counts beyond its uncertainty."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from analysis.verdict import judge_run
from formats.bundle import read_bundle
from mapfly.cli import main

MAPS = Path(__file__).resolve().parents[2] / "maps"


def _write(path: Path, t: np.ndarray, pos: np.ndarray) -> None:
    rows = "\n".join(",".join(f"{x:.6f}" for x in r) for r in np.column_stack([t, pos, np.zeros_like(pos)]))
    path.write_text("t,x,y,z,vx,vy,vz\n" + rows + "\n")


def _run(root: Path, bundle_dir: Path, estimate_gap: float | None, truth_gap: float | None) -> Path:
    """A run folder in which both drones fly their trajectories, except that drone 2's logged estimate (and, if
    given, its truth) comes beside drone 1 (along y) from t = 2 s to 3 s, closest (`gap` m) at t = 2.5 s."""
    import shutil

    root.mkdir()
    shutil.copytree(bundle_dir, root / "bundle")
    bundle = read_bundle(root / "bundle")
    t = np.arange(-1.0, bundle.duration + 1.0, 0.02)
    one, two = (d.trajectory.eval(t, 0)[:, :3] for d in bundle.drones)
    near = (t >= 2.0) & (t <= 3.0)

    def beside(gap: float) -> np.ndarray:
        p = two.copy()
        p[near] = one[near] + np.array([0.0, 1.0, 0.0]) * (gap + 0.1 * np.abs(t[near] - 2.5))[:, None]
        return p

    logs = {"estimate": (one, two if estimate_gap is None else beside(estimate_gap))}
    if truth_gap is not None or estimate_gap is not None:
        logs["truth"] = (one, two if truth_gap is None else beside(truth_gap))
    for source, (p1, p2) in logs.items():
        folder = root if source == "estimate" else root / "truth"
        folder.mkdir(exist_ok=True)
        _write(folder / "1.csv", t, p1)
        _write(folder / "2.csv", t, p2)
    drones = [{"name": n, "uri": None, "outcome": "ok", "log": f"{n}.csv", "reason": None} for n in ("1", "2")]
    (root / "run.json").write_text(json.dumps({"drones": drones, "started_at": 0.0, "outcome": "ok"}))
    return root


def test_estimate_crossing_alone_is_not_unsafe_when_the_truth_kept_apart(tmp_path: Path, bundle_dir: Path,
                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    run = _run(tmp_path / "run", bundle_dir, estimate_gap=0.1, truth_gap=None)
    judged = judge_run(run)
    assert judged.verdict.safe and judged.verdict.judged == "truth"
    assert judged.estimate.min_separation == pytest.approx(0.25, abs=0.01)  # 0.1 m of the 0.4 m contact
    assert judged.truth is not None and judged.truth.min_separation > 1
    assert main(["eval", str(run)]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "SAFE (judged on the simulator's true positions)" in out
    assert "estimate: 1 and 2 at t = 2.50 s (trajectory), 0.100 m apart (bodies touch at 0.400 m" in out
    assert "not counted: the truth did not cross" in out


def test_truth_crossing_is_unsafe_and_named(tmp_path: Path, bundle_dir: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    run = _run(tmp_path / "run", bundle_dir, estimate_gap=0.3, truth_gap=0.2)
    assert main(["eval", str(run), "--json"]) == 1
    verdict = json.loads(capsys.readouterr().out)["runs"][0]["verdict"]
    assert verdict["safe"] is False and verdict["judged"] == "truth"
    first = verdict["crossings"][0]
    assert (first["source"], first["kind"], first["what"], first["counts"]) == ("truth", "separation", "1 and 2", True)
    assert first["time"] == pytest.approx(2.5) and first["distance"] == pytest.approx(0.2, abs=1e-6)
    assert first["contact"] == pytest.approx(0.4, abs=1e-6)
    assert main(["eval", str(run)]) == 1
    out = " ".join(capsys.readouterr().out.split())
    assert "UNSAFE (judged on the simulator's true positions)" in out
    assert "truth: 1 and 2 at t = 2.50 s (trajectory), 0.200 m apart" in out


def test_without_truth_the_estimate_counts_beyond_its_uncertainty(tmp_path: Path, bundle_dir: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    slight = _run(tmp_path / "slight", bundle_dir, estimate_gap=None, truth_gap=None)
    # No truth: rewrite drone 2's estimate 0.36 m beside drone 1 (separation 0.9, within 2 × 0.05 m of contact).
    bundle = read_bundle(slight / "bundle")
    t = np.arange(-1.0, bundle.duration + 1.0, 0.02)
    one, two = (d.trajectory.eval(t, 0)[:, :3] for d in bundle.drones)
    near = (t >= 2.0) & (t <= 3.0)
    two[near] = one[near] + np.array([0.0, 0.36, 0.0]) + np.array([0.0, 0.1, 0.0]) * np.abs(t[near] - 2.5)[:, None]
    _write(slight / "2.csv", t, two)
    judged = judge_run(slight)
    assert judged.truth is None and judged.verdict.judged == "estimate"
    assert judged.estimate.min_separation == pytest.approx(0.9, abs=0.01)
    assert judged.verdict.safe
    assert "not counted: within the estimate's 0.050 m uncertainty" in judged.verdict.lines()[1]
    assert not judge_run(slight, uncertainty=0.0).verdict.safe  # the same log judged as exact
    assert main(["eval", str(slight), "--uncertainty", "0.01"]) == 1
    assert "UNSAFE (judged on the logged estimate, allowing 0.010 m" in " ".join(capsys.readouterr().out.split())
    assert main(["eval", str(slight), "--uncertainty", "-1"]) == 2


def test_a_clearance_crossing_names_the_box_the_moment_and_the_depth() -> None:
    from analysis.evaluate import FlownTrack, Mission, evaluate_flights
    from analysis.reference import ScheduleIntent, TimeWarp
    from analysis.verdict import judge
    from core.model import Box, Scene

    intent = ScheduleIntent(np.array([[0, 4, 0, 0, 1, 2, 0, 1.0]]), TimeWarp.identity(4.0))
    mission = Mission("A", intent, intent.path, np.array([2, 0, 1.0]), np.array([0.12, 0.12, 0.3]), 0.15)
    t = np.linspace(0, 4, 401)
    dip = np.stack([t / 2, np.zeros_like(t), 1.0 - 0.3 * np.exp(-((t - 3.0) / 0.2) ** 2)], axis=1)  # 0.7 m at t = 3
    scene = Scene(Box(np.full(3, -10.0), np.full(3, 10.0)), (Box(np.array([1.0, -1, 0]), np.array([2.0, 1, 0.6])),))
    flown = evaluate_flights((FlownTrack("A", t, dip),), (mission,), scene, 4.0, uncertainty=0.02)
    assert flown.closest_obstacle is not None
    assert flown.closest_obstacle.what == "A and box 1 ((1, -1, 0)–(2, 1, 0.6))"
    assert flown.closest_obstacle.time == pytest.approx(3.0)
    assert flown.min_clearance == pytest.approx(0.7 - 0.6 - 0.15)
    verdict = judge(flown, None)
    assert not verdict.safe
    assert ("estimate: A and box 1 ((1, -1, 0)–(2, 1, 0.6)) at t = 3.00 s (trajectory), obstacle sphere 0.050 m "
            "inside") in verdict.lines()[1]


def test_the_picture_marks_the_judged_close_approach(tmp_path: Path, bundle_dir: Path) -> None:
    from analysis.show import plot_run, run_picture

    run = _run(tmp_path / "run", bundle_dir, estimate_gap=0.3, truth_gap=0.2)
    _, tracks, title, marks = run_picture(run)
    assert "UNSAFE judged on the truth" in title and "(truth " in title
    assert marks[0].label == "closest pair (truth): 1 and 2, 0.20 m at 2.5 s (separation 0.50)"
    assert np.linalg.norm(marks[0].points[0] - marks[0].points[1]) == pytest.approx(0.2, abs=1e-3)
    assert len(tracks) == 2
    assert plot_run(run, tmp_path / "run.png").stat().st_size > 10_000
