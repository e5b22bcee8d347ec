"""A watchdog that outlives the flight process: if `mapfly go` dies with drones in the air (SIGKILL, a crash, an
out-of-memory kill), the watchdog lands them within seconds; `mapfly land` remains for anything else.

The flight starts the watchdog process when it connects (its imports cost half a second of CPU, which the
take-off must not share), in its own session (a closed terminal's SIGHUP
does not reach it; `go` itself lands on SIGHUP), holding the flight's drone locks (`uploader.locks`) so no other
flight takes the drones before they are down, and writes it one JSON line per change on a pipe:
`{"arm": WatchPlan}` at take-off, `{"flying": true}` at the synchronised start, `{"done": true}` once the flight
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
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO, Any

from cflib.crazyflie.high_level_commander import HighLevelCommander

from uploader import landnow

logger = logging.getLogger(__name__)

#: s the watchdog keeps trying to open a drone's link (a Crazyradio is free only once the dying process exited).
RADIO_WAIT = 10.0
_RETRY = 0.2  # s between two tries
_SETTLE = 0.5  # s after a move before the landing starts
_EXIT_WAIT = 2.0  # s the flight waits for the watchdog to exit after "done"
#: The watchdog process: `uploader` as a bare package (its __init__ imports the whole uploader, half a second of
#: CPU at connect that the flight must not share), so only this module and landnow load (cflib: 0.13 s).
_ENTRY = ("import sys, types; pkg = types.ModuleType('uploader'); pkg.__path__ = [{folder!r}]; "
          "sys.modules['uploader'] = pkg; from uploader.watchdog import main; sys.exit(main())")


@dataclass(frozen=True)
class WatchPlan:
    """What the watchdog needs to land a flight's drones unattended: each drone's URI, the pad it sat on
    [x, y, z] and its start height (m), the move and landing durations (s), and whether the trajectories run."""

    uris: tuple[str, ...]
    pads: tuple[tuple[float, float, float], ...]
    heights: tuple[float, ...]
    move_time: float
    land_time: float
    flying: bool = False


def land_unattended(plan: WatchPlan) -> dict[str, str | None]:
    """The one manoeuvre the watchdog flies when the flight process is gone (today the flight's abort manoeuvre;
    the place to fly a verified contingency instead): before the trajectories, every drone back above its pad at
    its start height (the checked move to start walked backwards), then every drone straight down. Returns per
    URI None when the commands went out, else why not."""
    if not plan.flying:
        def above_pad(hl: HighLevelCommander, i: int) -> None:
            x, y, _ = plan.pads[i]
            hl.go_to(x, y, plan.heights[i], 0.0, plan.move_time, group_mask=0)

        moved = _send(plan.uris, above_pad)
        logger.warning("moved back above the pads: %s", moved)
        time.sleep(plan.move_time + _SETTLE)
    landed = _send(plan.uris, lambda hl, _i: hl.land(0.0, plan.land_time, group_mask=0, yaw=0.0))
    logger.warning("sent land: %s", landed)
    time.sleep(plan.land_time + _SETTLE)
    return landed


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

    def flying(self) -> None:
        self._tell({"flying": True})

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
    flying = False
    for line in sys.stdin:
        message = json.loads(line)
        if "done" in message:
            return 0
        if "arm" in message:
            raw = message["arm"]
            plan = WatchPlan(tuple(raw["uris"]), tuple(tuple(p) for p in raw["pads"]), tuple(raw["heights"]),
                             raw["move_time"], raw["land_time"], raw["flying"])
        flying = flying or bool(message.get("flying"))
        if plan is not None and "down" in message:
            keep = [i for i, uri in enumerate(plan.uris) if uri not in set(message["down"])]
            plan = WatchPlan(tuple(plan.uris[i] for i in keep), tuple(plan.pads[i] for i in keep),
                             tuple(plan.heights[i] for i in keep), plan.move_time, plan.land_time, plan.flying)
    if plan is None or not plan.uris:
        return 0
    logger.warning("the flight process is gone with its drones in the air: landing %s", ", ".join(plan.uris))
    land_unattended(WatchPlan(plan.uris, plan.pads, plan.heights, plan.move_time, plan.land_time, flying))
    return 0


if __name__ == "__main__":
    sys.exit(main())
