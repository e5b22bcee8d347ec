"""mapfly: plan, compile, upload and fly collision-free Crazyflie swarms — the library API and the `mapfly` command.

One import serves a lab script: the stage functions (`load`, `validate`, `plan`, `compile`, `load_bundle`, `fly`,
`simulate`, `evaluate`, `plot`, from `mapfly.api`), their options and results (`CompileOptions`, `FlightOptions`,
`PlanResult`, `CompileResult`, `Bundle`, `RunResult`, `RunMetrics`, …), the verdict (`judge_run`) and every error
a call raises (`MapflyError` and its subclasses). Each is imported on first use so that `import mapfly` stays
fast, and a type checker sees them with their real signatures.
"""

from __future__ import annotations

import importlib
import logging
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from analysis.evaluate import RunMetrics
    from analysis.verdict import Judged, Verdict, judge_run
    from compiler.errors import InfeasibleError
    from compiler.options import CompileOptions
    from compiler.pipeline import CompileResult
    from core.errors import InputError, MapflyError, ModelError, UsageError
    from core.model import Limits, Problem, Schedule
    from formats.bundle import Bundle
    from mapf.planning import PlanResult
    from mapf.status import PlanningError, PlanStatus
    from mapf.validate import Validation
    from mapfly.api import compile, evaluate, fly, load, load_bundle, plan, plot, simulate, validate
    from uploader.errors import FlightError, LinkError, PreflightError
    from uploader.flight import FlightOptions, RunResult

logging.getLogger(__name__).addHandler(logging.NullHandler())

#: Where each name `mapfly` offers lives (imported on first use).
_HOMES = {
    **dict.fromkeys(("compile", "evaluate", "fly", "load", "load_bundle", "plan", "plot", "simulate", "validate"),
                    "mapfly.api"),
    "RunMetrics": "analysis.evaluate",
    **dict.fromkeys(("Judged", "Verdict", "judge_run"), "analysis.verdict"),
    "InfeasibleError": "compiler.errors",
    "CompileOptions": "compiler.options",
    "CompileResult": "compiler.pipeline",
    **dict.fromkeys(("InputError", "MapflyError", "ModelError", "UsageError"), "core.errors"),
    **dict.fromkeys(("Limits", "Problem", "Schedule"), "core.model"),
    "Bundle": "formats.bundle",
    "PlanResult": "mapf.planning",
    **dict.fromkeys(("PlanningError", "PlanStatus"), "mapf.status"),
    "Validation": "mapf.validate",
    **dict.fromkeys(("FlightError", "LinkError", "PreflightError"), "uploader.errors"),
    **dict.fromkeys(("FlightOptions", "RunResult"), "uploader.flight"),
}

__all__ = ["Bundle", "CompileOptions", "CompileResult", "FlightError", "FlightOptions", "InfeasibleError",
    "InputError", "Judged", "Limits", "LinkError", "MapflyError", "ModelError", "PlanResult", "PlanStatus",
    "PlanningError", "PreflightError", "Problem", "RunMetrics", "RunResult", "Schedule", "UsageError", "Validation",
    "Verdict", "compile", "evaluate", "fly", "judge_run", "load", "load_bundle", "plan", "plot", "simulate",
    "validate"]


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        return getattr(importlib.import_module(_HOMES[name]), name)
    raise AttributeError(f"module 'mapfly' has no attribute {name!r}")
