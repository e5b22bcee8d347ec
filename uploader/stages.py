"""The stages of a flight and its progress through them: when each began, the planned synchronised start T0, and
the motion planned for the stage flown now (what the geofence watches it against)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from uploader import geofence

#: The stages of a flight in the order they can come (RunResult.timeline; `analysis` names moments by them).
TAKE_OFF, MOVE_TO_START, TRAJECTORY = "take-off", "move to start", "trajectory"
TO_LANDING_SPOTS, BACK_ABOVE_PADS, LANDING, DOWN = ("move to the landing spots", "move back above the pads",
                                                    "landing", "down")


@dataclass
class Progress:
    """Where a flight is in its timeline: `began` maps each stage begun to when (PC monotonic s, its first time),
    `t0` is the planned synchronised start (set at take-off) and `plan` the motion of the stage flown now."""

    t0: float | None = None
    began: dict[str, float] = field(default_factory=dict)
    plan: geofence.PhasePlan = field(default_factory=lambda: geofence.PhasePlan(TAKE_OFF))

    def mark(self, stage: str, at: float | None = None) -> None:
        """Note when a stage began (its first time only)."""
        self.began.setdefault(stage, time.monotonic() if at is None else at)

    def enter(self, plan: geofence.PhasePlan, at: float | None = None) -> None:
        """Begin the stage `plan` names (now, or at `at`), watched against its planned motion from now on."""
        self.mark(plan.name, at)
        self.plan = plan

    def since_t0(self) -> dict[str, float]:
        """When each stage began, s since T0 (run.json's timeline; empty before take-off)."""
        t0 = self.t0
        return {} if t0 is None else {k: round(v - t0, 4) for k, v in self.began.items()}
