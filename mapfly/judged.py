"""A flown run judged as `mapfly eval` judges it: `go`, `fly` and `simulate` end with the same verdict.

The uploader says whether every drone flew and landed; whether the flight was safe is `analysis.verdict`'s (on
the simulator's truth when it was simulated, else on the estimate beyond its uncertainty). A run that flew is
judged here once, and an UNSAFE verdict makes it not ok, its reason the first crossing, in the RunResult and in
run.json ("verdict", "outcome", "reason"), so that no caller reads "ok" where `eval` says UNSAFE.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING

from core.errors import MapflyError
from uploader.runlog import write_json_atomic
from uploader.stages import DOWN, TAKE_OFF

logger = logging.getLogger(__name__)

if TYPE_CHECKING:
    from analysis.verdict import Judged
    from uploader.results import RunResult


def judge(result: RunResult) -> tuple[RunResult, Judged | None]:
    """The run and its verdict (None for a run that never took off: refused, or a dry run; or whose logs cannot
    be judged, said as a warning: the flight's own record stands)."""
    from analysis.verdict import judge_run

    if result.run_dir is None or result.started_at is None or "take-off" not in result.timeline:
        return result, None
    try:
        judged = judge_run(result.run_dir)
    except MapflyError as exc:
        logger.warning("the run could not be judged (`mapfly eval` will say the same): %s", exc)
        return result, None
    path = Path(result.run_dir) / "run.json"
    meta = json.loads(path.read_text())
    meta["verdict"] = judged.verdict.to_json()
    if not judged.verdict.safe:
        first = next(c for c in judged.verdict.crossings if c.counts)
        reason = f"UNSAFE: {first.describe()}"
        result = dataclasses.replace(result, ok=False, reason=reason if result.reason is None else
                                     f"{result.reason}; {reason}")
        meta["outcome"], meta["reason"] = "failed", result.reason
    write_json_atomic(path, meta)
    return result, judged


def summary(result: RunResult, judged: Judged) -> list[str]:
    """How long it flew, the closest pair, the clearance and the verdict, one line each (from the truth when
    simulated: the figures the verdict was judged on)."""
    m = judged.truth if judged.truth is not None else judged.estimate
    t = result.timeline
    lines = []
    if TAKE_OFF in t and DOWN in t:
        lines.append(f"flight {t[DOWN] - t[TAKE_OFF]:.1f} s from take-off to down (trajectories from t = 0)")
    pair, box = m.closest_pair, m.closest_obstacle
    src = "truth" if judged.truth is not None else "estimate"
    if pair is not None:
        lines.append(f"closest pair ({src}): {pair.what}, separation {m.min_separation:.2f} (1 = touching), "
                     f"{pair.distance:.3f} m apart at t = {pair.time:.2f} s ({pair.stage or 'flight'})")
    if box is not None:
        lines.append(f"clearance ({src}): {m.min_clearance:.3f} m, {box.what} at t = {box.time:.2f} s "
                     f"({box.stage or 'flight'})")
    return [*lines, *judged.verdict.lines()]
