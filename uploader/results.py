"""What a run reports: each drone's `Outcome`, the `Stage` a run ended in, the start skew's source, and the
`DroneResult`/`RunResult` records `mapfly go --json` and run.json serialise (every enum a str: its value)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np


class Outcome(StrEnum):
    """What happened to one drone, in RunResult and run.json (a str: serialised as its value)."""

    OK = "ok"
    DRY_RUN = "dry-run"
    REFUSED = "refused"
    FAILED = "failed"
    LANDED = "landed early"
    INTERRUPTED = "interrupted"
    PENDING = "pending"  # in the run.json written while the run is under way
    NOT_DOWN = "not confirmed down"  # whatever else happened: it may still be flying (DroneResult.ending)
    STOPPED = "stopped in the air"  # the operator's emergency stop cut its motors above the floor


#: the short names the flight code uses
OK, DRY_RUN, REFUSED, FAILED, LANDED, INTERRUPTED, PENDING, NOT_DOWN, STOPPED = Outcome


class Stage(StrEnum):
    """Where a run ended (RUNNING: the run.json written while it is under way)."""

    DONE = "done"
    PREFLIGHT = "preflight"
    FLIGHT = "flight"
    INTERRUPTED = "interrupted"
    RUNNING = "running"


class SkewSource(StrEnum):
    """What the start skew was measured from: the drones' reported start instants, their set-points, or the PC's
    send times (until the drones' instants are known)."""

    DRONE = "drone"
    SETPOINT = "setpoint"
    SEND = "send"

@dataclass(frozen=True)
class DroneResult:
    """What happened to one drone: outcome (ok, dry-run, refused, failed, landed early, interrupted) and why."""

    name: str
    uri: str
    outcome: Outcome
    reason: str | None = None
    log: str | None = None
    pad: tuple[float, float, float] | None = None  # where it sat before take-off (measured at the preflight)
    landing: tuple[float, float, float] | None = None  # the landing spot it was given
    #: how it ended if it took off (uploader.endings): landed, not confirmed down (where, when) or stopped in the air
    ending: str | None = None


@dataclass(frozen=True)
class RunResult:
    """The outcome of a run; `stage` says where it ended: done, preflight, flight or interrupted."""

    ok: bool
    stage: Stage
    reason: str | None
    drones: tuple[DroneResult, ...]
    start_skew_ms: float | None = None
    skew_source: SkewSource | None = None
    started_at: float | None = None
    run_dir: str | None = None
    aborted_at: float | None = None  # s since the planned synchronised start when a failure or Ctrl-C cut the flight
    #: when each stage of the flight began (take-off, move to start, trajectory, …, down), s since that start
    timeline: Mapping[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The `mapfly go --json` record."""
        return {"ok": self.ok, "run_dir": self.run_dir, "start_skew_ms": self.start_skew_ms,
                "skew_source": self.skew_source, "reason": self.reason,
                "drones": [{"name": d.name, "uri": d.uri, "outcome": d.outcome, "reason": d.reason,
                            "ending": d.ending} for d in self.drones],
                "not_confirmed_down": self.not_down}

    @property
    def not_down(self) -> list[str]:
        """The drones that took off and are not confirmed down (they may still be flying)."""
        return [d.name for d in self.drones if d.outcome == NOT_DOWN]




def joined(*parts: str | None) -> str | None:
    """The parts given, joined by "; " (None when there are none)."""
    return "; ".join(p for p in parts if p) or None


def xyz(p: np.ndarray) -> tuple[float, float, float] | None:
    """A position for run.json (mm), or None when unknown."""
    x, y, z = (round(float(v), 3) for v in p[:3])
    return (x, y, z) if np.all(np.isfinite([x, y, z])) else None
