"""Outcomes are StrEnums: typed for a caller, yet printed, compared and serialised exactly as the strings they were."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from compiler.qp import QP, QPStatus, solve
from formats.boox import load_problem
from mapf.planning import plan
from mapf.status import PlanStatus
from uploader.flight import DroneResult, Outcome, RunResult, SkewSource, Stage

DATA = Path(__file__).parents[1] / "data" / "boox"


def test_plan_status_is_an_enum_and_serialises_as_before() -> None:
    res = plan(load_problem(DATA / "grid_4x4.mapR", DATA / "grid_4x4_k4.kruR"))
    assert type(res.status) is PlanStatus and res.status is PlanStatus.SOLVED and res.status == "solved"
    assert '"status": "solved"' in json.dumps(res.to_json()) and f"{res.status}" == "solved"


def test_qp_status_is_an_enum() -> None:
    one = sp.csc_matrix(np.eye(1))
    ok = solve(QP(one, np.array([-1.0]), one, np.array([-np.inf]), np.array([0.5])))
    assert ok.status is QPStatus.SOLVED and ok.ok and ok.x is not None and abs(ok.x[0] - 0.5) < 1e-6
    bad = solve(QP(one, np.zeros(1), sp.csc_matrix(np.ones((2, 1))), np.array([1.0, -np.inf]), np.array([np.inf, 0.0])))
    assert bad.status is QPStatus.INFEASIBLE and not bad.ok and bad.x is None


def test_run_result_json_keeps_its_strings() -> None:
    run = RunResult(False, Stage.FLIGHT, "x", (DroneResult("cf1", "radio://0", Outcome.LANDED),), 1.0, SkewSource.SEND)
    assert json.dumps(run.to_json()) == (
        '{"ok": false, "run_dir": null, "start_skew_ms": 1.0, "skew_source": "send", "reason": "x", '
        '"drones": [{"name": "cf1", "uri": "radio://0", "outcome": "landed early", "reason": null, "ending": null}], '
        '"not_confirmed_down": []}')
    assert Stage("flight") is Stage.FLIGHT and run.stage == "flight"
