"""The margin campaign (benchmarks/margin_mc.py): the same seeds give the same counts on 1 Dask worker or 2, and
its judgement counts what it says, per phase."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest

_BENCHMARKS = str(Path(__file__).resolve().parents[2] / "benchmarks")


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, _BENCHMARKS)  # as when it runs: the Dask workers it spawns import it from there
    try:
        yield importlib.import_module("margin_mc")
    finally:
        sys.path.remove(_BENCHMARKS)


@pytest.mark.timeout(180)
def test_one_worker_and_two_give_identical_counts(bench, monkeypatch) -> None:
    from distributed import Client, LocalCluster

    monkeypatch.setattr(bench, "BATCH", 2)  # 3 batches: 2, 2, 1 flights
    config = bench.Config("maps/foam_board_horizontal.yaml", "lps-twr")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        (_, p1, one), = bench.campaign(client, [config], 5, 25.0)
        cluster.scale(2)
        client.wait_for_workers(2)
        assert len(client.scheduler_info()["workers"]) == 2
        (_, p2, two), = bench.campaign(client, [config], 5, 25.0)
    assert p1.margin == p2.margin
    assert list(one.seeds) == list(two.seeds) == [0, 1, 2, 3, 4]
    for name in ("separation", "separation_margin", "clearance", "tracking", "estimate", "tracking_max"):
        assert np.array_equal(getattr(one, name), getattr(two, name)), name
    assert np.array_equal(one.violations(), two.violations())
    assert one.tracking.sum() > 0 and np.isfinite(one.clearance).all()
    assert len(set(one.clearance[:, 2])) == 5  # five flights, five different draws


def test_violations_and_intrusions_are_counted_in_their_phase(bench) -> None:
    t = np.arange(8) * 1.0
    phase = bench.phase_of(t - 4.0, {"take-off": -4.0, "move to start": -2.0, "trajectory": 0.0, "landing": 2.0})
    assert list(phase) == [0, 0, 1, 1, 2, 2, 3, 3]
    radii = np.array([[0.12, 0.12, 0.3]] * 2)
    pos = np.zeros((2, 8, 3))
    pos[1, :, 0] = 1.0
    pos[1, 4, 0] = 0.23  # bodies overlap (envelope 0.24 sideways) at a trajectory sample
    pos[1, 6, 0] = 0.26  # inside the envelope grown by a 3 cm margin, outside the bodies', while landing
    clearance = np.full(8, 0.5)
    clearance[2] = 0.01  # inside the margin in the move to start
    clearance[0] = -0.01  # inside the box at take-off, but motors still off there
    flying = np.arange(8) > 0
    sep, sep_m, clr = bench.judge(pos, radii, 0.03, clearance, phase, flying)
    flights = bench.Flights(np.array([0]), sep[None], sep_m[None], clr[None], *([np.zeros((4, 1))] * 4))
    assert list(flights.violations()[0]) == [False, False, True, False]
    assert list(flights.intrusions(0.03)[0]) == [False, True, True, True]


def test_clopper_pearson_upper_bound(bench) -> None:
    assert 0.0099 < bench.upper_bound(0, 300) <= 0.01  # 0 in 300: ≤ 1 %
    assert bench.upper_bound(3, 3) == 1.0
    assert bench.upper_bound(1, 300) > bench.upper_bound(0, 300)
