"""FlownTrack evaluation on synthetic flights whose metrics are known in closed form."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis.evaluate import FlownTrack, Mission, best_and_worst, evaluate_flights, settle_time
from analysis.reference import ScheduleIntent, TimeWarp
from analysis.runs import read_log
from core.errors import InputError, ModelError
from core.model import Box, Scene

BODY = np.array([0.12, 0.12, 0.3])


def _missions() -> tuple[Mission, Mission]:
    """Drone A flies 0 → 2 m along x at z = 1 over 4 s; drone B hovers at (1, 1, 1)."""
    warp = TimeWarp.identity(4.0)
    a = ScheduleIntent(np.array([[0, 4, 0, 0, 1, 2, 0, 1.0]]), warp)
    b = ScheduleIntent(np.array([[0, 4, 1, 1, 1, 1, 1, 1.0]]), warp)
    return (
        Mission("A", a, a.path, np.array([2, 0, 1.0]), BODY, 0.15),
        Mission("B", b, b.path, np.array([1, 1, 1.0]), BODY, 0.15),
    )


def _flights() -> tuple[FlownTrack, FlownTrack]:
    """A runs 0.1 m to the side (−y) of its line; B circles its point at 0.05 m radius."""
    t = np.linspace(-1, 5, 601)
    pa = np.stack([np.clip(t, 0, 4) / 2, np.full_like(t, -0.1), np.ones_like(t)], axis=1)
    va = np.stack([np.where((t > 0) & (t < 4), 0.5, 0.0), 0 * t, 0 * t], axis=1)
    ang = 2 * np.pi * t - np.pi / 2  # B is nearest A's line (y = 0.95) at t = 2, when A passes x = 1
    pb = np.stack([1 + 0.05 * np.cos(ang), 1 + 0.05 * np.sin(ang), np.ones_like(t)], axis=1)
    return FlownTrack("A", t, pa, va), FlownTrack("B", t, pb)


def test_metrics_of_known_flights() -> None:
    board = Box(np.array([0.0, -1.0, 0.0]), np.array([2.0, -0.5, 0.5]))  # 0.4 m to the side of A, 0.5 m below
    hall = Scene(Box(np.full(3, -10.0), np.full(3, 10.0)), (board,))  # walls far away
    m = evaluate_flights(_flights(), _missions(), hall, duration=4.0)
    a, b = m.drones
    assert a.tracking.avg == pytest.approx(0.1) and a.tracking.max == pytest.approx(0.1)
    assert a.tracking.mse == pytest.approx(0.01)
    assert a.path_deviation.avg == pytest.approx(0.1)
    assert a.arrival_error == pytest.approx(0.1)
    assert a.hover is None and b.hover is not None
    assert b.hover.stats.avg == pytest.approx(0.05, abs=1e-3)
    assert b.tracking.avg == pytest.approx(0.05)
    assert a.min_clearance == pytest.approx(np.hypot(0.4, 0.5) - 0.15)
    # Closest pair: B at y = 0.95 beside A at y = −0.1, same height → 1.05 m / (2 × 0.12 m), at t = 2.
    assert m.min_separation == pytest.approx(1.05 / 0.24, rel=1e-3)
    assert m.separation_pair == ("A", "B")
    assert m.separation_time == pytest.approx(2.0, abs=0.011)
    assert m.safe
    assert a.peak_acceleration == pytest.approx(0.5 / 0.01, rel=0.05)  # the velocity log steps at t = 0 and 4


def test_pooled_tracking_and_json() -> None:
    m = evaluate_flights(_flights(), _missions(), None, duration=4.0)
    assert m.tracking.avg == pytest.approx(0.075)
    j = m.to_json()
    assert j["min_clearance"] is None  # no scene
    assert [d["name"] for d in j["drones"]] == ["A", "B"]
    assert j["drones"][0]["avg"] == pytest.approx(0.1)


def test_a_collision_is_reported_unsafe() -> None:
    fa, fb = _flights()
    fb = FlownTrack("B", fa.t, fa.position + np.array([0, 0.1, 0.2]))
    m = evaluate_flights((fa, fb), _missions(), None, duration=4.0)
    assert m.min_separation == pytest.approx(np.linalg.norm([0, 0.1 / 0.24, 0.2 / 0.6]))
    assert not m.safe


def test_missing_flight_is_an_error() -> None:
    with pytest.raises(ModelError, match="no flight log for drone"):
        evaluate_flights(_flights()[:1], _missions(), None, duration=4.0)


def test_settle_time() -> None:
    fa, _ = _flights()
    # Within 0.15 m of (2, 0, 1) once 2 − x ≤ √(0.15² − 0.1²), x = t / 2.
    goal = np.array([2, 0, 1.0])
    assert settle_time(fa, goal, 4.5, 0.15) == pytest.approx(4 - 2 * np.sqrt(0.15**2 - 0.01), abs=0.011)
    assert settle_time(fa, np.array([9, 9, 9.0]), 4.5) is None
    # Landing after the horizon does not count; leaving the goal before it does.
    landing = FlownTrack("A", fa.t, np.where((fa.t > 4.6)[:, None], fa.position - np.array([0, 0, 0.5]), fa.position))
    assert settle_time(landing, goal, 4.5, 0.15) == pytest.approx(3.78, abs=0.011)
    assert settle_time(landing, goal, 4.8, 0.15) is None


def test_best_and_worst_across_runs() -> None:
    m1 = evaluate_flights(_flights(), _missions(), None, duration=4.0)
    fa, fb = _flights()
    shifted = FlownTrack("A", fa.t, fa.position - np.array([0, 0.2, 0]))
    m2 = evaluate_flights((shifted, fb), _missions(), None, duration=4.0)
    bw = best_and_worst([("run1", m1), ("run2", m2)])
    assert (bw["best_avg"].run, bw["best_avg"].drone) in {("run1", "B"), ("run2", "B")}
    assert (bw["worst_avg"].run, bw["worst_avg"].drone) == ("run2", "A")
    assert bw["worst_mse"].tracking.mse == pytest.approx(0.09)


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_read_log(tmp_path: Path) -> None:
    f = read_log(_write(tmp_path / "7.csv", "t,x,y,z,vx,vy,vz\n-0.1,0,0,0,0,0,0\n\n0.0,1,2,3,4,5,6\n"))
    assert f.name == "7"
    assert f.position[1] == pytest.approx([1, 2, 3])
    assert f.velocity is not None and f.velocity[1] == pytest.approx([4, 5, 6])


@pytest.mark.parametrize(
    ("text", "line", "what"),
    [
        ("t,x,y,z\n0,0,0,0\n", 1, "header"),
        ("t,x,y,z,vx,vy,vz\n0,0,0,0,0,0,0\n1,0,zero,0,0,0,0\n", 3, "7 numbers"),
        ("t,x,y,z,vx,vy,vz\n0,0,0,0,0,0,0\n\n0,0,0,0,0,0,0\n", 4, "increasing"),
        ("t,x,y,z,vx,vy,vz\n0,0,0,0,0,0,0\n1,0,nan,0,0,0,0\n", 3, "finite"),
    ],
)
def test_bad_log_names_file_and_line(tmp_path: Path, text: str, line: int, what: str) -> None:
    path = _write(tmp_path / "d.csv", text)
    with pytest.raises(InputError, match=what) as info:
        read_log(path)
    assert info.value.file == str(path) and info.value.line == line


def test_clearance_counts_arena_walls() -> None:
    room = Scene(Box(np.array([-0.5, -0.5, 0.0]), np.array([2.5, 2.5, 3.0])))
    m = evaluate_flights(_flights(), _missions(), room, duration=4.0)
    # A flies at y = −0.1, 0.4 m from the y = −0.5 wall; its obstacle sphere is 0.15 m.
    assert m.drones[0].min_clearance == pytest.approx(0.4 - 0.15)
    assert m.min_clearance == pytest.approx(0.25)
