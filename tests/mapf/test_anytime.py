"""SMT-CBS^R as an anytime planner: the prioritized plan is the first incumbent, every refuted bound is a proven
lower bound, and a search stopped early returns the best validated plan with both bounds."""

from __future__ import annotations

import os
import signal
import threading

from _plan_helpers import MAPS

from formats.boox import load_problem
from formats.scene import load_scene
from mapf import prioritized, smtcbsr
from mapf.planning import bound_text, plan, with_margin
from mapf.status import PlanStatus
from mapf.validate import validate

EMPTY = MAPS / "empty-16-16"


def _margin_problem():  # type: ignore[no-untyped-def]
    pb = load_scene(MAPS / "aviary_3d_margin.yaml")
    return with_margin(pb, pb.margin)


def test_no_plan_in_time_is_status_timeout_without_a_schedule() -> None:
    pb = load_problem(EMPTY / "map_empty-16-16-random_n3.mapR", EMPTY / "scen1_k35.kruR")
    res = smtcbsr.search(pb, max_iterations=0)
    assert res.status == PlanStatus.TIMEOUT and res.schedule is None and not res.optimal
    assert res.lower_bound > 0  # the direct routes' bound is proven before any SAT call


def test_an_incumbent_at_the_lower_bound_is_proven_optimal_without_sat() -> None:
    """On boOX's empty-16-16 with 35 agents the prioritized plan already meets the direct-route bound."""
    pb = load_problem(EMPTY / "map_empty-16-16-random_n3.mapR", EMPTY / "scen1_k35.kruR")
    res = plan(pb)
    assert res.solved and res.optimal and res.stats["iterations"] == 0
    assert res.lower_bound is not None and abs(res.makespan - res.lower_bound) < 1e-3 and res.gap < 1e-4


def test_a_stopped_search_returns_the_incumbent_with_a_proven_gap() -> None:
    pb = _margin_problem()
    incumbent = prioritized.plan_prioritized(pb).schedule
    assert incumbent is not None
    res = smtcbsr.search(pb, incumbent=incumbent, max_iterations=3)
    assert res.status == PlanStatus.TIMEOUT and res.schedule is incumbent and not res.optimal
    assert 0 < res.lower_bound < incumbent.makespan
    assert validate(res.schedule).valid
    text = bound_text(incumbent.makespan, res.lower_bound)
    assert text.startswith(f"optimum ≥ {res.lower_bound:.3f} s (proven), gap ")


def test_ctrl_c_returns_the_best_plan_found() -> None:
    pb = _margin_problem()
    incumbent = prioritized.plan_prioritized(pb).schedule
    timer = threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    try:
        res = smtcbsr.search(pb, incumbent=incumbent, timeout=30)
    finally:
        timer.cancel()
    if res.interrupted:
        assert res.schedule is incumbent and res.lower_bound <= incumbent.makespan
    else:  # finished within the second: then it proved its plan
        assert res.optimal
