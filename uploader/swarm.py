"""The drones of a flight and their links, as cflib's `Swarm` has them: each drone's mutable state (`Drone`), calls
made on every drone in parallel with each one's failure collected, closing every link at once, and the few reads
of a link the other steps share (where a drone is, whether it is heard)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass

import numpy as np

from core.errors import UsageError
from uploader.bundlelike import DroneLike
from uploader.endings import Ending
from uploader.errors import LinkError, PreflightError
from uploader.observer import Observer
from uploader.protocol import DroneLink
from uploader.results import REFUSED, Outcome, SkewSource
from uploader.runlog import StateLog

logger = logging.getLogger(__name__)

#: s between two looks at every drone while flying (and the slice every wait is cut into: Ctrl-C is seen at once)
WATCH_PERIOD = 0.02


@dataclass
class Drone:
    """Mutable per-drone state of a flight."""

    plan: DroneLike
    uri: str
    link: DroneLink | None = None
    log: StateLog | None = None
    outcome: Outcome | None = None
    reason: str | None = None
    sent_start: float | None = None  # PC time the start was sent
    instant_before: float | None = None  # the drone's reported start instant just before the start was sent
    confirm_by: float | None = None  # PC time by which its start must be confirmed (None: nothing to see)
    started: float | None = None  # PC time of its start instant, once confirmed
    sits_at: np.ndarray | None = None  # (3,) where it sits before take-off: its estimate averaged at the preflight
    start_source: SkewSource | None = None  # DRONE (its own report) or SETPOINT (from its logged set-point)
    ending: Ending | None = None  # how it ended, once it took off and the flight brought it down (or tried)

    @property
    def name(self) -> str:
        return self.plan.name


class Refused(Exception):
    """One drone's reason to refuse the flight, raised inside a call `Swarm.each` makes."""


class Swarm:
    """The drones of a flight (bundle order) and their links; `silence` (s) is how long a drone may go unheard."""

    def __init__(self, drones: Sequence[Drone], observer: Observer, silence: float) -> None:
        self.drones = list(drones)
        self.observer = observer
        self.silence = silence

    def link(self, d: Drone) -> DroneLink:
        """The drone's link (UsageError when it is not connected)."""
        if d.link is None:
            raise UsageError(f"drone {d.name} is not connected")
        return d.link

    def each(self, fn: Callable[[Drone], None], step: str, error: type[PreflightError]) -> None:
        """Run `fn` for every drone in parallel; collect each drone's failure (`Refused`, LinkError) into one
        `error`; any other exception is raised as it is."""
        reasons: dict[str, str] = {}
        with ThreadPoolExecutor(max_workers=len(self.drones), thread_name_prefix=f"mapfly-{step}") as pool:
            futures = {pool.submit(fn, d): d for d in self.drones}
            pending = set(futures)
            while pending:  # short waits, so Ctrl-C is seen at once
                _, pending = wait(pending, timeout=0.1)
            for fut, d in futures.items():
                exc = fut.exception()
                if isinstance(exc, Refused | LinkError):
                    reasons[d.name] = f"{d.uri}: {exc.reason}" if isinstance(exc, LinkError) else str(exc)
                elif exc is not None:
                    raise exc
        if reasons:
            self.refuse(reasons, error)

    def refuse(self, reasons: Mapping[str, str], error: type[PreflightError]) -> None:
        """Mark the drones named in `reasons` refused (the others fly with them or not at all) and raise `error`."""
        for d in self.drones:
            if d.name in reasons:
                d.outcome, d.reason = REFUSED, reasons[d.name]
                self.observer.status(d.name, f"refused: {d.reason}")
        raise error(dict(reasons))

    def close(self, may_stop: Callable[[Drone], bool], timeout: float) -> None:
        """Close the logs and the links, in parallel (cflib takes up to a second per link), waiting at most
        `timeout` s; a link's closing stops its motors only where `may_stop(drone)`."""
        links = [(d.link, may_stop(d)) for d in self.drones if d.link is not None]
        for d in self.drones:
            d.link = None
            if d.log is not None:
                d.log.close()
        closers = [threading.Thread(target=_close, args=link, name="mapfly-close", daemon=True) for link in links]
        for th in closers:
            th.start()
        deadline = time.monotonic() + timeout
        for th in closers:
            th.join(max(0.0, deadline - time.monotonic()))
        if any(th.is_alive() for th in closers):
            logger.warning("a link did not close within %g s", timeout)

    def positions(self) -> np.ndarray:
        """(n, 3) where each drone's estimate is (NaN for one not connected)."""
        return np.array([position(d.link) if d.link is not None else np.full(3, np.nan) for d in self.drones])

    def heard(self, d: Drone) -> bool:
        """Whether the drone's link is up and its state arrives."""
        return d.link is not None and d.link.lost is None and d.link.silent_for < self.silence

    def await_data(self, drones: Sequence[Drone], at: float) -> None:
        """Wait until each drone still heard from has sent a sample its own clock stamped at `at` or later (data
        that reach the PC late, from a loaded simulator, are waited for, not read stale)."""
        while any(self.heard(d) and d.link is not None and d.link.state[0] < at for d in drones):
            time.sleep(WATCH_PERIOD)


def stop(d: Drone) -> None:
    """Stop a drone's motors; a dead link is logged, never raised (the others must still be stopped)."""
    if d.link is None:
        return
    try:
        d.link.hl.stop(group_mask=0)
    except Exception:
        logger.exception("drone %s: stop failed", d.name)


def _close(link: DroneLink, stop_motors: bool) -> None:
    try:
        link.close(stop_motors)
    except Exception:
        logger.exception("%s: closing the link failed", link.uri)


def height(link: DroneLink) -> float:
    return float(link.state[1][2])


def position(link: DroneLink) -> np.ndarray:
    return np.asarray(link.state[1][:3], float)


def mean_position(link: DroneLink, seconds: float) -> np.ndarray:
    """The mean of the distinct state samples that arrive within `seconds` (the latest one if none do)."""
    samples: dict[float, np.ndarray] = {}
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        t, state = link.state
        if np.all(np.isfinite(state[:3])):
            samples[t] = state[:3]
        time.sleep(WATCH_PERIOD / 2)
    return np.mean(list(samples.values()), axis=0) if samples else position(link)


def pause(seconds: float) -> None:
    """Sleep in short slices, so Ctrl-C is seen at once."""
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        time.sleep(min(WATCH_PERIOD, left))
