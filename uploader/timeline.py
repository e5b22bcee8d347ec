"""The flight as data: one typed plan of timed commands per drone, stage by stage (`FlightStage`), built here once.

The nominal plan (`plan_flight`): take-off above each pad, the move to start, the synchronised start of the
trajectories at T0, the moves to the landing spots, the landing and the motors cut, each stage followed by
`options.settle` s of rest, every duration from `FlightOptions`. An abort (`abort_plan`) replaces what is left
with the bundle's verified contingency of that instant during the trajectories (`uploader.contingency`), the
move back above the pads before them, then the landing. `Flight` flies the plan over the links with its checks
between the stages (`send` turns a command into the link's call), `uploader.fastflight` feeds the same commands
to the fast-forward simulator, and the stages' start times are run.json's timeline that `analysis` reads back.
Times are s since motors on (the take-off command).
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

import numpy as np

from core import hlcommander
from formats.contingency import Contingency
from sim.commands import Command, GoTo, Land, StartTrajectory, Stop, Takeoff
from uploader import contingency
from uploader.options import FlightOptions
from uploader.protocol import Commander
from uploader.stages import (
    BACK_ABOVE_PADS,
    DOWN,
    LANDING,
    MOVE_TO_START,
    TAKE_OFF,
    TO_LANDING_SPOTS,
    TRAJECTORY,
    FlightStage,
)
from uploader.start import LEAVE_M


@dataclass(frozen=True)
class Step:
    """One stage of a plan: when it begins and when its motion has ended and settled (s since motors on), and
    each drone's commands in it (bundle order, each command at its own time; none: the drone holds)."""

    stage: FlightStage
    at: float
    until: float
    commands: tuple[tuple[Command, ...], ...]


@dataclass(frozen=True)
class FlightPlan:
    """A flight's stages in time order; `t0` is the synchronised start and `end` when every motor is off and the
    drones have rested (s since motors on)."""

    steps: tuple[Step, ...]
    t0: float
    end: float

    def step(self, stage: FlightStage) -> Step | None:
        """The plan's step of that stage (None: the plan has none, e.g. no drone moves to a landing spot)."""
        return next((s for s in self.steps if s.stage is stage), None)

    def stages(self) -> dict[FlightStage, float]:
        """When each stage begins, s since T0 (run.json's timeline)."""
        return {s.stage: round(s.at - self.t0, 4) for s in self.steps}

    def commands(self, stages: Collection[FlightStage] | None = None) -> list[list[Command]]:
        """Every drone's commands, stage after stage (what the fast-forward simulator flies), of `stages` only
        when given."""
        steps = [s for s in self.steps if stages is None or s.stage in stages]
        n = len(self.steps[0].commands)
        return [[c for s in steps for c in s.commands[i]] for i in range(n)]


def ascent_times(pads: np.ndarray, starts: np.ndarray, options: FlightOptions) -> tuple[float, float]:
    """The take-off's and the move to start's durations (s) for drones on `pads` (n, 3) bound for `starts`."""
    return (options.climb_time(float(np.max(starts[:, 2] - pads[:, 2]))),
            options.move_time(float(np.max(np.linalg.norm(starts[:, :2] - pads[:, :2], axis=1)))))


def plan_flight(pads: np.ndarray, starts: np.ndarray, goals: np.ndarray, landings: np.ndarray, duration: float,
                options: FlightOptions, times: tuple[float, float] | None = None) -> FlightPlan:
    """The nominal flight of drones on `pads` (n, 3) flying trajectories of `duration` s from `starts` to `goals`
    (n, 3 each) and landing on `landings` (n, 3): climb above the pad to the start height, move to the start,
    start together at T0, move above the landing spot (those not below their goal) at the goal height, land.
    `times` (take-off, move to start; default `ascent_times`) are the durations the take-off's contingency was
    verified with."""
    settle = options.settle
    t_up, t_move = times if times is not None else ascent_times(pads, starts, options)
    up_end = t_up + settle
    t0 = up_end + t_move + settle
    steps = [Step(TAKE_OFF, 0.0, up_end, tuple((Takeoff(0.0, float(s[2]), t_up),) for s in starts)),
             Step(MOVE_TO_START, up_end, t0, tuple((_go_to(up_end, s, t_move),) for s in starts)),
             Step(TRAJECTORY, t0, t0 + duration + settle, tuple((StartTrajectory(t0, options.trajectory_id),)
                                                               for _ in starts))]
    flown = steps[-1].until
    away = ~np.all(np.isclose(landings[:, :2], goals[:, :2]), axis=1)
    down = flown
    if away.any():
        t_away = options.move_time(float(np.max(np.linalg.norm(landings[:, :2] - goals[:, :2], axis=1))))
        down = flown + t_away + settle
        steps.append(Step(TO_LANDING_SPOTS, flown, down, tuple(
            (GoTo(flown, float(spot[0]), float(spot[1]), float(goal[2]), 0.0, t_away),) if far else ()
            for spot, goal, far in zip(landings, goals, away, strict=True))))
    return _landed(steps, t0, down, float(goals[:, 2].max()), len(starts), options)


