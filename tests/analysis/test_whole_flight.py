"""The whole flight judged, motors on to motors off: take-off and landing count, the floor does not count where a
drone sits on its own pad (analysis.evaluate's rule)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from analysis.verdict import judge_run
from formats.bundle import read_bundle
from mapfly.cli import main

MAPS = Path(__file__).resolve().parents[2] / "maps"
#: The stages' start times (s since the synchronised start) of the synthetic runs, as uploader.flight writes them.
UP, HOLD, DOWN_FOR = 3.0, 1.0, 2.0


def _track(t: np.ndarray, traj: object, pad: np.ndarray, spot: np.ndarray, duration: float) -> np.ndarray:
    """Sit on `pad`, climb to the start (−UP−HOLD … −HOLD), hold, fly the trajectory, hold HOLD s, move
    straight to above `spot` and descend onto it (DOWN_FOR s), sit."""
    start = traj.eval(np.array([0.0]), 0)[0, :3]
    goal = traj.eval(np.array([duration]), 0)[0, :3]
    out = np.empty((len(t), 3))
    for k, tk in enumerate(t):
        if tk < -UP - HOLD:
            out[k] = pad
        elif tk < -HOLD:
            out[k] = pad + (start - pad) * (tk + UP + HOLD) / UP
        elif tk < 0:
            out[k] = start
        elif tk <= duration:
            out[k] = traj.eval(np.array([tk]), 0)[0, :3]
        elif tk < duration + HOLD:
            out[k] = goal
        elif tk < duration + HOLD + DOWN_FOR:
            out[k] = goal + (spot - goal) * (tk - duration - HOLD) / DOWN_FOR
        else:
            out[k] = spot
    return out


def _write(path: Path, t: np.ndarray, pos: np.ndarray) -> None:
    rows = "\n".join(",".join(f"{x:.6f}" for x in r) for r in np.column_stack([t, pos, np.zeros_like(pos)]))
    path.write_text("t,x,y,z,vx,vy,vz\n" + rows + "\n")


def _run(root: Path, bundle_dir: Path, spots: dict[str, np.ndarray] | None = None,
         record_pads: bool = True) -> Path:
    """A simulated run folder (estimate = truth) of the whole flight; `spots` moves drones' landing spots."""
    root.mkdir()
    shutil.copytree(bundle_dir, root / "bundle")
    bundle = read_bundle(root / "bundle")
    d = bundle.duration
    t = np.arange(-UP - HOLD - 1.0, d + HOLD + DOWN_FOR + 1.0, 0.02)
    (root / "truth").mkdir()
    drones = []
    for drone in bundle.drones:
        pad = np.array([*drone.start[:2], 0.0])
        spot = (spots or {}).get(drone.name, np.array([*drone.goal[:2], 0.0]))
        track = _track(t, drone.trajectory, pad, spot, d)
        for folder in (root, root / "truth"):
            _write(folder / f"{drone.name}.csv", t, track)
        record = {"name": drone.name, "uri": None, "outcome": "ok", "log": f"{drone.name}.csv", "reason": None}
        if record_pads:
            record |= {"pad": pad.tolist(), "landing": spot.tolist()}
        drones.append(record)
    timeline = {"take-off": -UP - HOLD, "move to start": -HOLD, "trajectory": 0.0, "landing": d + HOLD,
                "down": d + HOLD + DOWN_FOR}
    (root / "run.json").write_text(json.dumps({"drones": drones, "started_at": 0.0, "outcome": "ok",
                                               "timeline": timeline}))
    return root


def test_a_whole_flight_sitting_on_its_pads_is_safe(tmp_path: Path, bundle_dir: Path) -> None:
    """On the floor the obstacle sphere is 0.15 m into it, yet inside its own pads' columns that is not a crossing;
    the closest surface judged is a box or a side wall, over the whole flight."""
    judged = judge_run(_run(tmp_path / "run", bundle_dir))
    assert judged.verdict.safe, judged.verdict.lines()
    assert judged.truth is not None and judged.truth.min_clearance >= 0
    assert "z min" not in judged.truth.closest_obstacle.what
    assert judged.truth.min_separation > 1


