"""A bundle flown in the fast-forward simulator (no UDP, no cflib) on `Flight`'s timeline, recorded as a run folder.

The drones sit on their pads (`uploader.pads`, as `mapfly go --sim` places them), climb, move to their starts,
start together, fly the bundle, move above their landing spots and land, with every duration from the same
`FlightOptions` methods `Flight` uses; the run folder has the same run.json, bundle copy, estimate logs (at the
log rate) and truth/ that a simulated `fly` writes, so `analysis` judges both alike. Benchmarks fly it to compare
methods many times faster than real time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.trajectory import TrajectoryFormat
from formats.bundle import Bundle
from sim.commands import Command, DefineTrajectory, GoTo, Land, StartTrajectory, Stop, Takeoff, TrajectoryKind
from sim.fastforward import FlownStates
from sim.fastforward import fly as fly_fast_forward
from sim.localisation import box_anchors
from uploader import contingency
from uploader.endings import LANDED_Z
from uploader.options import FlightOptions
from uploader.pads import bundle_pads
from uploader.results import FAILED, INTERRUPTED, OK, DroneResult, RunResult, SkewSource, Stage
from uploader.run import record
from uploader.runlog import TRUTH_DIR, RunFolder
from uploader.stages import DOWN, LANDING, MOVE_TO_START, TAKE_OFF, TO_LANDING_SPOTS, TRAJECTORY

#: The URI a fast-forward drone is recorded with in run.json.
URI = "sim://fast-forward"


@dataclass(frozen=True)
class Timeline:
    """Per drone (bundle order) the commands that fly it, and the moments (s since motors on) that matter: `t0`
    the synchronised trajectory start and `end` when every drone is down with its motors cut; `stages` says when
    each stage begins, s since t0 (run.json's timeline, as `Flight` records it)."""

    commands: tuple[tuple[Command, ...], ...]
    t0: float
    end: float
    stages: dict[str, float] = field(default_factory=dict)


def takeoff(starts: np.ndarray, pads: np.ndarray, options: FlightOptions
            ) -> tuple[list[list[Command]], float, dict[str, float]]:
    """`Flight.takeoff` and `move_to_start` as timed commands for drones on `pads` (n, 3) with `starts` (n, 3): climb
    above the pad to the start height, move to the start, rest. Returns them, t0 (the synchronised start) and when
    take-off, the move to start and the trajectory begin (s since t0, run.json's timeline)."""
    t_up = options.climb_time(float(np.max(starts[:, 2] - pads[:, 2])))
    t_move = options.move_time(float(np.max(np.linalg.norm(starts[:, :2] - pads[:, :2], axis=1))))
    up_end = t_up + options.settle
    commands: list[list[Command]] = [
        [Takeoff(0.0, float(p[2]), t_up), GoTo(up_end, float(p[0]), float(p[1]), float(p[2]), 0.0, t_move)]
        for p in starts]
    t0 = up_end + t_move + options.settle
    return commands, t0, {TAKE_OFF: -t0, MOVE_TO_START: round(up_end - t0, 4), TRAJECTORY: 0.0}


def landing(goals: np.ndarray, landings: np.ndarray, options: FlightOptions, flown: float
            ) -> tuple[list[list[Command]], float, dict[str, float]]:
    """`Flight.land` as timed commands from `flown` (s): drones whose landing spot (n, 3) is not below their goal
    (n, 3) move above it at the goal height, then all land and rest, the motors cut once down. Returns them,
    when the last motor is cut, and when each stage begins (s, same clock)."""
    away = ~np.all(np.isclose(landings[:, :2], goals[:, :2]), axis=1)
    reach = float(np.max(np.linalg.norm(landings[:, :2] - goals[:, :2], axis=1)))
    t_away = options.move_time(reach) if away.any() else 0.0
    down = flown + (t_away + options.settle if away.any() else 0.0)
    t_land = options.land_time(float(goals[:, 2].max()))
    commands: list[list[Command]] = []
    for i in range(len(goals)):
        own: list[Command] = []
        if away[i]:
            own.append(GoTo(flown, float(landings[i, 0]), float(landings[i, 1]), float(goals[i, 2]), 0.0, t_away))
        own += [Land(down, 0.0, t_land), Stop(down + t_land + options.settle)]  # down, then the motors are cut
        commands.append(own)
    stages = {**({TO_LANDING_SPOTS: flown} if away.any() else {}), LANDING: down, DOWN: down + t_land}
    return commands, down + t_land + 2 * options.settle, stages


def timeline(bundle: Bundle, options: FlightOptions, pads: np.ndarray, landings: np.ndarray,
             abort_at: float | None = None) -> Timeline:
    """`Flight`'s whole sequence as timed commands: take-off and move to start (`takeoff`), the trajectories from
    t0, then `landing`; each stage followed by `options.settle` s of rest. With `abort_at` (s since t0) the flight
    is aborted then, as `Flight.abort` does it (`uploader.contingency.fast_forward`), unless its landing began."""
    starts = np.array([d.start for d in bundle.drones], dtype=float)
    goals = np.array([d.goal for d in bundle.drones], dtype=float)
    commands, t0, started = takeoff(starts, pads, options)
    for d, own in zip(bundle.drones, commands, strict=True):
        kind = TrajectoryKind.COMPRESSED if d.format is TrajectoryFormat.COMPRESSED else TrajectoryKind.POLY4D
        own += [DefineTrajectory(0.0, options.trajectory_id, 0, d.n_pieces, kind, d.data),
                StartTrajectory(t0, options.trajectory_id)]
    flown = t0 + bundle.duration + options.settle
    if abort_at is not None and t0 + abort_at < flown:
        t_move = -started[MOVE_TO_START] - options.settle
        after, down, end = contingency.fast_forward(bundle.manifest.contingency, options, pads, starts, t0, t_move,
                                                    abort_at)
        commands = [[c for c in own if c.t < t0 + abort_at or isinstance(c, DefineTrajectory)] + extra
                    for own, extra in zip(commands, after, strict=True)]
        stages = {LANDING: down, DOWN: end - options.settle}
        end += options.settle
    else:
        last_commands, end, stages = landing(goals, landings, options, flown)
        for own, last in zip(commands, last_commands, strict=True):
            own += last
    return Timeline(tuple(tuple(c) for c in commands), t0, end, started |
                    {k: round(v - t0, 4) for k, v in stages.items()})


def fly_bundle(bundle: Bundle, options: FlightOptions | None = None, *, run_dir: str | Path | None = None,
               localisation: str | None = None, noise: float | None = None, seed: int = 0,
               abort_at: float | None = None) -> tuple[RunResult, FlownStates, Timeline]:
    """Fly `bundle` in fast-forward and write its run folder (default runs/<UTC timestamp>/); returns the run's
    result (a drone not down at the end failed), the simulator's states and the timeline flown; `localisation`
    defaults to the system the bundle was compiled for. `abort_at` (s
    since the synchronised start) aborts the flight then, as Ctrl-C does (stage interrupted, drones down
    interrupted)."""
    options = options or FlightOptions()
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
