"""A watchdog that outlives the flight process: if `mapfly go` dies with drones in the air (SIGKILL, a crash, an
out-of-memory kill), the watchdog lands them within seconds; `mapfly land` remains for anything else.

The flight starts the watchdog process when it connects (its imports cost half a second of CPU, which the
take-off must not share), in its own session (a closed terminal's SIGHUP
does not reach it; `go` itself lands on SIGHUP), holding the flight's drone locks (`uploader.locks`) so no other
flight takes the drones before they are down, and writes it one JSON line per change on a pipe:
`{"arm": WatchPlan}` at take-off, `{"flying": true, "t0": …}` at the synchronised start, `{"started": […]}` once
the drones' start instants are known, `{"instant": k, "hover": s, "clocks": […]}` when the flight's abort flies the
contingency's instant k, `{"land_from": …, "land_time": …}` when its landing begins, `{"done": true}` once the flight
has brought its drones down, or `{"down": [uris]}` for those it did bring down before it hands the others over
(not confirmed down, or its landing ended by an error). The pipe ending without "done" means the flight process
died or handed over: the watchdog flies `land_unattended` for the drones not known down and exits when they
should be down, which frees the locks.

Over UDP (the simulator) a second process reaches the drones at once. A Crazyradio is held by one process at a
time: on real radios the watchdog reaches the drones only once the dying process has released the dongle (the
kernel does so when the process has exited); it retries for RADIO_WAIT s. It sees no state (a bare link driver,
no log download): it flies the plan it was given, open loop, and says what it did in the run folder's
watchdog.log."""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import math
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import IO, Any

from cflib.crazyflie.high_level_commander import HighLevelCommander

from uploader import abortsteps, landnow
from uploader.abortsteps import AbortTable

logger = logging.getLogger(__name__)

#: s the watchdog keeps trying to open a drone's link (a Crazyradio is free only once the dying process exited).
RADIO_WAIT = 10.0
_RETRY = 0.2  # s between two tries
_SETTLE = 0.5  # s after a move before the landing starts
_BATCH = 0.005  # s: go_to due this close together go out in one round
_EXIT_WAIT = 2.0  # s the flight waits for the watchdog to exit after "done"
#: The watchdog process: `uploader` as a bare package (its __init__ imports the whole uploader, half a second of
#: CPU at connect that the flight must not share), so only this module, abortsteps and landnow load (cflib: 0.13 s).
_ENTRY = ("import sys, types; pkg = types.ModuleType('uploader'); pkg.__path__ = [{folder!r}]; "
          "sys.modules['uploader'] = pkg; from uploader.watchdog import main; sys.exit(main())")


@dataclass(frozen=True)
class WatchPlan:
    """What the watchdog needs to land a flight's drones unattended: each drone's URI, the pad it sat on
    [x, y, z] and its start height (m), the move and landing durations (s), whether the trajectories run; the
    bundle's abort contingency as plain data (None: flown with --unsafe-aborts); the synchronised start `t0` and
    each drone's confirmed start instant (s on CLOCK_MONOTONIC, which `time.monotonic` reads in every process);
    the instant the flight's own abort flies, if it began one (held `hover` s at the hold points, on the drones'
    trajectory `clocks`: `abortsteps.clocks`); and from when the drones are above where they land (the flight's
    landing began)."""

    uris: tuple[str, ...]
    pads: tuple[tuple[float, float, float], ...]
    heights: tuple[float, ...]
    move_time: float
    land_time: float
    flying: bool = False
    contingency: AbortTable | None = None
    t0: float | None = None
    started: tuple[float | None, ...] = ()
    instant: int | None = None
    hover: float = 0.0
    clocks: tuple[float, ...] = ()
    land_from: float | None = None

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> WatchPlan:
        """The plan from its `dataclasses.asdict` JSON object."""
        table = raw.get("contingency")
        return cls(tuple(raw["uris"]), tuple((float(p[0]), float(p[1]), float(p[2])) for p in raw["pads"]),
                   tuple(raw["heights"]), raw["move_time"], raw["land_time"], raw.get("flying", False),
                   AbortTable.from_json(table) if table is not None else None, raw.get("t0"),
                   tuple(raw.get("started", ())), raw.get("instant"), raw.get("hover", 0.0),
                   tuple(raw.get("clocks", ())), raw.get("land_from"))

    def only(self, keep: Sequence[int]) -> WatchPlan:
        """The plan of some of its drones (indices)."""
        return replace(self, uris=tuple(self.uris[i] for i in keep), pads=tuple(self.pads[i] for i in keep),
                       heights=tuple(self.heights[i] for i in keep),
                       contingency=self.contingency.only(keep) if self.contingency is not None else None,
                       started=tuple(self.started[i] for i in keep) if self.started else (),
                       clocks=tuple(self.clocks[i] for i in keep) if self.clocks else ())