def test_a_collision_during_landing_is_unsafe_naming_the_pair_and_the_moment(
        tmp_path: Path, bundle_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Drone 2 lands onto drone 1's landing spot: [0, duration] alone was safe; the whole flight is not."""
    bundle = read_bundle(bundle_dir)
    one = bundle.drones[0]
    run = _run(tmp_path / "run", bundle_dir, spots={"2": np.array([one.goal[0] + 0.05, one.goal[1], 0.0])})
    judged = judge_run(run)
    assert not judged.verdict.safe
    assert judged.truth is not None and judged.truth.closest_pair is not None
    assert judged.truth.closest_pair.what == "1 and 2" and judged.truth.closest_pair.stage == "landing"
    assert judged.truth.separation_time > bundle.duration + HOLD
    assert main(["eval", str(run)]) == 1
    out = " ".join(capsys.readouterr().out.split())
    assert "UNSAFE (judged on the simulator's true positions)" in out
    assert "truth: 1 and 2 at t = " in out and "s (landing), 0.050 m apart" in out


def test_a_collision_during_take_off_counts_too(tmp_path: Path, bundle_dir: Path) -> None:
    """Drone 2's pad under drone 1's start: they meet climbing, before the synchronised start."""
    run = _run(tmp_path / "run", bundle_dir)
    bundle = read_bundle(run / "bundle")
    t = np.arange(-UP - HOLD - 1.0, bundle.duration + HOLD + DOWN_FOR + 1.0, 0.02)
    two = bundle.drones[1]
    pad = np.array([bundle.drones[0].start[0] + 0.1, bundle.drones[0].start[1], 0.0])
    track = _track(t, two.trajectory, pad, np.array([*two.goal[:2], 0.0]), bundle.duration)
    _write(run / "truth" / "2.csv", t, track)
    truth = judge_run(run).truth
    assert truth is not None and not truth.safe
    assert truth.closest_pair.stage in ("take-off", "move to start") and truth.separation_time < 0


def test_the_floor_counts_away_from_the_pads_before_the_landing(tmp_path: Path, bundle_dir: Path) -> None:
    """A drone that drops to the floor mid-trajectory, away from its pads: the obstacle sphere in the floor is a
    clearance crossing, named with the floor and the stage."""
    run = _run(tmp_path / "run", bundle_dir)
    bundle = read_bundle(run / "bundle")
    t = np.arange(-UP - HOLD - 1.0, bundle.duration + HOLD + DOWN_FOR + 1.0, 0.02)
    two = bundle.drones[1]
    track = _track(t, two.trajectory, np.array([*two.start[:2], 0.0]), np.array([*two.goal[:2], 0.0]),
                   bundle.duration)
    mid = bundle.duration / 2
    track[:, 2] *= 1 - np.exp(-(((t - mid) / 0.3) ** 2))  # down to the floor at mid-flight, then up again
    _write(run / "truth" / "2.csv", t, track)
    judged = judge_run(run)
    assert not judged.verdict.safe
    close = judged.truth.closest_obstacle
    assert close.what == "2 and the arena's z min wall" and close.stage == "trajectory"
    assert close.time == pytest.approx(mid, abs=0.02)
    assert judged.truth.min_clearance == pytest.approx(-0.15, abs=1e-3)


def test_an_aborted_flight_landing_where_it_is_does_not_cross_the_floor(tmp_path: Path, bundle_dir: Path) -> None:
    """Cut short mid-trajectory, every drone lands where it is (uploader.flight): once the landing has begun
    the floor is where it ends, not a crossing; before the landing began it would have been one."""
    run = _run(tmp_path / "run", bundle_dir)
    bundle = read_bundle(run / "bundle")
    cut = bundle.duration / 2
    t = np.arange(-UP - HOLD - 1.0, cut + DOWN_FOR + 1.0, 0.02)
    for folder in (run, run / "truth"):
        for d in bundle.drones:
            track = _track(t, d.trajectory, np.array([*d.start[:2], 0.0]), np.array([*d.goal[:2], 0.0]),
                           bundle.duration)
            during = t >= cut
            there = d.trajectory.eval(np.array([cut]), 0)[0, :3]
            track[during] = there * [1, 1, 0] + [0, 0, there[2]] * np.clip(1 - (t[during] - cut) / DOWN_FOR, 0,
                                                                               1)[:, None]
            _write(folder / f"{d.name}.csv", t, track)
    meta = json.loads((run / "run.json").read_text())
    meta["aborted_at"] = cut
    meta["timeline"] = {"take-off": -UP - HOLD, "move to start": -HOLD, "trajectory": 0.0, "landing": cut,
                        "down": cut + DOWN_FOR}
    (run / "run.json").write_text(json.dumps(meta))
    judged = judge_run(run)
    assert judged.verdict.safe, judged.verdict.lines()
    del meta["timeline"]["landing"]
    (run / "run.json").write_text(json.dumps(meta))
    assert not judge_run(run).verdict.safe


def test_without_recorded_pads_the_first_and_last_logged_positions_stand_in(tmp_path: Path,
                                                                            bundle_dir: Path) -> None:
    judged = judge_run(_run(tmp_path / "run", bundle_dir, record_pads=False))
    assert judged.verdict.safe, judged.verdict.lines()
