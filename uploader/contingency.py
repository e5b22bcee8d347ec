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
trajectories (take-off, move to start) the take-off's contingency, planned and verified before take-off
(`uploader.ascent`, `compiler.phases`), is flown the same way on the clock since motors on (`fly_ascent`): brake
onto its own climb or move, back above its pad, straight down onto it; a drone lost then flies on as it was told,
which every instant was verified against. Once the landing has begun it goes on (`compiler.phases` checked it).
`Flight.abort` chooses what an abort flies (`covers`: this, during the trajectories);
`moves` and `landing_at` are the same instant in the flight's plan (`uploader.timeline.abort_plan`, which the
fast-forward simulator flies); their timing lives in `uploader.abortsteps`, which the watchdog (`uploader.watchdog`)
flies too when the flight process dies, from the table `table` gives it.
"""

from __future__ import annotations

import logging
import time

from formats.contingency import Contingency
from uploader import abortsteps
from uploader.abortsteps import Move
from uploader.ascent import AscentPlan
from uploader.stages import LANDING, MOVE_TO_START, TAKE_OFF, TO_LANDING_SPOTS, Progress
from uploader.swarm import Swarm
from uploader.watchdog import Watchdog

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


def covers(contingency: Contingency | None, progress: Progress, flying: bool) -> bool:
    """Whether an abort now flies `contingency` (a flight `flying` its trajectories, before the landing)."""
    began = progress.began
    return (flying and progress.t0 is not None and contingency is not None and LANDING not in began
            and TO_LANDING_SPOTS not in began)


def fly(contingency: Contingency, swarm: Swarm, t0: float, watchdog: Watchdog | None, hover: float = 0.0) -> None:
    """Fly the instant of `contingency` an abort now (the trajectories started at PC time `t0`) takes, over
    `swarm`'s links: the brakes, then the moves above the landing spots, each on its drone's own trajectory clock;
    return once the drones rest there, for `Landing.bring_down` to land them. With `hover` (s, `--on-fault
    hover`) they hold that long at the contingency's verified hold points first. Should this process die meanwhile,
    the `watchdog` flies the rest of the instant."""
    drones = swarm.drones
    lost = [d.name for d in drones if d.link is None or d.link.lost is not None]
    k = instant(contingency, time.monotonic() - t0, bool(lost))
    if lost:
        logger.warning("drone(s) %s lost: the others fly on with them to the end of the trajectories, then land",
                       ", ".join(lost))
    # each drone's own trajectory clock: its confirmed start instant (else the planned one), received a little late
    base = abortsteps.clocks([d.started for d in drones], t0, float(contingency.times[k]), time.monotonic())
    if watchdog is not None:  # should this process die now, the watchdog flies the rest of instant k
        watchdog.aborting(k, hover, base)
    _fly_instant(contingency, k, base, swarm, hover)


def fly_ascent(ascent: AscentPlan, swarm: Swarm, progress: Progress) -> None:
    """Before the trajectories: the take-off's verified instant at or after now, on the plan's clock as the
    take-off and the move to start were sent (`AscentPlan.instant`): brake onto its own climb or move, then back
    above its pad; return once the drones rest there. A lost drone flies on as it was told; every instant was
    verified against it."""
    began, now = progress.began, time.monotonic()
    move = began.get(MOVE_TO_START)
    k, origin = ascent.instant(now - began[TAKE_OFF], None if move is None else now - move, LEAD)
    plan = ascent.contingency
    base = abortsteps.clocks([None] * len(swarm.drones), began[TAKE_OFF] + origin, float(plan.times[k]), now)
    _fly_instant(plan, k, base, swarm)


def _fly_instant(contingency: Contingency, k: int, base: list[float], swarm: Swarm, hover: float = 0.0) -> None:
    """Send instant k's go_to commands, each at its time on its drone's clock (`base`: PC monotonic s of each
    drone's clock origin), warning of one sent later than verified; return once the drones rest above their
    spots (held `hover` s longer at the hold points)."""
    for m in sorted(moves(contingency, k, hover), key=lambda m: base[m.drone] + m.at):
        pause_until(base[m.drone] + m.at)
        late = time.monotonic() - (base[m.drone] - SEND_AFTER + m.at)
        if late > contingency.jitter:
            logger.warning("drone %s: abort go_to sent %.3f s late (verified up to %.3f s)",
                           swarm.drones[m.drone].name, late, contingency.jitter)
        _go_to(swarm, m)
    pause_until(max(base) + landing_at(contingency, k, hover))


def watch_table(contingency: Contingency | None) -> abortsteps.AbortTable | None:
    """The contingency as plain data, for the watchdog (None without one)."""
    return table(contingency) if contingency is not None else None


def of_bundle(bundle: object) -> Contingency | None:
    """The bundle's contingency (its manifest's) when it is for the bundle's drones, else None."""
    c = getattr(getattr(bundle, "manifest", None), "contingency", None)
    drones = getattr(bundle, "drones", ())
    return c if isinstance(c, Contingency) and c.hold.shape[1] == len(drones) else None


def _go_to(swarm: Swarm, m: Move) -> None:
    d = swarm.drones[m.drone]
    if d.link is None or d.link.lost is not None:
        return
    x, y, z = (float(v) for v in m.target)
    try:
        d.link.hl.go_to(x, y, z, 0.0, m.duration, group_mask=0)
    except Exception:  # a dead link: the others must still get theirs
        logger.exception("drone %s: abort go_to failed", d.name)
    swarm.observer.status(d.name, m.what)


def pause_until(deadline: float) -> None:
    """Sleep until PC monotonic `deadline` in short slices, so Ctrl-C is seen at once."""
    while (left := deadline - time.monotonic()) > 0:
        time.sleep(min(_SLICE, left))