def land_unattended(plan: WatchPlan) -> dict[str, str | None]:
    """The manoeuvre the watchdog flies when the flight process is gone, the one `Flight.abort` flies: before the
    trajectories every drone back above its pad at its start height (the checked move to start walked backwards);
    during them the bundle's verified contingency of the first instant at or after now (`uploader.abortsteps`:
    the brakes and the moves above the landing spots at their planned times on each drone's own clock), or the
    rest of the instant the flight's abort was flying; after their end the last instant's; once the flight's
    landing began, straight down when the drones are above their spots. Then every drone lands straight down (a
    bundle without a contingency: straight down at once). Returns per URI None when the commands went out, else
    why not."""
    if plan.land_from is not None:
        _sleep_until(plan.land_from)
        return _land(plan, plan.land_time)
    if not plan.flying:
        def above_pad(hl: HighLevelCommander, i: int) -> None:
            x, y, _ = plan.pads[i]
            hl.go_to(x, y, plan.heights[i], 0.0, plan.move_time, group_mask=0)

        moved = _send(plan.uris, above_pad)
        logger.warning("moved back above the pads: %s", moved)
        time.sleep(plan.move_time + _SETTLE)
        return _land(plan, plan.land_time)
    if plan.contingency is None or plan.t0 is None:
        logger.warning("the bundle has no abort contingency: landing every drone where it is")
        return _land(plan, plan.land_time)
    return _fly_contingency(plan, plan.contingency, plan.t0)


@dataclass(frozen=True)
class Schedule:
    """What the watchdog sends for an abort it notices: the contingency's instant k, each go_to with when it is
    due (s, time.monotonic) in time order, and when the landing (in `land` s) goes out."""

    k: int
    due: tuple[tuple[float, abortsteps.Move], ...]
    land_at: float
    land: float


def schedule(plan: WatchPlan, table: AbortTable, t0: float, now: float) -> Schedule:
    """The contingency flown from `now` (s, time.monotonic): the rest of the instant the flight's abort was flying
    (the go_to already due the flight sent before it died), else the first instant at or after now (after the
    trajectories' end the last, from now), each go_to on its drone's own trajectory clock (its confirmed start
    instant, else t0), as `uploader.contingency.fly`."""
    k = plan.instant if plan.instant is not None else abortsteps.instant(table.times, now - t0, lost=False)
    started = plan.started or (None,) * len(plan.uris)
    base = list(plan.clocks) or abortsteps.clocks(started, t0, table.times[k],
                                                  now if plan.instant is None else -math.inf)
    due = sorted(((base[m.drone] + m.at, m) for m in abortsteps.table_moves(table, k, plan.hover)),
                 key=lambda pair: pair[0])
    if plan.instant is not None:
        due = [(at, m) for at, m in due if at >= now]
    return Schedule(k, tuple(due), max(base) + abortsteps.table_landing_at(table, k, plan.hover), table.land[k])


