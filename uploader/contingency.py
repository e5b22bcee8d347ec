"""Fly the bundle's abort contingency: at the moment of an abort, every drone's verified brake and move to above its
landing spot (`formats.contingency`, planned and checked by `compiler.contingency`), as timed go_to commands.

During the trajectories an abort at trajectory time τ flies the first instant k at or after τ + LEAD: the
trajectories run on until times[k] (on each drone's own clock: its reported start instant), then every drone gets
go_to(hold, brake), then (after `settle`) the move at its hold height to above its landing spot, and after
another `settle` the flight lands them all straight down (`uploader.landing.Landing.bring_down`), the descent
`compiler.contingency` verified. If a drone is lost (no link) it keeps
flying its trajectory on board, so the others fly on with it to the end and take the last instant's manoeuvre:
the one verified to keep clear of a lost drone hovering at its goal (`ContingencyCheck.lost_separation`).
`--on-fault hover` holds at the hold points (a configuration of the verified plan) before moving on. Before the
trajectories (take-off, move to start) every drone goes back above its pad (`Flight.move_above_pads`: the
checked climb reversed); once the landing has begun it goes on. `moves` and `landing_at` are the same plan for
the fast-forward simulator (`uploader.fastflight`); their timing lives in `uploader.abortsteps`, which the watchdog
(`uploader.watchdog`) flies too when the flight process dies, from the table `table` gives it.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

import numpy as np

from core import hlcommander
from formats.contingency import Contingency
from sim.commands import Command, GoTo, Land, Stop
from uploader import abortsteps
from uploader.abortsteps import Move
from uploader.options import FlightOptions
from uploader.stages import LANDING, TO_LANDING_SPOTS

if TYPE_CHECKING:
    from uploader.flight import Flight

logger = logging.getLogger(__name__)

#: s from the abort to the earliest instant flown: time to send every drone its go_to.
LEAD = abortsteps.LEAD
SEND_AFTER = abortsteps.SEND_AFTER
_SLICE = 0.02  # s, sleeps are cut into slices this long (Ctrl-C is seen at once)


def instant(contingency: Contingency, tau: float, lost: bool) -> int:
    """The instant flown for an abort at trajectory time `tau` (s): the first at or after tau + LEAD, or the
    last (the trajectories' end) when a drone is lost (`uploader.abortsteps.instant`)."""
    return abortsteps.instant(contingency.times.tolist(), tau, lost)


def moves(contingency: Contingency, k: int, hover: float = 0.0) -> list[Move]:
    """Instant k's go_to commands in time order: the brakes at its instant, then (`hover` s later than planned) the
    moves above the spots (`uploader.abortsteps.moves`, which the watchdog flies too)."""
    c = contingency
    return abortsteps.moves(float(c.times[k]), float(c.brake[k]), float(c.move[k]), c.settle, c.hold[k].tolist(),
                            c.spot[k].tolist(), hover)


def landing_at(contingency: Contingency, k: int, hover: float = 0.0) -> float:
    """When (s since the synchronised start) instant k's drones rest above their spots, ready to land (held
    `hover` s longer at the hold points)."""
    c = contingency
    return abortsteps.landing_at(float(c.times[k]), float(c.brake[k]), float(c.move[k]), c.settle, hover)


def table(contingency: Contingency) -> abortsteps.AbortTable:
    """The contingency as plain data, for the watchdog process."""
    c = contingency
    return abortsteps.AbortTable(tuple(c.times.tolist()), tuple(c.brake.tolist()), tuple(c.move.tolist()),
                                 tuple(c.land.tolist()), tuple(tuple(map(tuple, row)) for row in c.hold.tolist()),
                                 tuple(tuple(map(tuple, row)) for row in c.spot.tolist()), c.settle, c.jitter)


def covers(flight: Flight) -> bool:
    """Whether an abort now flies the bundle's contingency (during the trajectories, before the landing)."""
    from uploader.flight import Phase

    began = flight.progress.began
    return (flight.phase is Phase.FLYING and flight.t0 is not None and _contingency(flight) is not None
            and LANDING not in began and TO_LANDING_SPOTS not in began)


def fly(flight: Flight, hover: float = 0.0) -> None:
    """Bring an aborted flight's drones to above where they land, for `Landing.bring_down` to land them; with
    `hover` (s, `--on-fault hover`) they hold that long at the contingency's verified hold points first."""
    from uploader.flight import Phase

    contingency = _contingency(flight)
    began = flight.progress.began
    if not covers(flight) or contingency is None or flight.t0 is None:
        if flight.phase is not Phase.FLYING:
            flight.move_above_pads()  # before the trajectories: the checked move to start, walked backwards
        elif TO_LANDING_SPOTS in began and LANDING not in began:  # let those moves end
            _pause_until(flight.landing.to_landing_spots_end(flight.pads.landings))
        elif contingency is None:
            logger.warning("the bundle has no abort contingency: landing every drone where it is")
        return
    t0 = flight.t0
    lost = [d.name for d in flight.drones if d.link is None or d.link.lost is not None]
    k = instant(contingency, time.monotonic() - t0, bool(lost))
    if lost:
        logger.warning("drone(s) %s lost: the others fly on with them to the end of the trajectories, then land",
                       ", ".join(lost))
    # each drone's own trajectory clock: its confirmed start instant (else the planned one), received a little late
    base = abortsteps.clocks([d.started for d in flight.drones], t0, float(contingency.times[k]), time.monotonic())
    if flight.watchdog is not None:  # should this process die now, the watchdog flies the rest of instant k
        flight.watchdog.aborting(k, hover, base)
    for m in sorted(moves(contingency, k, hover), key=lambda m: base[m.drone] + m.at):
        _pause_until(base[m.drone] + m.at)
        late = time.monotonic() - (base[m.drone] - SEND_AFTER + m.at)
        if late > contingency.jitter:
            logger.warning("drone %s: abort go_to sent %.3f s late (verified up to %.3f s)",
                           flight.drones[m.drone].name, late, contingency.jitter)
        _go_to(flight, m)
    _pause_until(max(base) + landing_at(contingency, k, hover))


def watch_table(flight: Flight) -> abortsteps.AbortTable | None:
    """The bundle's contingency for the drones flown as plain data, for the watchdog (None without one)."""
    c = _contingency(flight)
    return table(c) if c is not None else None


def _contingency(flight: Flight) -> Contingency | None:
    """The bundle's contingency when it is for the drones flown."""
    c = getattr(getattr(flight.bundle, "manifest", None), "contingency", None)
    return c if isinstance(c, Contingency) and c.hold.shape[1] == len(flight.drones) else None


def _go_to(flight: Flight, m: Move) -> None:
    d = flight.drones[m.drone]
    if d.link is None or d.link.lost is not None:
        return
    x, y, z = (float(v) for v in m.target)
    try:
        d.link.hl.go_to(x, y, z, 0.0, m.duration, group_mask=0)
    except Exception:  # a dead link: the others must still get theirs
        logger.exception("drone %s: abort go_to failed", d.name)
    flight.observer.status(d.name, m.what)


def _pause_until(deadline: float) -> None:
    """Sleep until PC monotonic `deadline` in short slices, so Ctrl-C is seen at once."""
    while (left := deadline - time.monotonic()) > 0:
        time.sleep(min(_SLICE, left))


def fast_forward(contingency: Contingency | None, options: FlightOptions, pads: np.ndarray, starts: np.ndarray,
                 t0: float, t_move: float, abort_at: float) -> tuple[list[list[Command]], float, float]:
    """What `Flight.abort` sends after an abort at `abort_at` s since the synchronised start, as timed commands
    for the fast-forward simulator (s since motors on, the synchronised start at `t0`) for drones that took off
    from `pads` (n, 3) to `starts` (n, 3) and moved there in `t_move` s: back above the pads before the
    trajectories, the contingency's instant during them. Returns the commands, when the landing begins and when
    every motor is off (s since motors on)."""
    at = t0 + abort_at
    up_end = t0 - t_move - options.settle  # the take-off's end, when the move to start begins
    n = len(pads)
    out: list[list[Command]] = [[] for _ in range(n)]
    if abort_at >= 0 and contingency is not None:
        k = instant(contingency, abort_at, lost=False)
        late = max(0.0, abort_at - float(contingency.times[k]))  # after the trajectories' end: the last, from now
        for m in moves(contingency, k):
            x, y, z = (float(v) for v in m.target)
            out[m.drone].append(GoTo(t0 + m.at + late, x, y, z, 0.0, m.duration))
        down = t0 + landing_at(contingency, k) + late
        top = float(contingency.hold[k, :, 2].max())
    elif abort_at < 0 and at >= up_end:  # moving to the starts (or resting there): back above the pads
        tops = np.column_stack([pads[:, :2], starts[:, 2]])
        now = np.array([_go_to_at(a, b, t_move, at - up_end) for a, b in zip(tops, starts, strict=True)])
        reach = float(np.linalg.norm(now[:, :2] - pads[:, :2], axis=1).max())
        down = at
        if reach >= 0.01:  # uploader.start.LEAVE_M
            move = options.move_time(reach)
            for own, p, z in zip(out, pads, now[:, 2], strict=True):
                own.append(GoTo(at, float(p[0]), float(p[1]), float(z), 0.0, move))
            down = at + move + options.settle
        top = float(starts[:, 2].max())
    else:  # taking off (or no contingency): land where it is
        down, top = at, float(starts[:, 2].max())
    t_land = options.land_time(top)
    for own in out:
        own += [Land(down, 0.0, t_land), Stop(down + t_land + options.settle)]
    return out, down, down + t_land + options.settle


def _go_to_at(frm: np.ndarray, to: np.ndarray, duration: float, t: float) -> np.ndarray:
    """Where a rest-to-rest go_to from `frm` to `to` over `duration` s is `t` s after it began."""
    zero = np.zeros(3)
    coeffs = hlcommander.go_to(frm, zero, zero, 0.0, 0.0, to, 0.0, duration)
    tau = float(np.clip(t, 0.0, duration))
    return coeffs[:3] @ tau ** np.arange(8)
