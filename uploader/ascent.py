"""The take-off's abort contingency (`compiler.phases`), planned and verified at take-off from where the drones
sit and the durations flown, and what an abort before the trajectories flies from it."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from compiler import contingency as planner
from compiler import phases
from compiler.contingency import ContingencyCheck
from compiler.pads import bundle_margin
from core.model import Limits
from formats.contingency import Contingency
from uploader.options import FlightOptions


def limits_of(bundle: object) -> Limits | None:
    """The limits a bundle was compiled to (its manifest's; None for a bundle-like object without them)."""
    limits = getattr(getattr(bundle, "manifest", None), "limits", None)
    return limits if isinstance(limits, Limits) else None


def with_bundle_limits(options: FlightOptions, bundle: object) -> FlightOptions:
    """`options` with the take-off and the moves timed within the bundle's limits (as `compiler.phases` times
    and verifies them)."""
    limits = limits_of(bundle)
    return options if limits is None or options.motion_limits is not None else replace(options, motion_limits=limits)


@dataclass(frozen=True, eq=False)
class AscentPlan:
    """The take-off's verified contingency (its instants s since motors on), its check, and when (s since motors
    on) the drones rest atop their climbs: from `rest_from` until the move to start is sent, planned at
    `move_at`; planned for drones taking off from `pads` (n, 3)."""

    contingency: Contingency
    check: ContingencyCheck
    rest_from: float
    move_at: float
    pads: np.ndarray

    def instant(self, since_motors_on: float, since_move: float | None, lead: float) -> tuple[int, float]:
        """The instant to fly (index) and its clock's origin (s since motors on) for an abort `since_motors_on`
        s after motors on, `since_move` s after the move to start was sent (None: not yet): the plan's clock
        runs from the move as sent; until it is sent the drones rest atop their climbs, whatever the PC's
        lateness."""
        times = self.contingency.times
        origin = 0.0 if since_move is None else since_motors_on - since_move - self.move_at
        u = since_motors_on - origin
        if since_move is None and u + lead > self.move_at:  # late sending the move: still at rest atop the climb
            rest = np.flatnonzero((times >= self.rest_from - 1e-9) & (times <= self.move_at + 1e-9))
            if len(rest):
                return int(rest[-1]), origin
        return min(int(np.searchsorted(times, u + lead - 1e-9)), len(times) - 1), origin


def plan(bundle: object, pads: np.ndarray, t_up: float, t_move: float, settle: float) -> AscentPlan | None:
    """The contingency of every abort instant (s since motors on) of a take-off from `pads` (n, 3) in `t_up` s
    and a move to start in `t_move` s with `settle` s of rest after each, verified with the bundle's bodies,
    limits, scene and margin (None: a bundle-like object without limits)."""
    limits = limits_of(bundle)
    if limits is None:
        return None
    drones = bundle.drones  # type: ignore[attr-defined]
    fleet = planner.for_bundle(drones, limits, getattr(bundle, "scene", None), bundle_margin(bundle))
    starts = np.array([np.asarray(d.start[:3], float) for d in drones])
    out, check, _ = phases.ascent_contingency(fleet, phases.Ascent(np.asarray(pads, float), starts, t_up, t_move,
                                                                  settle))
    return AscentPlan(out, check, t_up, t_up + settle, np.asarray(pads, float))