def _fly_contingency(plan: WatchPlan, table: AbortTable, t0: float) -> dict[str, str | None]:
    """Fly the contingency's `schedule` from now, then land (as `Landing.bring_down` does, open loop)."""
    todo = schedule(plan, table, t0, time.monotonic())
    logger.warning("flying the contingency of instant %d (%.2f s into the trajectories): %d go_to to send",
                   todo.k, table.times[todo.k], len(todo.due))
    pending = list(todo.due)
    links = landnow.Links(plan.uris)
    result = dict(links.why)
    try:
        while pending:
            first = pending[0][0]
            batch = [m for at, m in pending if at <= first + _BATCH]  # a prefix: `due` is in time order
            pending = pending[len(batch):]
            _sleep_until(first)
            late = time.monotonic() - (first - abortsteps.SEND_AFTER)
            if late > table.jitter:
                logger.warning("abort go_to sent %.3f s late (verified up to %.3f s)", late, table.jitter)
            sent = links.send({plan.uris[m.drone]: functools.partial(_go_to, m) for m in batch})
            result.update({uri: why for uri, why in sent.items() if why is not None})
        _sleep_until(todo.land_at)
        landed = links.send({uri: _land_in(todo.land) for uri in plan.uris}, repeats=landnow.REPEATS)
    finally:
        links.close()
    unreached = [uri for uri, why in landed.items() if why is not None]
    if unreached:  # a radio not free yet: land those where they are, retried for RADIO_WAIT s
        landed.update(_send(unreached, lambda hl, _i: hl.land(0.0, todo.land, group_mask=0, yaw=0.0)))
    logger.warning("sent land: %s", landed)
    time.sleep(todo.land + _SETTLE)
    return {uri: result.get(uri) or landed[uri] for uri in plan.uris}


def _go_to(m: abortsteps.Move, hl: HighLevelCommander) -> None:
    hl.go_to(*m.target, 0.0, m.duration, group_mask=0)


def _land_in(duration: float) -> Callable[[HighLevelCommander], None]:
    return lambda hl: hl.land(0.0, duration, group_mask=0, yaw=0.0)


def _land(plan: WatchPlan, duration: float) -> dict[str, str | None]:
    landed = _send(plan.uris, lambda hl, _i: hl.land(0.0, duration, group_mask=0, yaw=0.0))
    logger.warning("sent land: %s", landed)
    time.sleep(duration + _SETTLE)
    return landed


def _sleep_until(deadline: float) -> None:
    time.sleep(max(0.0, deadline - time.monotonic()))


def _send(uris: Sequence[str], act: Callable[[HighLevelCommander, int], None]) -> dict[str, str | None]:
    """Send `act(commander, index)` to every URI (landnow's bare drivers, repeated), retrying a link that does not
    open for RADIO_WAIT s."""
    result: dict[str, str | None] = {}
    pending = list(range(len(uris)))
    deadline = time.monotonic() + RADIO_WAIT
    while pending:
        for i in pending:
            result[uris[i]] = landnow.send_now([uris[i]], functools.partial(_flipped, act, i))[uris[i]]
        pending = [i for i in pending if result[uris[i]] is not None]
        if not pending or time.monotonic() > deadline:
            return result
        time.sleep(_RETRY)
    return result


def _flipped(act: Callable[[HighLevelCommander, int], None], i: int, hl: HighLevelCommander) -> None:
    act(hl, i)


