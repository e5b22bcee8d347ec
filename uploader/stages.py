"""The stages of a flight (`FlightStage`) and its progress through them: when each began, the planned synchronised
start T0, and the motion planned for the stage flown now (what the geofence watches it against).

A stage's value is the key run.json's timeline has always used (and `analysis` reads back), so old runs read as
new ones. The stages' timed commands are planned in `uploader.timeline`."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from enum import StrEnum

from core.errors import InputError
from uploader import geofence


class FlightStage(StrEnum):
    """A stage of a flight, in the order they can come (RunResult.timeline; `analysis` names moments by them)."""

    TAKE_OFF = "take-off"
    MOVE_TO_START = "move to start"
    TRAJECTORY = "trajectory"
    TO_LANDING_SPOTS = "move to the landing spots"
    BACK_ABOVE_PADS = "move back above the pads"
    LANDING = "landing"
    DOWN = "down"

    @classmethod
    def read(cls, name: str, where: str | None = None) -> FlightStage:
        """The stage a timeline key names (InputError naming `where` for a key no flight writes)."""
        try:
            return cls(name)
        except ValueError:
            known = ", ".join(repr(s.value) for s in cls)
            raise InputError(f"timeline: unknown stage {name!r} (expected one of {known})", where) from None


#: the short names the flight code uses
TAKE_OFF, MOVE_TO_START, TRAJECTORY = FlightStage.TAKE_OFF, FlightStage.MOVE_TO_START, FlightStage.TRAJECTORY
TO_LANDING_SPOTS, BACK_ABOVE_PADS = FlightStage.TO_LANDING_SPOTS, FlightStage.BACK_ABOVE_PADS
LANDING, DOWN = FlightStage.LANDING, FlightStage.DOWN


@dataclass
class Progress:
    """Where a flight is in its timeline: `began` maps each stage begun to when (PC monotonic s, its first time),
    `t0` is the planned synchronised start (set at take-off) and `plan` the motion of the stage flown now."""

    t0: float | None = None
    began: dict[FlightStage, float] = field(default_factory=dict)
    plan: geofence.PhasePlan = field(default_factory=lambda: geofence.PhasePlan(TAKE_OFF))

    def mark(self, stage: FlightStage, at: float | None = None) -> None:
        """Note when a stage began (its first time only)."""
        self.began.setdefault(stage, time.monotonic() if at is None else at)

    def enter(self, plan: geofence.PhasePlan, at: float | None = None) -> None:
        """Begin the stage `plan` names (now, or at `at`), watched against its planned motion from now on."""
        self.mark(FlightStage(plan.name), at)
        self.plan = plan

    def since_t0(self) -> dict[FlightStage, float]:
        """When each stage began, s since T0 (run.json's timeline; empty before take-off)."""
        t0 = self.t0
        return {} if t0 is None else {k: round(v - t0, 4) for k, v in self.began.items()}
