"""A bundle flown in the fast-forward simulator (no UDP, no cflib) on `Flight`'s plan, recorded as a run folder.

The drones sit on their pads (`compiler.pads`, as `mapfly go --sim` places them), climb, move to their starts,
start together, fly the bundle, move above their landing spots and land: the commands of the plan `Flight` flies
(`uploader.timeline`), built by the same function from the same `FlightOptions`; the run folder has the same
run.json, bundle copy, estimate logs (at the log rate) and truth/ that a simulated `fly` writes, so `analysis`
judges both alike. Benchmarks fly it to compare methods many times faster than real time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from compiler.pads import bundle_pads
from core.trajectory import TrajectoryFormat
from formats.bundle import Bundle
from sim.commands import Command, DefineTrajectory, TrajectoryKind
from sim.fastforward import FlownStates
from sim.fastforward import fly as fly_fast_forward
from sim.localisation import box_anchors
from uploader import ascent
from uploader.endings import LANDED_Z
from uploader.options import FlightOptions
from uploader.results import FAILED, INTERRUPTED, OK, DroneResult, RunResult, SkewSource, Stage
from uploader.run import record
from uploader.runlog import TRUTH_DIR, RunFolder
from uploader.stages import TAKE_OFF, TRAJECTORY, FlightStage
from uploader.timeline import FlightPlan, abort_plan, ascent_times, plan_flight

#: The URI a fast-forward drone is recorded with in run.json.
URI = "sim://fast-forward"


@dataclass(frozen=True)
class Timeline:
    """Per drone (bundle order) the commands that fly it, and the moments (s since motors on) that matter: `t0`
    the synchronised trajectory start and `end` when every drone is down with its motors cut; `stages` says when
    each stage begins, s since t0 (run.json's timeline, as `Flight` records it); `plan` is the flight planned
    (`uploader.timeline`), stage by stage."""

    commands: tuple[tuple[Command, ...], ...]
    t0: float
    end: float
    stages: dict[FlightStage, float]
    plan: FlightPlan


def timeline(bundle: Bundle, options: FlightOptions, pads: np.ndarray, landings: np.ndarray,
             abort_at: float | None = None) -> Timeline:
    """`Flight`'s whole sequence (`uploader.timeline.plan_flight`) as timed commands, the trajectories defined at
    motors on. With `abort_at` (s since t0) the flight is aborted then, as `Flight.abort` does it
    (`uploader.timeline.abort_plan`: before the trajectories the take-off's contingency, `uploader.ascent`),
    unless its landing began. The take-off and the moves keep within the bundle's limits, as `Flight` times them."""
    options = ascent.with_bundle_limits(options, bundle)
    starts = np.array([d.start for d in bundle.drones], dtype=float)
    goals = np.array([d.goal for d in bundle.drones], dtype=float)
    times = ascent_times(pads, starts, options)
    plan = plan_flight(pads, starts, goals, landings, float(bundle.duration), options, times)
    trajectory = plan.step(TRAJECTORY)
    if abort_at is not None and trajectory is not None and plan.t0 + abort_at < trajectory.until:
        climb = ascent.plan(bundle, pads, *times, options.settle) if abort_at < 0 else None
        plan = abort_plan(plan, bundle.manifest.contingency, abort_at, pads, starts, options,
                          None if climb is None else climb.contingency)
    commands = plan.commands()
    for i, (d, own) in enumerate(zip(bundle.drones, commands, strict=True)):
        kind = TrajectoryKind.COMPRESSED if d.format is TrajectoryFormat.COMPRESSED else TrajectoryKind.POLY4D
        own.insert(_sent_by(plan, i, 0.0), DefineTrajectory(0.0, options.trajectory_id, 0, d.n_pieces, kind, d.data))
    return Timeline(tuple(tuple(c) for c in commands), plan.t0, plan.end, plan.stages(), plan)


def _sent_by(plan: FlightPlan, drone: int, t: float) -> int:
    """How many of the drone's commands the take-off step sends by `t` s (where the trajectory's definition goes)."""
    first = plan.steps[0]
    return sum(c.t <= t for c in first.commands[drone]) if first.stage is TAKE_OFF else 0


def fly_bundle(bundle: Bundle, options: FlightOptions | None = None, *, run_dir: str | Path | None = None,
               localisation: str | None = None, noise: float | None = None, seed: int = 0,
               abort_at: float | None = None) -> tuple[RunResult, FlownStates, Timeline]:
    """Fly `bundle` in fast-forward and write its run folder (default runs/<UTC timestamp>/); returns the run's
    result (a drone not down at the end failed), the simulator's states and the timeline flown; `localisation`
    defaults to the system the bundle was compiled for. `abort_at` (s
    since the synchronised start) aborts the flight then, as Ctrl-C does (stage interrupted, drones down
    interrupted)."""
    options = ascent.with_bundle_limits(options or FlightOptions(), bundle)
    pads = bundle_pads(bundle)
    plan = timeline(bundle, options, pads.pads, pads.landings, abort_at)
    aborted = abort_at is not None and plan.t0 + abort_at < plan.end  # before the motors are off
    extra: dict[str, object] = {"localisation": localisation or str(bundle.manifest.localisation)}
    if bundle.scene is not None:  # Loco anchors in the corners of the flight space, as `mapfly go --sim` has them
        extra["anchors"] = box_anchors(bundle.scene.arena.lo, bundle.scene.arena.hi)
    states = fly_fast_forward(plan.commands, pads.pads, noise=noise, seed=seed, duration=plan.end, **extra)  # type: ignore[arg-type]
    run = RunFolder.create(run_dir, bundle.path)
    t = states.t - plan.t0
    every = max(1, round(1.0 / (options.log_rate * float(states.t[1] - states.t[0]))))  # the log rate's samples
    drones = []
    for i, d in enumerate(bundle.drones):
        log = run.log_name(d.name)
        run.write_states(log, t[::every], states.est_pos[i, ::every], states.est_vel[i, ::every])
        run.write_states(Path(TRUTH_DIR) / log, t, states.pos[i], states.vel[i])
        z = float(states.pos[i, -1, 2])
        down = z < LANDED_Z and not states.motors_on[i, -1]
        why = None if down else f"did not land (z = {z:.2f} m)"
        outcome = (INTERRUPTED if aborted else OK) if down else FAILED
        drones.append(DroneResult(d.name, URI, outcome, why, log, _xyz(pads.pads[i]), _xyz(pads.landings[i])))
    landed = all(d.outcome != FAILED for d in drones)
    stage = (Stage.INTERRUPTED if aborted else Stage.DONE) if landed else Stage.FLIGHT
    reason = None if stage is Stage.DONE else "interrupted: every drone was landed" if landed else \
        "a drone did not land"
    result = RunResult(ok=stage is Stage.DONE, stage=stage, reason=reason, drones=tuple(drones), start_skew_ms=0.0,
                       skew_source=SkewSource.DRONE, started_at=time.time(), run_dir=str(run.path),
                       aborted_at=abort_at if aborted else None, timeline=plan.stages)
    record(run, bundle, result)
    return result, states, plan


def _xyz(p: np.ndarray) -> tuple[float, float, float]:
    """A pad for run.json (mm)."""
    x, y, z = (round(float(v), 3) for v in p[:3])
    return x, y, z