class Watchdog:
    """The flight's side: starts the watchdog process, arms it at take-off, tells it the phase, dismisses it at
    `done`."""

    def __init__(self, log_file: Path | None = None) -> None:
        self._log_file = log_file
        self._proc: subprocess.Popen[bytes] | None = None
        self._pipe: IO[bytes] | None = None

    def start(self, keep_fds: Sequence[int] = ()) -> None:
        """Start the watchdog process (once); it inherits `keep_fds`, the flight's lock files."""
        if self._proc is not None:
            return
        log = self._log_file.open("ab") if self._log_file is not None else subprocess.DEVNULL
        try:
            entry = _ENTRY.format(folder=str(Path(__file__).resolve().parent))
            self._proc = subprocess.Popen([sys.executable, "-c", entry], stdin=subprocess.PIPE,
                                          stdout=subprocess.DEVNULL, stderr=log, start_new_session=True,
                                          pass_fds=tuple(keep_fds))
        except OSError as exc:  # no process to spare: the flight goes on without a watchdog
            logger.warning("no watchdog (%s): if this process dies, land the drones with `mapfly land`", exc)
            return
        finally:
            if not isinstance(log, int):
                log.close()
        self._pipe = self._proc.stdin

    def arm(self, plan: WatchPlan, keep_fds: Sequence[int] = ()) -> None:
        """From now on, land `plan`'s drones if the flight process dies (starting the watchdog if need be)."""
        self.start(keep_fds)
        self._tell({"arm": asdict(plan)})

    def flying(self, t0: float) -> None:
        """The trajectories start at `t0` (s, time.monotonic): an abort from now on flies the contingency."""
        self._tell({"flying": True, "t0": t0})

    def started(self, instants: Sequence[float | None]) -> None:
        """Each drone's confirmed start instant (s, time.monotonic; None if not confirmed): its trajectory clock."""
        self._tell({"started": list(instants)})

    def aborting(self, k: int, hover: float, clocks: Sequence[float]) -> None:
        """The flight's abort flies instant k of the contingency (held `hover` s at the hold points) on the drones'
        trajectory `clocks` (`abortsteps.clocks`): the watchdog would fly the rest of it."""
        self._tell({"instant": k, "hover": hover, "clocks": list(clocks)})

    def landing(self, at: float, land_time: float) -> None:
        """The flight's landing began: from `at` (s, time.monotonic) the drones are above where they land, and
        come down in `land_time` s."""
        self._tell({"land_from": at, "land_time": land_time})

    def hand_over(self, down: Sequence[str]) -> None:
        """The flight ends without every drone confirmed down: the watchdog lands the drones not in `down` now."""
        if self._pipe is None:
            return
        self._tell({"down": list(down)})
        if self._pipe is not None:
            with contextlib.suppress(OSError):
                self._pipe.close()
            self._pipe = None

    def done(self) -> None:
        """The drones are down (or the flight gave up on them): the watchdog exits without flying anything."""
        if self._proc is None:
            return
        self._tell({"done": True})
        if self._pipe is not None:
            with contextlib.suppress(OSError):
                self._pipe.close()
            self._pipe = None
        try:
            self._proc.wait(_EXIT_WAIT)
        except subprocess.TimeoutExpired:
            logger.warning("the watchdog (pid %d) did not exit within %g s", self._proc.pid, _EXIT_WAIT)

    def _tell(self, message: dict[str, Any]) -> None:
        if self._pipe is None:
            return
        try:
            self._pipe.write((json.dumps(message) + "\n").encode())
            self._pipe.flush()
        except OSError:  # the watchdog died: the flight goes on without one
            logger.warning("the watchdog is gone: if this process dies, land the drones with `mapfly land`")
            self._pipe = None


def main() -> int:
    """Read the flight's messages; land its drones if the pipe ends without "done"."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s watchdog: %(message)s")
    plan: WatchPlan | None = None
    for line in sys.stdin:
        message = json.loads(line)
        if "done" in message:
            return 0
        if "arm" in message:
            plan = WatchPlan.from_json(message["arm"])
        if plan is None:
            continue
        if "down" in message:
            plan = plan.only([i for i, uri in enumerate(plan.uris) if uri not in set(message["down"])])
        if "started" in message:
            plan = replace(plan, started=tuple(message["started"]))
        if "clocks" in message:
            plan = replace(plan, clocks=tuple(message["clocks"]))
        plan = replace(plan, **{key: message[key] for key in ("flying", "t0", "instant", "hover", "land_from",
                                                           "land_time")
                                if key in message})
    if plan is None or not plan.uris:
        return 0
    logger.warning("the flight process is gone with its drones in the air: landing %s", ", ".join(plan.uris))
    land_unattended(plan)
    return 0


if __name__ == "__main__":
    sys.exit(main())
