"""Pure parts: preflight and in-flight checks, the drone clock, the run folder and its CSV logs."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from core.errors import InputError
from uploader import preflight as pf
from uploader.flight import FlightOptions
from uploader.runlog import FLUSH_S, RunFolder, StateLog, write_json_atomic
from uploader.timing import TIMESTAMP_MODULUS, DroneClock, sleep_until

LIM = pf.PreflightLimits()


def _health(var: float, volts: float, k: int = 10) -> np.ndarray:
    return np.column_stack([np.full((k, 3), var), np.full(k, volts)])


def test_estimate_needs_a_full_settled_window() -> None:
    few = pf.estimate_problem(_health(1e-4, 4.0, k=3), 10, LIM)
    assert few == "position estimate: 3 of 10 variance samples received"
    assert pf.estimate_problem(_health(1e-4, 4.0), 10, LIM) is None
    moving = _health(1e-4, 4.0)
    moving[5, 1] = 0.01
    assert "not converged" in pf.estimate_problem(moving, 10, LIM)
    assert "not a number" in pf.estimate_problem(_health(np.nan, 4.0), 10, LIM)


def test_battery_uses_the_median() -> None:
    h = _health(1e-4, 3.9)
    h[0, 3] = 3.0  # one bad reading
    assert pf.battery_problem(h, LIM) is None
    assert pf.battery_problem(_health(1e-4, 3.6), LIM) == "battery 3.60 V below 3.80 V"
    assert pf.battery_problem(np.zeros((0, 4)), LIM) == "battery: no reading"


def test_start_is_horizontal_distance() -> None:
    start = np.array([1.0, 1.0, 1.0])
    assert pf.start_problem(np.array([1.1, 1.1, 0.0]), start, LIM) is None  # 0.14 m, on the floor below
    problem = pf.start_problem(np.array([1.5, 1.0, 0.0]), start, LIM)
    assert problem.startswith("0.50 m from its start") and "--goto-start" in problem
    assert pf.start_problem(np.full(3, np.nan), start, LIM) == "no position estimate"


def test_memory_fit_and_poly4d_layout() -> None:
    assert pf.memory_problem(31 * 132, 31, "poly4d", 4096) is None
    assert "does not fit the drone's 4096-byte" in pf.memory_problem(32 * 132, 32, "poly4d", 4096)
    assert "not 3 pieces of 132 bytes" in pf.memory_problem(400, 3, "poly4d", 4096)
    assert pf.memory_problem(45 * 90 + 11, 90, "compressed", 4096) is None
    assert "1..255" in pf.memory_problem(100, 0, "compressed", 4096)


def test_flight_problems_in_order_of_urgency() -> None:
    here = np.zeros(3)
    assert pf.flight_problem(here, here, 4.0, 0.1, LIM) is None
    assert pf.flight_problem(here, here, 4.0, 0.7, LIM) == "dropped out: no data for 0.7 s"
    assert pf.flight_problem(here, here, 3.0, 0.1, LIM) == "battery 3.00 V below 3.20 V in flight"
    assert pf.flight_problem(np.array([0.6, 0, 0]), here, 4.0, 0.1, LIM) == "0.60 m off its trajectory (limit 0.5 m)"
    assert pf.flight_problem(np.full(3, np.nan), here, np.nan, 0.1, LIM) is not None


def test_limits_and_options_reject_nonsense() -> None:
    with pytest.raises(InputError):
        pf.PreflightLimits(start_tolerance=0)
    with pytest.raises(InputError, match=r"log_rate: expected 1\.\.100 Hz"):
        FlightOptions(log_rate=500)
    assert FlightOptions(log_rate=100).log_period_ms == 10
    assert FlightOptions(log_rate=30).log_period_ms == 30
    assert FlightOptions(log_rate=1).log_period_ms == 1000


def test_drone_clock_takes_the_least_delayed_offset_and_unwraps() -> None:
    clock = DroneClock()
    # drone timestamps every 10 ms; arrival = true PC time (offset 100 s) plus a varying delay
    delays = [0.004, 0.001, 0.006, 0.002]
    mapped = [clock.to_pc(1000 + 10 * i, 100.0 + 1.0 + 0.01 * i + d) for i, d in enumerate(delays)]
    assert mapped[-1] == pytest.approx(101.03 + 0.001)  # the best offset seen (1 ms delay), not this packet's
    assert clock.to_pc(TIMESTAMP_MODULUS - 5, 100.0 + (TIMESTAMP_MODULUS - 5) / 1000) == pytest.approx(
        100.0 + (TIMESTAMP_MODULUS - 5) / 1000)
    after_wrap = clock.to_pc(5, 100.0 + (TIMESTAMP_MODULUS + 5) / 1000)
    assert after_wrap == pytest.approx(100.0 + (TIMESTAMP_MODULUS + 5) / 1000)


def test_a_drone_clock_with_a_known_offset_maps_late_data_to_their_instants() -> None:
    """A simulator's epoch (offset 100 s) given: every packet 0.4 s late (a simulation behind since its start) maps
    to its own instant; estimated from those arrivals the offset would be 0.4 s late."""
    known, estimated = DroneClock(100.0), DroneClock()
    for i in range(5):
        arrival = 100.0 + 1.0 + 0.01 * i + 0.4
        assert known.to_pc(1000 + 10 * i, arrival) == pytest.approx(101.0 + 0.01 * i)
        assert estimated.to_pc(1000 + 10 * i, arrival) == pytest.approx(101.4 + 0.01 * i)
    assert known.drone_to_pc(2.0) == pytest.approx(102.0)


def test_sleep_until_is_precise() -> None:
    target = time.monotonic() + 0.05
    reached = sleep_until(target)
    assert 0 <= reached - target < 0.005


def test_state_log_writes_increasing_rows_and_flushes(tmp_path) -> None:
    log = StateLog(tmp_path / "1.csv")
    log.write(-0.5, np.arange(6.0))
    log.write(-0.5, np.arange(6.0))  # not after the last: dropped
    log.write(-0.6, np.arange(6.0))  # out of order: dropped
    log.write(0.0, np.full(6, np.nan))  # no estimate: dropped
    time.sleep(FLUSH_S + 0.01)
    log.write(0.01, np.ones(6))
    lines = (tmp_path / "1.csv").read_text().splitlines()  # readable before close: flushed
    assert lines == ["t,x,y,z,vx,vy,vz", "-0.5000,0.0000,1.0000,2.0000,3.0000,4.0000,5.0000",
                     "0.0100,1.0000,1.0000,1.0000,1.0000,1.0000,1.0000"]
    log.close()
    log.close()
    log.write(1.0, np.ones(6))  # after close: ignored
    assert log.rows == 2


def test_run_folder_copies_the_bundle_and_refuses_a_used_folder(tmp_path) -> None:
    bundle = tmp_path / "b"
    bundle.mkdir()
    (bundle / "manifest.json").write_text("{}")
    run = RunFolder.create(tmp_path / "run", bundle)
    assert (run.path / "bundle" / "manifest.json").read_text() == "{}"
    run.write_run({"outcome": "ok"})
    run.write_run({"outcome": "failed"})
    assert json.loads((run.path / "run.json").read_text()) == {"outcome": "failed"}
    assert sorted(p.name for p in run.path.iterdir()) == ["bundle", "run.json"]  # no temp files left
    log = run.open_log("../a b")
    log.close()
    assert log.path == run.path / ".._a_b.csv"
    with pytest.raises(InputError, match="not empty"):
        RunFolder.create(tmp_path / "run", bundle)


def test_runs_latest_points_at_the_newest_default_run_folder(tmp_path, monkeypatch) -> None:
    bundle = tmp_path / "b"
    bundle.mkdir()
    monkeypatch.chdir(tmp_path)
    first = RunFolder.create(None, bundle)
    assert (tmp_path / "runs" / "latest").resolve() == first.path.resolve()
    second = RunFolder.create(None, bundle)
    assert second.path != first.path and (tmp_path / "runs" / "latest").resolve() == second.path.resolve()
    RunFolder.create(tmp_path / "chosen", bundle)  # a folder the user named is not "latest"
    assert (tmp_path / "runs" / "latest").resolve() == second.path.resolve()
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == sorted([first.path.name, second.path.name,
                                                                           "latest"])  # no temp link left


def test_atomic_json_leaves_the_old_file_on_failure(tmp_path) -> None:
    path = tmp_path / "run.json"
    write_json_atomic(path, {"a": 1})
    with pytest.raises(TypeError):
        write_json_atomic(path, {"a": object()})
    assert json.loads(path.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["run.json"]
