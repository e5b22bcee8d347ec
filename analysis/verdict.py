"""The safety verdict of a run: judged on the truth when the simulator logged it, else on the estimate.

A simulated run folder has the true states (truth/): the verdict is the truth's, the estimate's figures are
reported beside it, and an estimate that crossed while the truth did not is named as such, not called unsafe.
A real run has only the estimate: a crossing counts when it holds beyond the estimate's uncertainty (each drone
may be `uncertainty` m from where it logged itself: bodies shrunk by it must still overlap, an obstacle sphere
shrunk by it must still enter the box), so estimate noise alone does not raise UNSAFE.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from analysis.evaluate import CLEARANCE_TOL, SEPARATION_TOL, Approach, RunMetrics
from analysis.runs import DEFAULT_UNCERTAINTY, Reference, load_run


@dataclass(frozen=True)
class Crossing:
    """One limit crossed in one source: two bodies overlapping or an obstacle sphere inside a box or wall.

    `counts` is whether it makes the run unsafe (the judged source, beyond the estimate's uncertainty); `note`
    says why not, when it does not."""

    source: str  # "truth" or "estimate"
    kind: str  # "separation" or "clearance"
    approach: Approach
    value: float  # normalised separation (< 1 overlaps) or clearance in m (< 0 inside)
    counts: bool
    note: str = ""

    def describe(self) -> str:
        a = self.approach
        where = f"{self.source}: {a.what} at t = {a.time:.2f} s{f' ({a.stage})' if a.stage else ''}"
        if self.kind == "separation":
            text = (f"{where}, {a.distance:.3f} m apart (bodies touch at {a.contact:.3f} m along that line; "
                    f"separation {self.value:.2f})")
        else:
            text = f"{where}, obstacle sphere {-a.distance:.3f} m inside"
        return text if self.counts else f"{text} — not counted: {self.note}"


@dataclass(frozen=True)
class Verdict:
    """Safe or not, which source was judged (truth or estimate), with what uncertainty, and every crossing."""

    safe: bool
    judged: str
    uncertainty: float
    crossings: tuple[Crossing, ...]

    def lines(self) -> list[str]:
        """The verdict in words: first line SAFE/UNSAFE and what was judged, then one line per crossing."""
        how = ("on the simulator's true positions" if self.judged == "truth" else
               f"on the logged estimate, allowing {self.uncertainty:.3f} m of estimate error per drone")
        head = f"{'SAFE' if self.safe else 'UNSAFE'} (judged {how})"
        return [head, *(c.describe() for c in self.crossings)]

    def to_json(self) -> dict[str, object]:
        return {"safe": self.safe, "judged": self.judged, "uncertainty": self.uncertainty,
                "crossings": [{"source": c.source, "kind": c.kind, "value": round(c.value, 6), "counts": c.counts,
                               "note": c.note, **c.approach.to_json()} for c in self.crossings]}


def _crossings(source: str, m: RunMetrics, judged: bool, truth: RunMetrics | None = None) -> list[Crossing]:
    """The limits `m` crossed as logged; whether each counts (judged source, beyond the uncertainty). For the
    estimate of a run judged on its `truth`, the note says whether the truth crossed the same limit."""
    out = []
    checks = (("separation", m.separation_crossed, m.closest_pair, m.min_separation,
               m.separation_beyond_uncertainty < 1.0 - SEPARATION_TOL),
              ("clearance", m.clearance_crossed, m.closest_obstacle, m.min_clearance,
               m.min_clearance + m.uncertainty < -CLEARANCE_TOL))
    for kind, crossed, approach, value, beyond in checks:
        if not crossed or approach is None:
            continue
        truth_crossed = truth is not None and (truth.separation_crossed if kind == "separation"
                                               else truth.clearance_crossed)
        note = ("" if judged and beyond else
                f"within the estimate's {m.uncertainty:.3f} m uncertainty" if judged else
                "the verdict is the truth's (above)" if truth_crossed else "the truth did not cross")
        out.append(Crossing(source, kind, approach, value, judged and beyond, note))
    return out


def judge(estimate: RunMetrics, truth: RunMetrics | None) -> Verdict:
    """The verdict from the estimate's metrics (with their uncertainty) and, if logged, the truth's."""
    if truth is not None:
        crossings = _crossings("truth", truth, True) + _crossings("estimate", estimate, False, truth)
        return Verdict(truth.safe, "truth", 0.0, tuple(crossings))
    return Verdict(estimate.safe, "estimate", estimate.uncertainty, tuple(_crossings("estimate", estimate, True)))


@dataclass(frozen=True)
class Judged:
    """A run's figures from its estimate and (simulated) its truth, and the verdict."""

    estimate: RunMetrics
    truth: RunMetrics | None
    verdict: Verdict
    lag_note: str | None = None  # a simulated run flown while its simulator ran behind wall time (`Run.lag_note`)


def judge_run(run_dir: str | Path, reference: Reference | None = None,
              uncertainty: float = DEFAULT_UNCERTAINTY) -> Judged:
    """Evaluate a run folder's estimate (with `uncertainty` m) and truth (when present) and judge it."""
    run = load_run(run_dir)
    estimate = run.evaluate(reference, uncertainty=uncertainty)
    truth = run.evaluate(reference, truth=True) if run.truth else None
    return Judged(estimate, truth, judge(estimate, truth), run.lag_note)
