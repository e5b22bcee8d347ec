"""Aborts before and after the trajectories, verified like those during them (`compiler.contingency`).

Before them the take-off and the move to start (`Ascent`) are one timeline shared by the swarm, as
`uploader.flight.Flight` flies it from where the drones sit: every drone climbs straight up from its pad to its
start height (the firmware's take-off, rest to rest, all in the same t_up s), rests, moves straight to its start
(go_to, all in t_move s) and rests until the trajectories start. So the trajectories' contingency applies
unchanged on this timeline (s since motors on): an abort flies on to the next instant of the 0.2 s grid, every
drone brakes with go_to onto its own path at τ + T/2, rests, moves at its hold height back above its pad (the
checked move to start walked backwards) and lands straight down onto it (the checked climb reversed). Each instant
is verified at 10 ms with `compiler.contingency`'s checks (separation with the margin, clearance, limits, the brake
50 ms late too) and against any drone lost then, which flies on board what it was last told: its climb and move to
start, then hovers at its start, or, the move never received, hovers atop its climb.

After them an abort lets the landing go on (`Descent`: the move at the goal heights to above the landing spots,
rest, straight down), so the landing is checked the same way, once, and against a drone lost at its goal or
above its landing spot. `checked` gives both for a compile's (or a bundle's) drones on their planned pads;
`uploader.flight.Flight` checks the take-off again with the pads it measured, before any motor spins.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from compiler import contingency
from compiler.contingency import (
    LAND_SPEED,
    MIN_MOTION,
    MOVE_SPEED,
    PEAK_ACCEL,
    PEAK_SPEED,
    SETTLE,
    ContingencyCheck,
    Fleet,
    Lost,
    Unsafe,
)
from core import hlcommander
from core.model import Limits
from core.trajectory import Trajectory
from formats.contingency import Contingency

#: Average climb speed (m/s) of the take-off: `uploader.flight.FlightOptions`'s default.
TAKEOFF_SPEED = 0.4
#: What the checks are called when shown.
ASCENT, LANDING = "take-off and move-to-start abort contingency", "landing after the trajectories"


def motion_time(distance: float, speed: float, min_motion: float, limits: Limits | None) -> float:
    """Seconds of a rest-to-rest motion of the firmware (take-off, go_to) over `distance` m: `speed` m/s on
    average, at least `min_motion` s, and long enough to keep within `limits` (its peak speed is 2.1875 Δ / T,
    its peak acceleration 7.52 Δ / T²; 1 % to spare)."""
    t = max(min_motion, distance / speed)
    if limits is None or distance <= 0:
        return t
    return max(t, 1.01 * PEAK_SPEED * distance / limits.vmax, 1.01 * np.sqrt(PEAK_ACCEL * distance / limits.amax))


@dataclass(frozen=True, eq=False)
class Ascent:
    """The take-off and move to start, s since motors on: from the pads (n, 3) straight up to the start heights
    in `t_up` s, rest `settle` s, straight to the starts (n, 3) in `t_move` s, rest `settle` s (the trajectories
    start then, at `duration`)."""

    pads: np.ndarray
    starts: np.ndarray
    t_up: float
    t_move: float
    settle: float = SETTLE

    @classmethod
    def timed(cls, pads: np.ndarray, starts: np.ndarray, limits: Limits) -> Ascent:
        """Timed as `Flight` times it by default (`FlightOptions.climb_time`, `move_time`) within `limits`."""
        pads, starts = np.asarray(pads, float), np.asarray(starts, float)
        climb = float(np.max(starts[:, 2] - pads[:, 2]))
        reach = float(np.max(np.linalg.norm(starts[:, :2] - pads[:, :2], axis=1)))
        return cls(pads, starts, motion_time(climb, TAKEOFF_SPEED, MIN_MOTION, limits),
                   motion_time(reach, MOVE_SPEED, MIN_MOTION, limits))

    @property
    def duration(self) -> float:
        return self.t_up + self.settle + self.t_move + self.settle

    def trajectories(self, climb_only: bool = False) -> tuple[Trajectory, ...]:
        """Each drone's set-points as the firmware plans them (held after the end); `climb_only`: the move to
        start never received."""
        zero = np.zeros(3)
        out = []
        for pad, start in zip(np.asarray(self.pads, float), np.asarray(self.starts, float), strict=True):
            top = np.array([pad[0], pad[1], start[2]])
            pieces = [hlcommander.vertical(pad, 0.0, float(top[2]), 0.0, False, self.t_up), _rest(top, self.settle)]
            durations = [self.t_up, self.settle]
            if not climb_only:
                pieces += [hlcommander.go_to(top, zero, zero, 0.0, 0.0, start, 0.0, self.t_move),
                           _rest(start, self.settle)]
                durations += [self.t_move, self.settle]
            out.append(Trajectory(np.stack(pieces), np.array(durations)))
        return tuple(out)


def ascent_contingency(fleet: Fleet, ascent: Ascent) -> tuple[Contingency, ContingencyCheck, tuple[Unsafe, ...]]:
    """The verified contingency of every abort instant of `ascent` (its times s since motors on) for the drones
    of `fleet` (their bodies, limits, scene and margin), its check (instants shown as s since the synchronised
    start, negative) and the instants left out, with why (`compiler.contingency.plan`)."""
    pre = replace(fleet, trajectories=ascent.trajectories())
    lost = (Lost(pre, "flying on to its start and hovering there"),
            Lost(replace(fleet, trajectories=ascent.trajectories(climb_only=True)), "hovering atop its climb"))
    pads = np.asarray(ascent.pads, float)
    plan, rejected, measured = contingency.plan(pre, spots=lambda hold: pads, lost=lost)
    checked = contingency.check(pre, plan, measured, lost, shift=ascent.duration)
    return plan, replace(checked, label=ASCENT, lost_where="climbing or moving on"), rejected


def landing_check(fleet: Fleet, landings: np.ndarray) -> ContingencyCheck:
    """The landing after the trajectories (an abort then lets it go on) timed as `Flight` times it by default,
    checked like a contingency: onto `landings` (n, 3), against a drone lost at its goal or above its spot."""
    goals = fleet.state(fleet.duration)[0]
    landings = np.asarray(landings, float)
    reach = float(np.max(np.linalg.norm(landings[:, :2] - goals[:, :2], axis=1)))
    move = motion_time(reach, MOVE_SPEED, MIN_MOTION, fleet.limits) if reach > 1e-4 else 0.0
    land = max(MIN_MOTION, float(goals[:, 2].max()) / LAND_SPEED)
    over = np.column_stack([landings[:, :2], goals[:, 2]])
    lost = (*contingency.at_goal(fleet), Lost(replace(fleet, trajectories=_still(over)), "hovering above its spot"))
    return replace(contingency.check_landing(fleet, landings, move, land, lost, LANDING),
                   lost_where="at its goal or above its spot")


def checked(fleet: Fleet, pads: np.ndarray, landings: np.ndarray, names: Sequence[str], allow_unsafe: bool = False
            ) -> tuple[ContingencyCheck, ContingencyCheck]:
    """The take-off's contingency and the landing checked for drones on `pads` (n, 3) landing on `landings`;
    InfeasibleError naming the instant and the pair unless `allow_unsafe`."""
    _, ascent, rejected = ascent_contingency(fleet, Ascent.timed(pads, fleet.state(0.0)[0], fleet.limits))
    landing = landing_check(fleet, landings)
    if not allow_unsafe and not ascent.ok:
        contingency.refuse(ascent, rejected, names)
    if not allow_unsafe and not landing.ok:
        contingency.refuse(landing, (), names)
    return ascent, landing


def _rest(at: np.ndarray, duration: float) -> np.ndarray:
    """The piece (4, 8) of a drone resting at `at`."""
    zero = np.zeros(3)
    return hlcommander.go_to(at, zero, zero, 0.0, 0.0, at, 0.0, duration)


def _still(points: np.ndarray) -> tuple[Trajectory, ...]:
    """Drones hovering at `points` (n, 3)."""
    return tuple(Trajectory(_rest(p, 1.0)[None], np.array([1.0])) for p in np.asarray(points, float))
