"""The in-flight monitor as pure functions: what is seen of each drone now (`Look`) → the reason each one must make
the swarm abort (link lost, silent, battery, tracking error, motion capture lost, geofence), or none. No I/O:
`Flight` gathers the looks from the links and acts on the reasons (`uploader.faults`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from uploader import geofence, preflight
from uploader.bundlelike import DroneLike


@dataclass(frozen=True)
class Look:
    """One drone as seen now: its link's loss (None: up), its latest state (PC time of the sample, (≥3,) state with
    the position first), its battery (V, NaN unknown), how long it has been silent (s), where it should be (3,)
    and what the motion capture says of it (None: nothing wrong or none)."""

    name: str
    lost: str | None
    t: float
    state: np.ndarray
    battery: float
    silent_for: float
    planned: np.ndarray
    mocap: str | None = None


def planned_at(plan: DroneLike, t_sample: float, began: float, duration: float) -> np.ndarray:
    """(3,) where the drone's trajectory has it at PC time `t_sample` for a trajectory started at `began` (clamped
    to [0, duration]): the sample's instant into the drone's own trajectory."""
    tau = min(max(t_sample - began, 0.0), duration)
    return np.asarray(plan.trajectory.eval(tau))[..., :3].reshape(3)


def battery(health: np.ndarray) -> float:
    """The latest battery voltage of a health log (NaN when nothing arrived yet)."""
    return float(health[-1, 3]) if len(health) else float("nan")


def reasons(looks: Sequence[Look], limits: preflight.PreflightLimits, fence: geofence.Fence,
            plan: geofence.PhasePlan, already: Mapping[str, str] | None = None) -> dict[str, str]:
    """The reason each drone fails now, one per drone: `already` (e.g. a start not confirmed) first, then the link,
    the flight checks (`preflight.flight_problem`), the motion capture, the geofence of the phase flown."""
    out = dict(already or {})
    for look in looks:
        if look.name in out:
            continue
        if look.lost:
            out[look.name] = f"link lost: {look.lost}"
            continue
        problem = preflight.flight_problem(look.state, look.planned, look.battery, look.silent_for, limits)
        if problem is None:
            problem = look.mocap
        if problem is not None:
            out[look.name] = problem
    positions = np.array([np.asarray(look.state[:3], float) for look in looks]).reshape(-1, 3)
    for i, why in geofence.breaches(positions, fence, plan).items():
        out.setdefault(looks[i].name, why)
    return out