def abort_plan(plan: FlightPlan, verified: Contingency | None, abort_at: float, pads: np.ndarray,
               starts: np.ndarray, options: FlightOptions, ascent: Contingency | None = None) -> FlightPlan:
    """`plan` aborted `abort_at` s after its T0 (before its landing), as `Flight.abort` flies it: the stages begun
    are cut there; during the trajectories every drone flies `verified`'s instant (`uploader.contingency`); before
    them the take-off's verified contingency `ascent` (its instants s since motors on: `uploader.ascent`), or
    without one, moving to the start it goes back above its pad (`pads` (n, 3), at the height it has reached on
    its way to `starts`) and taking off it lands where it is; then all land."""
    at = plan.t0 + abort_at
    begun = [s for s in plan.steps if s.at <= at]
    cut = [Step(s.stage, s.at, min(s.until, at), tuple(tuple(c for c in own if c.t < at) for own in s.commands))
           for s in begun]
    n = len(pads)
    moves: list[list[Command]] = [[] for _ in range(n)]
    move = plan.step(MOVE_TO_START)
    if abort_at >= 0 and verified is not None:
        k = contingency.instant(verified, abort_at, lost=False)
        late = max(0.0, abort_at - float(verified.times[k]))  # after the trajectories' end: the last, from now
        for m in contingency.moves(verified, k):
            moves[m.drone].append(_go_to(plan.t0 + m.at + late, m.target, m.duration))
        down, top = plan.t0 + contingency.landing_at(verified, k) + late, float(verified.hold[k, :, 2].max())
    elif abort_at < 0 and ascent is not None:  # before the trajectories: the take-off's instant, motors-on clock
        k = contingency.instant(ascent, at, lost=False)
        late = max(0.0, at - float(ascent.times[k]))
        for m in contingency.moves(ascent, k):
            moves[m.drone].append(_go_to(m.at + late, m.target, m.duration))
        down, top = contingency.landing_at(ascent, k) + late, float(ascent.hold[k, :, 2].max())
    elif abort_at < 0 and move is not None and at >= move.at:  # moving to the starts (or resting there)
        tops = np.column_stack([pads[:, :2], starts[:, 2]])
        now = np.array([_go_to_at(a, b, plan.t0 - move.at - options.settle, at - move.at)
                        for a, b in zip(tops, starts, strict=True)])
        reach = float(np.linalg.norm(now[:, :2] - pads[:, :2], axis=1).max())
        down = at
        if reach >= LEAVE_M:
            t_back = options.move_time(reach)
            moves = [[GoTo(at, float(p[0]), float(p[1]), float(z), 0.0, t_back)] for p, z in zip(pads, now[:, 2],
                                                                                                    strict=True)]
            down = at + t_back + options.settle
            cut.append(Step(BACK_ABOVE_PADS, at, down, tuple(tuple(own) for own in moves)))
            moves = [[] for _ in range(n)]
        top = float(starts[:, 2].max())
    else:  # taking off (or no contingency): land where it is
        down, top = at, float(starts[:, 2].max())
    if any(moves) and cut:  # the contingency's brake and move flown within the stage it interrupts
        last = cut[-1]
        cut[-1] = Step(last.stage, last.at, down, tuple(c + tuple(m) for c, m in zip(last.commands, moves,
                                                                                     strict=True)))
    return _landed(cut, plan.t0, down, top, n, options)


def _landed(steps: list[Step], t0: float, down: float, top: float, n: int, options: FlightOptions) -> FlightPlan:
    """`steps` followed by the landing of the `n` drones from `top` m at `down` s and the motors cut once they are
    down."""
    t_land = options.land_time(top)
    off = down + t_land + options.settle
    landing = [Step(LANDING, down, down + t_land, tuple((Land(down, 0.0, t_land),) for _ in range(n))),
               Step(DOWN, down + t_land, off, tuple((Stop(off),) for _ in range(n)))]
    return FlightPlan((*steps, *landing), t0, off + options.settle)


def send(hl: Commander, command: Command) -> None:
    """Send one planned command over a drone's high-level commander, to that drone alone (group 0). The take-off
    and landing hold yaw 0, as the flight always has."""
    if isinstance(command, Takeoff):
        hl.takeoff(command.height, command.duration, group_mask=0, yaw=0.0)
    elif isinstance(command, Land):
        hl.land(command.height, command.duration, group_mask=0, yaw=0.0)
    elif isinstance(command, GoTo):
        hl.go_to(command.x, command.y, command.z, command.yaw, command.duration, group_mask=0)
    elif isinstance(command, Stop):
        hl.stop(group_mask=0)
    else:
        raise TypeError(f"not a flight command: {command!r}")


def _go_to(t: float, target: np.ndarray | tuple[float, ...], duration: float) -> GoTo:
    """A go_to at `t` s to `target` (x, y, z), yaw 0, over `duration` s."""
    x, y, z = (float(v) for v in target[:3])
    return GoTo(t, x, y, z, 0.0, duration)


def _go_to_at(frm: np.ndarray, to: np.ndarray, duration: float, t: float) -> np.ndarray:
    """Where a rest-to-rest go_to from `frm` to `to` over `duration` s is `t` s after it began."""
    zero = np.zeros(3)
    coeffs = hlcommander.go_to(frm, zero, zero, 0.0, 0.0, to, 0.0, duration)
    tau = float(np.clip(t, 0.0, duration))
    return coeffs[:3] @ tau ** np.arange(8)
