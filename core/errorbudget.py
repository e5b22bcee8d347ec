"""The error budget: how many metres of margin each positioning system needs, phase by phase, and why.

A drone flies where its estimate says it is, so the margin kept beyond every envelope and obstacle radius must
cover what the estimate gets wrong (the positioning error, per phase of the flight), what the start skew costs
two drones moving apart or together, and the controller's lag behind the set-point where the trajectory
accelerates. Every figure below is a high percentile measured on the fast-forward simulator by
`benchmarks/error_budget.py` (benchmarks/results/error_budget.txt), whose printed means are checked there against
the published figures (motion capture: Crazyswarm, Preiss et al. 2017; Loco: the seed's flights); the skew
allowance comes from benchmarks/results/start_skew.txt. A pair's margin covers both drones' errors: independent
errors of one drone's percentile e put the pair's relative error at √2·e; an obstacle sees one drone's error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum


class Positioning(StrEnum):
    """The positioning system a lab flies with (the scene's `localisation:`)."""

    MOCAP = "mocap"
    LIGHTHOUSE = "lighthouse"
    LPS_TWR = "lps-twr"
    LPS_TDOA = "lps-tdoa"


#: What a scene that names no system flies with (a motion-capture lab, as the demo and the aviary scenes).
DEFAULT_POSITIONING = Positioning.MOCAP
SYSTEMS = tuple(p.value for p in Positioning)
#: The phases of a flight each system's error is budgeted for, in flight order.
PHASES = ("pad", "take-off", "move to start", "trajectory", "landing")
#: Human names for messages.
LABELS = {Positioning.MOCAP: "motion capture", Positioning.LIGHTHOUSE: "Lighthouse",
          Positioning.LPS_TWR: "Loco TWR", Positioning.LPS_TDOA: "Loco TDoA"}


@dataclass(frozen=True)
class Figure:
    """One budgeted figure (m, or s² for a lag coefficient) and the one line saying where it comes from."""

    value: float
    source: str


_SRC = "benchmarks/results/error_budget.txt"


def _row(pad: float, take_off: float, move: float, trajectory: float, landing: float, what: str
         ) -> dict[str, Figure]:
    values = (pad, take_off, move, trajectory, landing)
    return {p: Figure(v, f"{_SRC}: {what} {p}, p99 |true − estimated position|") for p, v in zip(PHASES, values,
                                                                                               strict=True)}


#: p99 of |true − estimated position| (m) per system and phase: fast-forward simulator, three scenes × three seeds,
#: every drone's 100 Hz samples pooled.
ERROR: dict[Positioning, dict[str, Figure]] = {
    Positioning.MOCAP: _row(0.0033, 0.0331, 0.0031, 0.0187, 0.0228, "mocap"),
    Positioning.LIGHTHOUSE: _row(0.0326, 0.0361, 0.0367, 0.0369, 0.0323, "lighthouse"),
    Positioning.LPS_TWR: _row(0.0957, 0.1253, 0.2032, 0.1382, 0.1058, "lps-twr"),
    Positioning.LPS_TDOA: _row(0.2467, 0.2360, 0.1905, 0.2033, 0.2178, "lps-tdoa"),
}
#: m of controller lag per m/s² of commanded acceleration: the controller's, so measured with motion capture (the
#: estimate nearly the truth); p99 of |estimate − set-point| beyond its noise floor per m/s² on the trajectories.
LAG = Figure(0.0169, f"{_SRC}: mocap controller lag p99 per m/s²")
#: The start skew the budget allows (s); a flight whose measured skew is larger flew beyond its budget.
SKEW = Figure(0.010, "benchmarks/results/start_skew.txt: 8 drones p90 1.6–7.8 ms, 20 drones sequential p90 12 ms")


@dataclass(frozen=True)
class Line:
    """One line of a budget: the phase, what it covers, metres, and the source of its figure."""

    phase: str
    what: str
    metres: float
    source: str


@dataclass(frozen=True)
class Budget:
    """The margin (m) system `system` needs in each phase for a flight of relative speed `speed` (m/s between
    two drones) and acceleration `accel` (m/s²): `lines` itemise it, `phases` total each phase; `total` is the
    largest, rounded up to the millimetre."""

    system: Positioning
    speed: float
    accel: float
    lines: tuple[Line, ...]
    phases: dict[str, float]

    @property
    def total(self) -> float:
        return math.ceil(max(self.phases.values()) * 1000 - 1e-6) / 1000

    @property
    def worst(self) -> str:
        """The phase that sets the total."""
        return max(self.phases, key=lambda p: self.phases[p])

    @property
    def label(self) -> str:
        return LABELS[self.system]

    def pair(self, phase: str) -> float:
        """A pair's positioning error (m) in `phase`: √2 × one drone's p99, without the trajectory's skew and lag."""
        return math.sqrt(2) * ERROR[self.system][phase].value

    def describe(self) -> list[str]:
        """The budget line by line, each with its source, then the phases' totals."""
        out = [f"{ln.phase:<14} {ln.what:<58} {ln.metres * 100:5.2f} cm   ({ln.source})" for ln in self.lines]
        out.append("per phase: " + ", ".join(f"{p} {v * 100:.2f} cm" for p, v in self.phases.items())
                   + f"; budget {self.total * 100:.1f} cm (set by {self.worst})")
        return out


def budget(system: Positioning | str, speed: float, accel: float) -> Budget:
    """The error budget of `system` for a flight whose pairs close or open at up to `speed` m/s and whose drones
    accelerate at up to `accel` m/s². Each phase needs the pair's positioning error (√2 × one drone's p99); the
    trajectory adds the skew's cost (SKEW × speed) and both drones' controller lag (√2 × LAG × accel), the
    independent terms summed in quadrature (root sum of squares)."""
    system = Positioning(system)
    if not (math.isfinite(speed) and speed >= 0 and math.isfinite(accel) and accel >= 0):
        raise ValueError(f"budget: expected speed and accel ≥ 0, got {speed}, {accel}")
    lines, phases = [], {}
    for phase in PHASES:
        e = ERROR[system][phase]
        pair = math.sqrt(2) * e.value
        lines.append(Line(phase, f"{LABELS[system]} error of a pair (√2 × {e.value * 100:.2f} cm)", pair, e.source))
        terms = [pair]
        if phase == "trajectory":
            skew, lag = SKEW.value * speed, math.sqrt(2) * LAG.value * accel
            lines.append(Line(phase, f"start skew {SKEW.value * 1000:g} ms at {speed:.2f} m/s relative", skew,
                              SKEW.source))
            lines.append(Line(phase, f"controller lag of a pair at {accel:.2f} m/s² (√2 × {LAG.value:g} s² × a)",
                              lag, LAG.source))
            terms += [skew, lag]
        phases[phase] = math.sqrt(sum(t * t for t in terms))
    return Budget(system, speed, accel, tuple(lines), phases)


def default_margin(system: Positioning | str, vmax: float, amax: float) -> float:
    """The margin (m) a flight within the limits needs: its budget with two drones head-on at `vmax` each and
    accelerating at `amax`, an upper bound on what any compiled flight of those limits needs."""
    return budget(system, 2 * vmax, amax).total
