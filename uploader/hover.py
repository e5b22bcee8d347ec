"""The hover test a lab runs before a flight day (`mapfly hover`): every drone takes off straight up from where it
sits, hovers at one height, lands; the figure is each drone's hover error.

It is a `Flight` of a plan whose trajectories hold each drone above where it sits (one constant poly4d piece), so
every check and abort of a real flight applies: estimate, battery, the columns of any two drones kept apart
(`compiler.verticals`), tracking, silence, motion capture. Where each drone sits is read first (`read_status`),
unless the lab's crazyflies.yaml gives it.
"""

from __future__ import annotations

import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from compiler.pads import GivenPads
from compiler.verticals import stage_separation
from core.model import CRAZYFLIE_BODY
from core.trajectory import Trajectory
from uploader.crazyflies import FirmwareParam
from uploader.errors import PreflightError
from uploader.flight import Flight, FlightOptions, Observer, RunResult
from uploader.mocap import MocapStream
from uploader.run import sequence
from uploader.runlog import RunFolder
from uploader.status import read_status


@dataclass(frozen=True, eq=False)
class HoverDrone:
    """One drone of a hover plan (what `uploader.flight.DroneLike` needs)."""

    name: str
    start: np.ndarray
    goal: np.ndarray
    trajectory: Trajectory
    body_radii: np.ndarray = field(default_factory=lambda: np.asarray(CRAZYFLIE_BODY.radii, float))
    obstacle_radius: float = 0.15
    format: str = "poly4d"

    @property
    def n_pieces(self) -> int:
        return len(self.trajectory.durations)

    @property
    def data(self) -> bytes:
        return self.trajectory.poly4d_bytes()


@dataclass(frozen=True, eq=False)
class HoverPlan:
    """Drones holding above where they sit for `duration` s."""

    drones: tuple[HoverDrone, ...]
    duration: float
    scene: None = None


@dataclass(frozen=True)
class HoverResult:
    """The flight's result and, per drone that hovered, its hover error: mean and largest distance (m) of its
    estimate from its hover point over the hover."""

    run: RunResult
    mean_error: dict[str, float]
    max_error: dict[str, float]
    points: dict[str, np.ndarray]


def hover_plan(names: Sequence[str], positions: np.ndarray, height: float, duration: float) -> HoverPlan:
    """Each drone at (x, y) of `positions` (n, 3), held at `height` m for `duration` s."""
    drones = []
    for name, p in zip(names, np.asarray(positions, float), strict=True):
        point = np.array([p[0], p[1], height])
        coeffs = np.zeros((1, 4, 8))
        coeffs[0, :3, 0] = point
        drones.append(HoverDrone(name, point, point, Trajectory(coeffs, np.array([duration]))))
    return HoverPlan(tuple(drones), duration)


def hover(uris: Mapping[str, str], height: float, duration: float, options: FlightOptions | None = None, *,
          pads: np.ndarray | None = None, run_dir: str | Path | None = None, observer: Observer | None = None,
          mocap: MocapStream | None = None, params: Mapping[str, Sequence[FirmwareParam]] | None = None
          ) -> HoverResult:
    """Hover every drone of `uris` (name → URI) at `height` m for `duration` s from where it sits (`pads` (n, 3)
    in `uris` order, else each drone's estimate); the run folder (`run_dir`, else a temporary one) keeps the
    logs. A drone that does not answer refuses the whole test (PreflightError), before anything takes off."""
    names = list(uris)
    if pads is None:
        statuses = read_status([uris[n] for n in names], listen=0.6)
        missing = {n: s.error or "no position estimate" for n, s in zip(names, statuses, strict=True)
                   if s.error is not None or s.position is None}
        if missing:
            raise PreflightError(missing)
        pads = np.array([s.position for s in statuses], float)
        pads[:, 2] = 0.0
    plan = hover_plan(names, pads, height, duration)
    radii = np.array([d.body_radii for d in plan.drones])
    _, clash = stage_separation(np.asarray(pads, float)[None], np.array([d.start for d in plan.drones])[None], radii)
    if clash is not None:  # two columns overlap: they would touch climbing, hovering or landing
        a, b = names[clash.a], names[clash.b]
        gap = float(np.linalg.norm(pads[clash.a][:2] - pads[clash.b][:2]))
        why = (f"take-off not safe: drones {a} and {b} sit {gap:.2f} m apart, their columns overlap (separation "
               f"{clash.separation:.2f}, 1 = touching); move them apart")
        raise PreflightError({a: why, b: why})
    root = Path(run_dir) if run_dir is not None else Path(tempfile.mkdtemp(prefix="mapfly-hover-"))
    root.mkdir(parents=True, exist_ok=True)
    run = RunFolder(root)
    flight = Flight(plan, dict(uris), options or FlightOptions(), observer=observer, run=run, mocap=mocap,
                    pads=GivenPads.at(names, pads), params=params)
    result = sequence(flight)
    mean, largest, points = {}, {}, {}
    for d in plan.drones:
        log = root / f"{d.name}.csv"
        points[d.name] = d.start
        if not log.exists():
            continue
        rows = np.array([ln.split(",") for ln in log.read_text().splitlines()[1:]], dtype=float).reshape(-1, 7)
        during = rows[(rows[:, 0] >= 0) & (rows[:, 0] <= duration)]
        if len(during):
            err = np.linalg.norm(during[:, 1:4] - d.start, axis=1)
            mean[d.name], largest[d.name] = float(err.mean()), float(err.max())
    return HoverResult(result, mean, largest, points)
