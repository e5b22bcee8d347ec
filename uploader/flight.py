"""Fly a bundle: connect, preflight, upload and verify, take off, move to start, start in sync, wait, land.

`Flight` is the sequence as steps for scripts; `fly()` runs all of them with a run folder and returns a
`RunResult`. The flight moves through explicit phases (`Phase`: connected → checked → uploaded → airborne →
flying → down) and each step checks it is in the phase it needs. Every wait is bounded. A drone that drops out,
fails in flight or whose start is not confirmed makes the others land (or hold with on_fault="hover"); leaving a
`Flight` by any exception while airborne lands every drone before the links close; Ctrl-C lands every drone (a
second Ctrl-C during the landing stops the motors). The flight talks to drones through `uploader.protocol`
(`DroneLink`, made by a `LinkFactory`: cflib's `CrazyflieLink` by default).

Clock: every time here is PC `time.monotonic()`. The synchronised start is planned at take-off for a fixed
moment T0 (after the take-off and the move to start); logs give t = sample time − T0, where the sample time is
the drone's log timestamp mapped to the PC clock (`DroneClock`).
"""

from __future__ import annotations

import enum
import itertools
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Literal, Protocol

import numpy as np
from cflib.crazyflie.high_level_commander import HighLevelCommander

from compiler.pads import GivenPads, Pads, bundle_margin, bundle_pads
from compiler.verticals import Conflict, stage_separation
from core.errors import InputError, UsageError
from uploader import contingency, geofence, landnow, preflight
from uploader.crazyflies import TRIGGERS, FirmwareParam
from uploader.endings import LANDED_Z, Down, Ending, summary
from uploader.errors import FlightError, LinkError, PreflightError
from uploader.interrupts import EmergencyStop, Interrupts
from uploader.link import HEALTH_WINDOW, CrazyflieLink
from uploader.locks import UriLocks
from uploader.mocap import MocapStream
from uploader.protocol import Commander, DroneLink, LinkFactory, StateSink
from uploader.runlog import RunFolder, StateLog
from uploader.timing import sleep_until
from uploader.watchdog import Watchdog, WatchPlan

logger = logging.getLogger(__name__)


class Outcome(StrEnum):
    """What happened to one drone, in RunResult and run.json (a str: serialised as its value)."""

    OK = "ok"
    DRY_RUN = "dry-run"
    REFUSED = "refused"
    FAILED = "failed"
    LANDED = "landed early"
    INTERRUPTED = "interrupted"
    PENDING = "pending"  # in the run.json written while the run is under way
    NOT_DOWN = "not confirmed down"  # whatever else happened: it may still be flying (DroneResult.ending)
    STOPPED = "stopped in the air"  # the operator's emergency stop cut its motors above the floor


#: the short names the flight code uses
OK, DRY_RUN, REFUSED, FAILED, LANDED, INTERRUPTED, PENDING, NOT_DOWN, STOPPED = Outcome


class Stage(StrEnum):
    """Where a run ended (RUNNING: the run.json written while it is under way)."""

    DONE = "done"
    PREFLIGHT = "preflight"
    FLIGHT = "flight"
    INTERRUPTED = "interrupted"
    RUNNING = "running"


class SkewSource(StrEnum):
    """What the start skew was measured from: the drones' reported start instants, their set-points, or the PC's
    send times (until the drones' instants are known)."""

    DRONE = "drone"
    SETPOINT = "setpoint"
    SEND = "send"

#: The stages of a flight in the order they can come (RunResult.timeline; `analysis` names moments by them).
TAKE_OFF, MOVE_TO_START, TRAJECTORY = "take-off", "move to start", "trajectory"
TO_LANDING_SPOTS, BACK_ABOVE_PADS, LANDING, DOWN = ("move to the landing spots", "move back above the pads",
                                                    "landing", "down")


_FORMATS = {"poly4d": HighLevelCommander.TRAJECTORY_TYPE_POLY4D,
            "compressed": HighLevelCommander.TRAJECTORY_TYPE_POLY4D_COMPRESSED}
_WATCH_PERIOD = 0.02  # s between two looks at every drone while flying
_RETRY_PERIOD = 0.5  # s between two land commands to a drone not heard from
_START_SWITCH_INTERVAL = 5e-5  # s, GIL switch interval while the start packets go out
#: m: a set-point this far from the start has left it (a held go_to set-point sits on the start to float precision)
LEAVE_M = 0.01
_BARRIER_TIMEOUT = 2.0  # s, the longest wait for the start threads
#: s of state samples averaged into where a drone sits (the estimate's white noise, cm per sample, averages out)
PAD_AVERAGE = 0.5


class Phase(enum.Enum):
    """Where a flight stands; the steps only move it forward."""

    IDLE = "idle"  # nothing connected yet
    CONNECTED = "connected"
    CHECKED = "checked"  # preflight passed
    UPLOADED = "uploaded"  # trajectories written, read back and defined
    AIRBORNE = "airborne"  # take-off sent: motors on, the trajectories not started
    FLYING = "flying"  # start sent
    DOWN = "down"  # landed (or motors stopped) after being airborne

    @property
    def airborne(self) -> bool:
        """Whether drones may be in the air: leaving the flight now must land them."""
        return self in (Phase.AIRBORNE, Phase.FLYING)


class TrajectoryLike(Protocol):
    """What the uploader needs of a compiled trajectory (core.trajectory.Trajectory)."""

    @property
    def duration(self) -> float: ...

    def eval(self, t: float | np.ndarray, order: int = 0) -> np.ndarray: ...


class DroneLike(Protocol):
    """One drone of a bundle (formats.bundle's drone record); read-only, as that frozen record is."""

    @property
    def name(self) -> str: ...
    @property
    def start(self) -> np.ndarray: ...
    @property
    def goal(self) -> np.ndarray: ...
    @property
    def body_radii(self) -> np.ndarray: ...
    @property
    def obstacle_radius(self) -> float: ...
    @property
    def format(self) -> str: ...
    @property
    def n_pieces(self) -> int: ...
    @property
    def data(self) -> bytes: ...
    @property
    def trajectory(self) -> TrajectoryLike: ...


class BundleLike(Protocol):
    """What the uploader needs of a bundle (formats.bundle.Bundle)."""

    @property
    def drones(self) -> Sequence[DroneLike]: ...

    @property
    def duration(self) -> float: ...


class Observer(Protocol):
    """Receives progress: a status line per drone and upload progress in bytes (the CLI draws them)."""

    def status(self, name: str, text: str) -> None: ...

    def upload(self, name: str, done: int, total: int) -> None: ...


class Quiet:
    """An observer that only logs."""

    def status(self, name: str, text: str) -> None:
        logger.info("drone %s: %s", name, text)

    def upload(self, name: str, done: int, total: int) -> None:
        logger.debug("drone %s: uploaded %d/%d bytes", name, done, total)


@dataclass(frozen=True)
class FlightOptions:
    """How to fly: fault policy, log rate, timing and the checks' limits."""

    on_fault: Literal["land", "hover"] = "land"
    log_rate: float = 50.0  # Hz, 1..100, state samples per second in the logs
    goto_start: bool = False  # fly each drone to its start instead of refusing one that is not there
    dry_run: bool = False  # everything up to (not including) take-off
    limits: preflight.PreflightLimits = field(default_factory=preflight.PreflightLimits)
    timeout: float = 5.0  # s, the longest wait for any one answer from a drone
    connect_timeout: float = 10.0  # s, to connect (TOC and parameter download)
    converge_timeout: float = 10.0  # s, for the position estimate to settle
    reset_estimator: bool = True  # kalman.resetEstimation before the convergence check
    takeoff_speed: float = 0.4  # m/s average climb
    move_speed: float = 0.3  # m/s average speed of the move to start
    land_speed: float = 0.3  # m/s average descent
    settle: float = 0.5  # s of rest after the take-off and after the move to start
    hover_time: float = 10.0  # s the others hold on a fault with on_fault="hover" before landing
    min_motion: float = 1.0  # s, the shortest take-off, move to start and landing
    start_deadline: float = 0.2  # s after which a drone whose trajectory start is not confirmed counts as lost
    close_timeout: float = 5.0  # s, the longest wait for the links to close
    reach_time: float = 10.0  # s the landing goes on sending land to a drone it no longer hears from
    #: one thread back to back, or a thread per link; sequential measured less skew (tests/uploader/bench_start_skew.py)
    start_mode: Literal["sequential", "barrier"] = "sequential"
    group: int = 1  # group bit mask the swarm is put in and started with
    trajectory_id: int = 1
    unsafe_aborts: bool = False  # fly a bundle whose abort contingency is missing or not verified safe

    def __post_init__(self) -> None:
        if not 1.0 <= self.log_rate <= 100.0:
            raise InputError(f"log_rate: expected 1..100 Hz, got {self.log_rate:g}")
        if self.on_fault not in ("land", "hover"):
            raise InputError(f"on_fault: expected 'land' or 'hover', got {self.on_fault!r}")
        if self.start_mode not in ("sequential", "barrier"):
            raise InputError(f"start_mode: expected 'sequential' or 'barrier', got {self.start_mode!r}")
        if not 1 <= self.group <= 255 or not 0 <= self.trajectory_id <= 30:
            raise InputError(f"group, trajectory_id: expected a mask 1..255 and an id 0..30, got {self.group} and "
                             f"{self.trajectory_id}")
        if not (self.min_motion > 0 and self.start_deadline > 0 and self.close_timeout > 0):
            raise InputError("min_motion, start_deadline, close_timeout: expected positive seconds/metres, got "
                             f"{self.min_motion}, {self.start_deadline}, {self.close_timeout}")
        if not 0 <= self.reach_time <= 600:
            raise InputError(f"reach_time: expected 0..600 s, got {self.reach_time}")

    def climb_time(self, climb: float) -> float:
        """Seconds of a take-off climbing `climb` m (the fast-forward flight uses the same timeline)."""
        return max(self.min_motion, climb / self.takeoff_speed)

    def move_time(self, reach: float) -> float:
        """Seconds of a horizontal move over `reach` m (to the start, above a landing spot or back above a pad)."""
        return max(self.min_motion, reach / self.move_speed)

    def land_time(self, height: float) -> float:
        """Seconds of a landing from `height` m."""
        return max(self.min_motion, height / self.land_speed)

    @property
    def log_period_ms(self) -> int:
        """The log period in the firmware's 10 ms steps."""
        return int(max(1, round(100.0 / self.log_rate)) * 10)


@dataclass(frozen=True)
class DroneResult:
    """What happened to one drone: outcome (ok, dry-run, refused, failed, landed early, interrupted) and why."""

    name: str
    uri: str
    outcome: Outcome
    reason: str | None = None
    log: str | None = None
    pad: tuple[float, float, float] | None = None  # where it sat before take-off (measured at the preflight)
    landing: tuple[float, float, float] | None = None  # the landing spot it was given
    #: how it ended if it took off (uploader.endings): landed, not confirmed down (where, when) or stopped in the air
    ending: str | None = None


@dataclass(frozen=True)
class RunResult:
    """The outcome of a run; `stage` says where it ended: done, preflight, flight or interrupted."""

    ok: bool
    stage: Stage
    reason: str | None
    drones: tuple[DroneResult, ...]
    start_skew_ms: float | None = None
    skew_source: SkewSource | None = None
    started_at: float | None = None
    run_dir: str | None = None
    aborted_at: float | None = None  # s since the planned synchronised start when a failure or Ctrl-C cut the flight
    #: when each stage of the flight began (take-off, move to start, trajectory, …, down), s since that start
    timeline: Mapping[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The `mapfly go --json` record."""
        return {"ok": self.ok, "run_dir": self.run_dir, "start_skew_ms": self.start_skew_ms,
                "skew_source": self.skew_source, "reason": self.reason,
                "drones": [{"name": d.name, "uri": d.uri, "outcome": d.outcome, "reason": d.reason,
                            "ending": d.ending} for d in self.drones],
                "not_confirmed_down": self.not_down}

    @property
    def not_down(self) -> list[str]:
        """The drones that took off and are not confirmed down (they may still be flying)."""
        return [d.name for d in self.drones if d.outcome == NOT_DOWN]


@dataclass
class _Drone:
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


class Flight:
    """A bundle flown by a set of Crazyflies, step by step; use as a context manager: leaving it by any exception
    (or without landing) while airborne lands every drone, then the links close.

    `uris` maps each drone name of the bundle to a URI (or lists URIs in bundle order); `link_factory` makes
    each drone's link (cflib by default); `pads` names pads beyond the scene's (`compiler.pads.GivenPads`).
    Steps, in order: connect, preflight, upload, takeoff, move_to_start, start, wait, land, disconnect. A step
    raises PreflightError (before take-off: nothing was flown) or FlightError (the swarm was landed or held)."""

    def __init__(self, bundle: BundleLike, uris: Mapping[str, str] | Sequence[str],
                 options: FlightOptions | None = None, *, observer: Observer | None = None,
                 run: RunFolder | None = None, link_factory: LinkFactory = CrazyflieLink,
                 mocap: MocapStream | None = None, pads: GivenPads | None = None,
                 params: Mapping[str, Sequence[FirmwareParam]] | None = None, watchdog: Watchdog | None = None
                 ) -> None:
        self.bundle = bundle
        self.watchdog = watchdog  # started at connect, armed at take-off: lands the drones if we die
        self.params = dict(params or {})  # drone → firmware parameters set (and read back) at the preflight
        self.mocap = mocap  # motion capture streamed to the drones from connect to disconnect, and checked
        self.options = options or FlightOptions()
        self.observer: Observer = observer or Quiet()
        self.run = run
        self._factory = link_factory
        names = [d.name for d in bundle.drones]
        mapping = dict(uris) if isinstance(uris, Mapping) else dict(zip(names, uris, strict=True))
        missing = [n for n in names if n not in mapping]
        if missing:
            raise InputError(f"uris: no URI for drone(s) {', '.join(missing)}")
        self.drones = [_Drone(d, mapping[d.name]) for d in bundle.drones]
        self.t0: float | None = None  # planned synchronised start, PC monotonic s
        self.started_at: float | None = None  # the same moment, unix s
        self.aborted_at: float | None = None  # s since t0 when the flight was cut short
        self.start_skew_ms: float | None = None
        self.skew_source: SkewSource | None = None
        self.phase = Phase.IDLE
        self._moves: tuple[float, float] | None = None  # (end of take-off, duration of the move to start)
        self.verticals_checked = False  # take-off, move to start and landing checked at the preflight
        self.margin = bundle_margin(bundle)  # m kept beyond every envelope in take-off and landing, as compiled
        self.pads: Pads = bundle_pads(bundle, pads)  # where each drone sits before take-off and lands
        self._sat_on: np.ndarray | None = None  # (n, 3) where the drones sat at the preflight
        self._timeline: dict[str, float] = {}  # stage → PC monotonic s it began (its first time)
        self.interrupts = Interrupts()  # which signal cut the flight; a second Ctrl-C while landing stops the motors
        self.locks = UriLocks({})  # one per drone URI from connect to disconnect: no other flight flies them
        self._took_off = False  # motors went on: closing a link may cut them only once its drone is known down
        arena = getattr(getattr(bundle, "scene", None), "arena", None)  # watched from motors on to motors off
        self.fence = geofence.Fence(None if arena is None else np.asarray(arena.lo, float),
                                    None if arena is None else np.asarray(arena.hi, float),
                                    self.options.limits.tracking_error)
        self._phase_plan = geofence.PhasePlan("take-off")  # the motion planned for the phase now flown

    def __enter__(self) -> Flight:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: object) -> None:
        """Land every drone if any may be airborne (whatever ended the block), then close the links."""
        try:
            if self.phase.airborne:
                if exc is None:
                    cause = "the flight was left while airborne"
                else:
                    cause = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                    logger.error("leaving the flight in the air (%s): landing every drone", cause)
                outcome = INTERRUPTED if isinstance(exc, KeyboardInterrupt) else FAILED
                self.abort({}, outcome, cause=f"landed: {cause}" if outcome == FAILED else None)
        finally:
            self.disconnect()

    def _require(self, phases: Sequence[Phase], message: str) -> None:
        if self.phase not in phases:
            raise UsageError(f"{message} (the flight is {self.phase.value})")

    # steps before take-off --------------------------------------------------------------------------------------
    def connect(self) -> None:
        """Lock every drone's URI (`uploader.locks`: refused if another flight holds one), connect every drone in
        parallel and start its state and health logs."""
        self._require((Phase.IDLE,), "connect once, first")
        opts = self.options
        if self.mocap is not None:  # every drone's rigid body found before any link opens
            why = self.mocap.match([d.name for d in self.drones], self.pads.pads, opts.limits.start_tolerance)
            if why:
                self._refuse(why, PreflightError)

        self.locks, taken = UriLocks.acquire([d.uri for d in self.drones])
        if taken:
            self.locks.release()
            self._refuse({d.name: f"{d.uri}: {taken[d.uri]}" for d in self.drones if d.uri in taken}, PreflightError)
        if self.watchdog is not None:
            self.watchdog.start(tuple(self.locks.fds.values()))

        def one(d: _Drone) -> None:
            self.observer.status(d.name, f"connecting {d.uri}")
            link = self._factory(d.uri, opts.connect_timeout)
            link.connect()
            link.timeout = opts.timeout
            d.link = link
            if self.mocap is not None:
                self.mocap.attach(d.name, link)
            link.start_logging(opts.log_period_ms)
            self.observer.status(d.name, "connected")

        self._each(one, "connecting", PreflightError)
        self.phase = Phase.CONNECTED

    def preflight(self) -> None:
        """Check every drone: estimate converged, battery, at its start (unless goto_start), trajectory fits."""
        self._require((Phase.CONNECTED,), "the preflight runs once, after connecting")
        opts, lim = self.options, self.options.limits
        self._check_params()

        pads = {d.name: pad for d, pad in zip(self.drones, self.pads.pads, strict=True)}

        def one(d: _Drone) -> None:
            link = self._link(d)
            problem = preflight.memory_problem(len(d.plan.data), d.plan.n_pieces, d.plan.format,
                                               link.trajectory_memory_size)
            if problem is None and d.plan.format not in _FORMATS:
                problem = f"unknown trajectory format {d.plan.format!r}"
            if problem is None and self.mocap is not None:
                problem = self.mocap.rest_problem(d.name, pads[d.name], lim.start_tolerance)
            if problem is not None:
                raise _Refused(problem)
            self._set_params(d, link)
            if opts.reset_estimator:
                self.observer.status(d.name, "resetting the position estimate")
                link.set_param("kalman.resetEstimation", 1)
                link.set_param("kalman.resetEstimation", 0)
                time.sleep(HEALTH_WINDOW * 0.1)  # a fresh window of variances after the reset
            self.observer.status(d.name, "waiting for the position estimate")
            deadline = time.monotonic() + opts.converge_timeout
            while (problem := preflight.estimate_problem(link.health, HEALTH_WINDOW, lim)) is not None:
                if time.monotonic() > deadline:
                    raise _Refused(f"{problem} after {opts.converge_timeout:g} s")
                if link.lost:
                    raise LinkError(link.uri, f"link lost: {link.lost}")
                time.sleep(0.05)
            if not np.all(np.isfinite(link.state[1])):
                raise _Refused("no state estimate received")
            problem = preflight.battery_problem(link.health, lim)
            if problem is None and self.mocap is not None:
                problem = self.mocap.agree_problem(d.name, _mean_position(link, PAD_AVERAGE))
            if problem is None and not opts.goto_start:
                pad, start = pads[d.name], np.asarray(d.plan.start, float)
                what = "start" if np.allclose(pad[:2], start[:2]) else "pad"
                problem = preflight.start_problem(link.state[1][:3], pad, lim, what)
            if problem is not None:
                raise _Refused(problem)
            d.sits_at = _mean_position(link, PAD_AVERAGE)
            self.observer.status(d.name, "preflight passed")

        self._each(one, "preflight", PreflightError)
        self._plan_verticals()
        self.phase = Phase.CHECKED

    def _check_params(self) -> None:
        """Every firmware parameter to set exists on its drone and takes its value (the drones' TOCs, which arrived
        at connection: no radio traffic); else an InputError naming the file, the line and the parameter."""
        for d in self.drones:
            for p in self.params.get(d.name, ()):
                problem = self._link(d).param_problem(p.name, p.value)
                if problem is not None:
                    raise InputError(f"firmware_params {p.name} for drone {d.name} ({d.uri}): {problem}", p.file,
                                     p.line)

    def _set_params(self, d: _Drone, link: DroneLink) -> None:
        """Set the drone's firmware parameters (each confirmed by its echo), then read each back from the drone."""
        params = self.params.get(d.name, ())
        for p in params:
            link.set_param(p.name, p.value)
        for p in params:
            if p.name in TRIGGERS:
                continue
            back = float(link.read_param(p.name))
            if not np.isclose(back, p.value, rtol=1e-6, atol=1e-9):
                raise _Refused(f"firmware parameter {p.name} reads back {back:g} after setting {p.value:g}")
        if params:
            self.observer.status(d.name, f"{len(params)} firmware parameters set and read back")

    def _plan_verticals(self) -> None:
        """Check take-off (straight up from where each drone sits), the move to start, the move to above the
        landing spots and the landing (straight down to them) with the drones' ellipsoids (`compiler.verticals`);
        refuse (PreflightError naming the pair and the moment) what is not safe."""
        if self.pads.problem is not None:
            i, why = self.pads.problem
            self.drones[i].outcome, self.drones[i].reason = REFUSED, why
            raise PreflightError({self.drones[i].name: why})
        pads = np.array([d.sits_at if d.sits_at is not None else self._link(d).state[1][:3] for d in self.drones])
        self._sat_on = pads
        starts = np.array([np.asarray(d.plan.start[:3], float) for d in self.drones])
        goals = np.array([np.asarray(d.plan.goal[:3], float) for d in self.drones])
        radii = np.array([np.asarray(d.plan.body_radii, float) for d in self.drones])
        tops = np.column_stack([pads[:, :2], starts[:, 2]])
        floors = self.pads.landings
        over = np.column_stack([floors[:, :2], goals[:, 2]])
        for when, how, frm, to in (
            ("take-off", "climbing straight up from where it sits", pads, tops),
            ("the move to start", "moving from above where it sits to its start", tops, starts),
            ("the move to the landing spots", "moving from its goal to above its landing spot", goals, over),
            ("landing", "descending straight down to its landing spot", over, floors),
        ):
            _, conflict = stage_separation(frm[None], to[None], radii, self.margin)
            if conflict is not None:
                self._refuse_pair(conflict, when, how)
        self.verticals_checked = True

    def _refuse_pair(self, c: Conflict, when: str, how: str) -> None:
        a, b = self.drones[c.a], self.drones[c.b]
        grown = f", envelope grown by the {self.margin:g} m margin" if self.margin else ""
        why = (f"{when} not safe: separation {c.separation:.2f} (1 = touching{grown}) between drones {a.name} and "
               f"{b.name} {c.fraction:.0%} through it, each {how}; two drones cannot share a pad or a column")
        for d in (a, b):
            d.outcome, d.reason = REFUSED, why
            self.observer.status(d.name, f"refused: {why}")
        raise PreflightError({a.name: why, b.name: why})

    def upload(self) -> None:
        """Upload each trajectory, read it back and compare, define it and put the drone in the start group."""
        self._require((Phase.CHECKED,), "nothing is uploaded before the preflight has passed")
        opts = self.options

        def one(d: _Drone) -> None:
            link, data = self._link(d), bytes(d.plan.data)
            self.observer.status(d.name, f"uploading {len(data)} bytes")
            link.write_trajectory(data, lambda done: self.observer.upload(d.name, done, len(data)))
            self.observer.status(d.name, "verifying")
            back = link.read_trajectory(len(data))
            if back != data:
                first = next((i for i, (a, b) in enumerate(zip(back, data, strict=False)) if a != b),
                             min(len(back), len(data)))
                raise _Refused(f"read-back differs from the upload at byte {first} of {len(data)}")
            link.hl.define_trajectory(opts.trajectory_id, 0, d.plan.n_pieces, type=_FORMATS[d.plan.format])
            if link.has_param("hlCommander.groupmask"):
                link.set_param("hlCommander.groupmask", opts.group)  # confirmed by the drone's echo
            else:
                link.hl.set_group_mask(opts.group)
            self.observer.status(d.name, f"uploaded and verified ({len(data)} bytes)")

        self._each(one, "uploading", PreflightError)
        self.phase = Phase.UPLOADED

    # flight ---------------------------------------------------------------------------------------------------------
    def takeoff(self) -> None:
        """Plan the timeline (take-off, move to start, start at T0), open the logs, take off to each start height."""
        if self.options.dry_run:
            raise UsageError("a dry run does not take off")
        self._require((Phase.UPLOADED,), "take off only after the preflight and a verified upload")
        if not self.verticals_checked:
            raise UsageError("take off only after the preflight and a verified upload")
        opts = self.options
        states = [self._link(d).state[1] for d in self.drones]
        climb = max(float(d.plan.start[2] - s[2]) for d, s in zip(self.drones, states, strict=True))
        t_up = opts.climb_time(climb)
        reach = max(float(np.linalg.norm(np.asarray(d.plan.start[:2]) - s[:2]))
                    for d, s in zip(self.drones, states, strict=True))
        t_move = opts.move_time(reach)
        if self.watchdog is not None:
            sat = self._sat_on if self._sat_on is not None else np.array([s[:3] for s in states])
            spots = tuple((float(p[0]), float(p[1]), float(p[2])) for p in sat)
            self.watchdog.arm(WatchPlan(tuple(d.uri for d in self.drones), spots,
                                        tuple(float(d.plan.start[2]) for d in self.drones), t_move,
                                        opts.land_time(max(float(d.plan.start[2]) for d in self.drones)),
                                        contingency=contingency.watch_table(self)),
                              tuple(self.locks.fds.values()))
        self.phase = Phase.AIRBORNE
        self._took_off = True
        for d in self.drones:
            self._link(d).hl.takeoff(float(d.plan.start[2]), t_up, group_mask=0, yaw=0.0)
        now = time.monotonic()  # the timeline runs from when the take-off went out
        self._mark(TAKE_OFF, now)
        up_end = now + t_up + opts.settle
        move_end = up_end + t_move + opts.settle
        self._moves = (up_end, t_move)
        self.t0 = move_end
        self.started_at = time.time() + (move_end - now)
        self._open_logs()
        for d in self.drones:
            self.observer.status(d.name, f"taking off to {d.plan.start[2]:.2f} m")
        pads = np.array([s[:3] for s in states])
        self._phase_plan = geofence.PhasePlan(TAKE_OFF, pads, self._tops(pads))
        self._watch(up_end)
        self._check_reached([np.array([s[0], s[1], d.plan.start[2]]) for d, s in zip(self.drones, states, strict=True)],
                            "did not reach its take-off height")

    def move_to_start(self) -> None:
        """Fly every drone to the first point of its trajectory and hold there until the synchronised start."""
        self._require((Phase.AIRBORNE,), "take off first")
        if self._moves is None or self.t0 is None:
            raise UsageError("take off first")
        _, t_move = self._moves
        self._mark(MOVE_TO_START)
        sat = np.array([self._link(d).state[1][:3] for d in self.drones])
        self._phase_plan = geofence.PhasePlan(MOVE_TO_START, self._tops(sat), self._starts())
        for d in self.drones:
            x, y, z = (float(v) for v in d.plan.start[:3])
            self._link(d).hl.go_to(x, y, z, 0.0, t_move, group_mask=0)
            self.observer.status(d.name, "moving to start")
        self._watch(self.t0 - 0.05)
        self._check_reached([np.asarray(d.plan.start[:3], float) for d in self.drones], "did not reach its start")

    def start(self) -> None:
        """At T0 send start-trajectory (with the group mask) to every link, then confirm each drone's start: by the
        start instant it reports (within start_deadline), else by its logged set-point leaving the start (within
        start_deadline of when its trajectory leaves it, checked on through `wait`). A drone whose start is not
        confirmed in time counts as lost: every drone lands (FlightError names it). The skew is the spread of the
        drones' own start instants."""
        self._require((Phase.AIRBORNE,), "start only after the take-off and the move to start")
        if self.t0 is None:
            raise UsageError("take off first")
        opts = self.options
        for d in self.drones:
            d.instant_before = self._link(d).start_instant
        self.phase = Phase.FLYING
        self._mark(TRAJECTORY, self.t0)
        self._phase_plan = geofence.PhasePlan(TRAJECTORY)  # tracking follows the trajectory; the arena is watched
        times = send_start([self._link(d).hl for d in self.drones], self.t0, opts.start_mode, opts.trajectory_id,
                           opts.group)
        if self.watchdog is not None:
            self.watchdog.flying(self.t0)
        for d, t in zip(self.drones, times, strict=True):
            d.sent_start = t
            d.confirm_by = self._confirm_deadline(d, t)
            self.observer.status(d.name, "flying")
        reporting = [d.confirm_by for d in self.drones if d.confirm_by is not None and self._link(d).reports_start]
        self._watch(max(reporting, default=time.monotonic()) + _WATCH_PERIOD, tracking=True,
                    done=lambda: all(d.started is not None for d in self.drones if self._link(d).reports_start))
        self._update_skew()

    def _confirm_deadline(self, d: _Drone, sent: float) -> float | None:
        """PC time by which the drone's start must show: start_deadline after the send when the drone reports its
        start instant, else after its trajectory first leaves the start (None if it never does)."""
        deadline = self.options.start_deadline
        if self._link(d).reports_start:
            return sent + deadline
        tau = _leave_time(d.plan)
        if tau is None:
            logger.warning("drone %s: its trajectory never leaves its start; its start cannot be confirmed", d.name)
            return None
        return max(sent, self._t0()) + tau + deadline

    def _start_problems(self) -> dict[str, str]:
        """Confirm the starts that show now; the reason for every drone whose start is overdue: whose data, stamped
        by its own clock, go past its confirmation deadline without the start."""
        reasons = {}
        confirmed = False
        for d in self.drones:
            if d.started is not None or d.confirm_by is None or d.outcome is not None or d.sent_start is None:
                continue
            link = self._link(d)
            if link.reports_start:
                instant = link.start_instant
                if instant is not None and instant != d.instant_before:
                    d.started, d.start_source = instant, SkewSource.DRONE
            else:
                t_sp, sp = link.setpoint
                start = np.asarray(d.plan.start[:3], float)
                if t_sp > d.sent_start and np.linalg.norm(sp - start) >= LEAVE_M:
                    d.started, d.start_source = t_sp - _tau_of(d.plan, sp), SkewSource.SETPOINT
            confirmed = confirmed or d.started is not None
            if d.started is None and _heard_until(link) > d.confirm_by:  # by the drone's clock: its data may lag
                late = self.options.start_deadline
                reasons[d.name] = (f"start lost: no trajectory start reported within {late:g} s of the start command"
                                   if link.reports_start else
                                   f"start lost: its set-point still held the start {late:g} s after its "
                                   "trajectory leaves it")
        if confirmed and self.watchdog is not None:  # its contingency runs on each drone's own clock
            self.watchdog.started([d.started for d in self.drones])
        return reasons

    def _update_skew(self) -> None:
        """Start skew from the drones' own start instants once all are known; until then from the send times."""
        if all(d.started is not None for d in self.drones):
            instants = [float(d.started) for d in self.drones if d.started is not None]
            self.start_skew_ms = 1e3 * float(np.ptp(instants))
            sources = {d.start_source for d in self.drones}
            self.skew_source = SkewSource.DRONE if sources == {SkewSource.DRONE} else SkewSource.SETPOINT
        elif self.skew_source is None:
            sent = [float(d.sent_start) for d in self.drones if d.sent_start is not None]
            self.start_skew_ms, self.skew_source = 1e3 * float(np.ptp(sent)), SkewSource.SEND
        logger.info("start skew %.3f ms (%s)", self.start_skew_ms, self.skew_source)

    def wait(self) -> None:
        """Watch every drone until the trajectories end (plus the settle time): silence, battery, tracking, and
        the starts not confirmed yet."""
        self._require((Phase.FLYING,), "start first")
        self._watch(self._t0() + self.bundle.duration + self.options.settle, tracking=True)
        self._update_skew()

    def land(self) -> None:
        """Land every drone where it is and check each is down (a drone still up gets the land command once more,
        a lost packet being the likely cause), then stop the motors. An exception on the way leaves the flight
        airborne, so leaving it (or `abort`) lands again."""
        self._require((Phase.AIRBORNE, Phase.FLYING), "land only when airborne")
        self._move_to_landing_spots()
        self._move_above_pads()
        try:
            self._bring_down([d for d in self.drones if d.outcome is None])
        finally:
            self._down()
        problems = {d.name: str(d.ending) for d in self.drones if d.ending is not None and d.ending.down is not
                    Down.LANDED}
        for d in self.drones:
            if d.outcome is None:
                d.outcome = FAILED if d.name in problems else OK
        self._settle_outcomes()
        if problems:
            raise FlightError(problems)

    def _move_to_landing_spots(self) -> None:
        """After the trajectories, fly the drones whose landing spot is not below their goal to above it, at their
        goal height, all together (the stage `_plan_verticals` checked)."""
        if self.phase is not Phase.FLYING:
            return
        moves = [(d, spot) for d, spot in zip(self.drones, self.pads.landings, strict=True)
                 if d.outcome is None and not np.allclose(spot[:2], np.asarray(d.plan.goal[:2], float))]
        if not moves:
            return
        reach = max(float(np.linalg.norm(spot[:2] - np.asarray(d.plan.goal[:2], float))) for d, spot in moves)
        self._mark(TO_LANDING_SPOTS)
        t_move = self.options.move_time(reach)
        goals = np.array([np.asarray(d.plan.goal[:3], float) for d in self.drones])
        over = goals.copy()
        for d, spot in moves:
            over[self.drones.index(d), :2] = spot[:2]
        self._phase_plan = geofence.PhasePlan(TO_LANDING_SPOTS, goals, over)
        if self.watchdog is not None:  # should this process die now: straight down once above the spots
            self.watchdog.landing(time.monotonic() + t_move + self.options.settle,
                                  self.options.land_time(float(goals[:, 2].max())))
        for d, spot in moves:
            self._link(d).hl.go_to(float(spot[0]), float(spot[1]), float(d.plan.goal[2]), 0.0, t_move, group_mask=0)
            self.observer.status(d.name, "moving above its landing spot")
        self._watch(time.monotonic() + t_move + self.options.settle)

    def _move_above_pads(self) -> None:
        """Before the trajectories (airborne, not flying), fly every drone back above where it sat, at its height,
        all together: the checked move to start walked backwards, so the landing is the checked climb reversed."""
        if self.phase is not Phase.AIRBORNE or self._sat_on is None:
            return
        targets = []
        for d, pad in zip(self.drones, self._sat_on, strict=True):
            if d.link is not None and d.link.lost is None:
                x, y, z = (float(v) for v in _position(d.link))
                targets.append((d, float(pad[0]), float(pad[1]), z, float(np.hypot(pad[0] - x, pad[1] - y))))
        reach = max((t[4] for t in targets), default=0.0)
        if reach < LEAVE_M:
            return
        t_move = self.options.move_time(reach)
        self._mark(BACK_ABOVE_PADS)
        self._phase_plan = geofence.PhasePlan(BACK_ABOVE_PADS)
        for d, x, y, z, _ in targets:
            try:
                self._link(d).hl.go_to(x, y, z, 0.0, t_move, group_mask=0)
            except Exception:
                logger.exception("drone %s: go_to above its pad failed", d.name)
            self.observer.status(d.name, "moving back above its pad")
        self._pause_fenced(t_move + self.options.settle)

    def disconnect(self) -> None:
        """Close the logs and the links, in parallel (cflib takes up to a second per link), waiting at most
        close_timeout s; idempotent. Closing stops the motors, except of a drone not confirmed down (which may
        still fly): call it only on the ground."""
        if self.mocap is not None:  # the motors are off (or never ran): external position is no longer needed
            self.mocap.stop()
        links = [(d.link, self._may_stop(d)) for d in self.drones if d.link is not None]
        for d in self.drones:
            d.link = None
            if d.log is not None:
                d.log.close()
        closers = [threading.Thread(target=_close, args=link, name="mapfly-close", daemon=True) for link in links]
        for th in closers:
            th.start()
        deadline = time.monotonic() + self.options.close_timeout
        for th in closers:
            th.join(max(0.0, deadline - time.monotonic()))
        if any(th.is_alive() for th in closers):
            logger.warning("a link did not close within %g s", self.options.close_timeout)
        self._release_watchdog()
        self.locks.release()

    # faults ---------------------------------------------------------------------------------------------------------
    def abort(self, reasons: Mapping[str, str], outcome: Outcome = FAILED, cause: str | None = None) -> None:
        """The one abort path (a failed check, a geofence breach, an exception, Ctrl-C, SIGTERM, SIGHUP): mark the
        drones named in `reasons`, land or hold the rest, then land all; the others' reason is `cause` (default:
        another drone failed). No motor is cut in the air, except by the operator: a second Ctrl-C within
        `uploader.interrupts.EMERGENCY_WINDOW` s while landing stops every motor at once (said when the first
        Ctrl-C starts the landing)."""
        for d in self.drones:
            if d.name in reasons:
                d.outcome, d.reason = outcome, reasons[d.name]
                self.observer.status(d.name, f"{outcome}: {d.reason}")
        if not self.phase.airborne:
            return
        if self.t0 is not None and self.aborted_at is None:
            self.aborted_at = time.monotonic() - self.t0
        hover = self.options.hover_time if self.options.on_fault == "hover" and outcome == FAILED else 0.0
        try:
            if hover and not contingency.covers(self):
                self._hold_others(reasons)
                hover = 0.0
        except KeyboardInterrupt:
            logger.warning("interrupted while holding: landing")
        ctrl_c = outcome == INTERRUPTED and self.interrupts.signal in (None, signal.SIGINT)
        try:
            with self.interrupts.landing(ctrl_c):
                # the bundle's verified brake (held `hover` s) and move above the landing spots, or back above
                # the pads before the trajectories; then the landing, confirmed
                contingency.fly(self, hover)
                self._bring_down([d for d in self.drones if d.link is not None])
        except EmergencyStop:
            self._emergency_stop()
        finally:
            self._down()
        default = cause or ("landed because another drone failed" if outcome == FAILED else None)
        for d in self.drones:
            if d.outcome is None:
                d.outcome = LANDED if outcome == FAILED else outcome
                d.reason = d.reason or default
        self._settle_outcomes()

    def _emergency_stop(self) -> None:
        """The operator's emergency stop: cut every motor now; a drone not yet confirmed down was stopped in the
        air (at its last height)."""
        logger.warning("second Ctrl-C: emergency stop, every motor cut")
        for d in self.drones:
            if d.link is None:
                continue
            z, t = self._last_seen(d)
            down = self._confirmed_down(d)
            _stop(d)
            if d.ending is None:
                d.ending = Ending(Down.LANDED if down else Down.STOPPED if self._heard(d) else Down.NOT_DOWN, z, t)

    def _settle_outcomes(self) -> None:
        """A drone not confirmed down (or stopped in the air) has that outcome, whatever else happened to it (its
        reason keeps why); every drone that took off shows its ending."""
        for d in self.drones:
            if d.ending is None:
                continue
            if d.ending.down is not Down.LANDED:
                d.reason = "; ".join(r for r in (d.reason, str(d.ending)) if r)
                d.outcome = NOT_DOWN if d.ending.down is Down.NOT_DOWN else STOPPED
            landed = d.ending.down is Down.LANDED
            self.observer.status(d.name, ("landed" if d.outcome == OK else str(d.outcome)) if landed else str(d.ending))

    def _hold_others(self, reasons: Mapping[str, str]) -> None:
        """Hold the healthy drones where they are for hover_time s (land the failed ones), then return."""
        for d in self.drones:
            link = self._link(d)
            if d.name in reasons:
                continue
            x, y, z = (float(v) for v in link.state[1][:3])
            link.hl.go_to(x, y, z, 0.0, 1.0, group_mask=0)
            self.observer.status(d.name, f"holding for {self.options.hover_time:g} s")
        for d in self.drones:
            if d.name in reasons:
                self._link(d).hl.land(0.0, 2.0, group_mask=0, yaw=0.0)
        _pause(self.options.hover_time)

    # results --------------------------------------------------------------------------------------------------------
    def result(self, stage: Stage, reason: str | None) -> RunResult:
        """The RunResult of the flight as it stands; drones without an outcome get `default`."""
        stage = Stage(stage)
        default = {Stage.DONE: DRY_RUN if self.options.dry_run else OK, Stage.PREFLIGHT: REFUSED,
                   Stage.RUNNING: PENDING, Stage.INTERRUPTED: INTERRUPTED}.get(stage, FAILED)
        # a drone that passed its own checks when another was refused says so, rather than nothing
        passed = ("passed its own checks; nobody took off because another drone was refused"
                  if stage == Stage.PREFLIGHT else None)
        sat = self._sat_on if self._sat_on is not None else self.pads.pads
        drones = tuple(DroneResult(d.name, d.uri, d.outcome or default,
                                   _joined(d.reason or (passed if d.outcome is None else None),
                                           None if d.log is None else d.log.problem),
                                   d.log.path.name if d.log is not None else None, _xyz(pad), _xyz(spot),
                                   None if d.ending is None else str(d.ending))
                       for d, pad, spot in zip(self.drones, sat, self.pads.landings, strict=True))
        timeline = {} if self.t0 is None else {k: round(v - self.t0, 4) for k, v in self._timeline.items()}
        ok = stage == Stage.DONE and all(r.outcome in (OK, DRY_RUN) for r in drones)
        return RunResult(ok, stage, reason, drones, self.start_skew_ms, self.skew_source, self.started_at,
                         str(self.run.path) if self.run is not None else None, self.aborted_at, timeline)

    def down_text(self) -> str:
        """How the drones ended, for a run's reason: every drone landed, or which are not (uploader.endings)."""
        endings = {d.name: d.ending for d in self.drones if d.ending is not None}
        up = summary(endings)
        if up is not None:
            return up
        stopped = [n for n, e in endings.items() if e.down is Down.STOPPED]
        if stopped:
            return f"emergency stop: drone(s) {', '.join(stopped)} stopped in the air, the others landed"
        return "every drone was landed"

    # helpers --------------------------------------------------------------------------------------------------------
    def _t0(self) -> float:
        if self.t0 is None:
            raise UsageError("take off first")
        return self.t0

    def _link(self, d: _Drone) -> DroneLink:
        if d.link is None:
            raise UsageError(f"drone {d.name} is not connected")
        return d.link

    def _each(self, fn: Callable[[_Drone], None], step: str, error: type[PreflightError]) -> None:
        """Run `fn` for every drone in parallel; collect each drone's failure into one `error`."""
        reasons: dict[str, str] = {}
        with ThreadPoolExecutor(max_workers=len(self.drones), thread_name_prefix=f"mapfly-{step}") as pool:
            futures = {pool.submit(fn, d): d for d in self.drones}
            pending = set(futures)
            while pending:  # short waits, so Ctrl-C is seen at once
                _, pending = wait(pending, timeout=0.1)
            for fut, d in futures.items():
                exc = fut.exception()
                if isinstance(exc, _Refused | LinkError):
                    reasons[d.name] = f"{d.uri}: {exc.reason}" if isinstance(exc, LinkError) else str(exc)
                elif exc is not None:
                    raise exc
        if reasons:
            self._refuse(reasons, error)

    def _refuse(self, reasons: Mapping[str, str], error: type[PreflightError]) -> None:
        """Mark the drones named in `reasons` refused (the others fly with them or not at all) and raise `error`."""
        for d in self.drones:
            if d.name in reasons:
                d.outcome, d.reason = REFUSED, reasons[d.name]
                self.observer.status(d.name, f"refused: {d.reason}")
        raise error(dict(reasons))

    def _open_logs(self) -> None:
        if self.run is None or self.t0 is None:
            return
        t0 = self.t0
        for d in self.drones:
            log = self.run.open_log(d.name)
            d.log = log
            self._link(d).set_sink(_shifted(log, t0))

    def _watch(self, until: float, tracking: bool = False, done: Callable[[], bool] | None = None) -> None:
        """Look at every drone until its own clock has reached `until` (monotonic s: until a sample it stamped
        then has arrived, so data that reach the PC late are judged, not skipped) or `done()`; on a failure
        (including a start not confirmed in time, or a drone silent) abort the flight and raise FlightError."""
        lim = self.options.limits
        duration = float(self.bundle.duration)
        while (now := time.monotonic()) < until or any(self._link(d).state[0] < until for d in self.drones):
            reasons: dict[str, str] = self._start_problems() if self.phase is Phase.FLYING else {}
            for d in self.drones:
                link = self._link(d)
                if d.name in reasons:
                    continue
                if link.lost:
                    reasons[d.name] = f"link lost: {link.lost}"
                    continue
                t_sample, state = link.state
                health = link.health
                battery = float(health[-1, 3]) if len(health) else float("nan")
                if tracking and self.t0 is not None:  # the sample's drone instant into the drone's own trajectory
                    began = self.t0 if d.started is None else d.started
                    tau = min(max(t_sample - began, 0.0), duration)
                    planned = np.asarray(d.plan.trajectory.eval(tau))[..., :3].reshape(3)
                else:
                    planned = state[:3]
                problem = preflight.flight_problem(state, planned, battery, link.silent_for, lim)
                if problem is None and self.mocap is not None:
                    problem = self.mocap.flight_problem(d.name)
                if problem is not None:
                    reasons[d.name] = problem
            for name, why in self._fence_breaches().items():
                reasons.setdefault(name, why)
            if reasons:
                self.abort(reasons)
                raise FlightError(reasons)
            if done is not None and done():
                return
            time.sleep(min(_WATCH_PERIOD, until - now) if now < until else _WATCH_PERIOD)

    def _await_data(self, drones: Sequence[_Drone], at: float) -> None:
        """Wait until each drone still heard from has sent a sample its own clock stamped at `at` or later (data
        that reach the PC late, from a loaded simulator, are waited for, not read stale)."""
        silence = self.options.limits.silence
        while any(d.link is not None and d.link.lost is None and d.link.silent_for < silence
                  and d.link.state[0] < at for d in drones):
            time.sleep(_WATCH_PERIOD)

    def _check_reached(self, targets: Sequence[np.ndarray], what: str) -> None:
        tol = self.options.limits.start_tolerance
        reasons = {}
        for d, target in zip(self.drones, targets, strict=True):
            pos = self._link(d).state[1][:3]
            off = float(np.linalg.norm(pos - target))
            if not off <= tol:
                reasons[d.name] = f"{what} ({off:.2f} m away, tolerance {tol:g} m)"
        if reasons:
            self.abort(reasons)
            raise FlightError(reasons)

    def _bring_down(self, drones: Sequence[_Drone]) -> None:
        """Land the drones and confirm each down: a fresh estimate below LANDED_Z after its landing, and only then
        its motors are stopped, on the floor. One still up gets land again (a lost packet being the likely
        cause): once more while it is heard from, and for reach_time s while it is not (its trajectory runs on
        board without the link). Never cuts a motor in the air; each drone ends `landed` or `not confirmed down`."""
        self._mark(LANDING)
        pending = [d for d in drones if d.link is not None and d.ending is None]
        above = np.array([_position(d.link) if d.link is not None else np.full(3, np.nan) for d in self.drones])
        self._phase_plan = geofence.PhasePlan(LANDING, above, np.column_stack([above[:, :2], np.zeros(len(above))]))
        if self.watchdog is not None:
            tops = above[np.isfinite(above[:, 2]), 2]
            self.watchdog.landing(time.monotonic(), self.options.land_time(float(tops.max()) if len(tops) else 1.0))
        give_up = time.monotonic() + self.options.reach_time
        for attempt in itertools.count():
            t_land = self._send_land(pending)
            self._pause_fenced(t_land + self.options.settle if attempt < 2 else _RETRY_PERIOD)
            self._await_data(pending, time.monotonic())  # late data would show a landed drone still up
            for d in pending:
                if self._confirmed_down(d):
                    _stop(d)  # on the floor: the firmware idles after a landing; this makes sure
                    d.ending = Ending(Down.LANDED, *self._last_seen(d))
            pending = [d for d in pending if d.ending is None]
            if attempt >= 1:  # a drone heard from that did not land after two land commands will not
                pending = [d for d in pending if not self._heard(d)]
            if not pending or (attempt >= 1 and time.monotonic() > give_up):
                break
        for d in drones:
            if d.link is not None and d.ending is None:
                d.ending = Ending(Down.NOT_DOWN, *self._last_seen(d))
                logger.warning("drone %s: %s", d.name, d.ending)

    def _fence_breaches(self) -> dict[str, str]:
        """Why each drone breaches the geofence in the phase flown now (uploader.geofence)."""
        pos = np.array([_position(d.link) if d.link is not None else np.full(3, np.nan) for d in self.drones])
        found = geofence.breaches(pos, self.fence, self._phase_plan)
        return {self.drones[i].name: why for i, why in found.items()}

    def _pause_fenced(self, seconds: float) -> None:
        """Wait while the drones come down, watching the geofence: a breach cannot abort the landing it happens
        in, so it is a warning and part of the drone's reason (once per drone)."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            found = self._fence_breaches()
            for d in self.drones:
                why = found.get(d.name)
                if why is not None and "geofence" not in (d.reason or ""):
                    logger.warning("drone %s: %s", d.name, why)
                    d.reason = "; ".join(r for r in (d.reason, why) if r)
            time.sleep(min(_WATCH_PERIOD, left))

    def _tops(self, pads: np.ndarray) -> np.ndarray:
        """(n, 3): above each of `pads` at its drone's start height (the top of its take-off column)."""
        return np.column_stack([pads[:, :2], self._starts()[:, 2]])

    def _starts(self) -> np.ndarray:
        return np.array([np.asarray(d.plan.start[:3], float) for d in self.drones])

    def _may_stop(self, d: _Drone) -> bool:
        """Whether closing the drone's link may stop its motors: it never took off, or it is known down."""
        return not self._took_off or (d.ending is not None and d.ending.down is not Down.NOT_DOWN)

    def _heard(self, d: _Drone) -> bool:
        """Whether the drone's link is up and its state arrives."""
        return d.link is not None and d.link.lost is None and d.link.silent_for < self.options.limits.silence

    def _confirmed_down(self, d: _Drone) -> bool:
        return d.link is not None and self._heard(d) and _height(d.link) < LANDED_Z

    def _last_seen(self, d: _Drone) -> tuple[float, float | None]:
        """The drone's last known height (m) and when it was seen (s since the planned synchronised start)."""
        if d.link is None:
            return float("nan"), None
        t, state = d.link.state
        return float(state[2]), (t - self.t0 if self.t0 is not None and np.isfinite(t) else None)

    def _send_land(self, drones: Sequence[_Drone]) -> float:
        """Send land to the connected drones among `drones` (over a fresh link driver to one whose link was lost);
        returns the landing duration used. A send that fails is logged: the next attempt sends again."""
        targets = [d for d in drones if d.link is not None]
        heights = [_height(d.link) for d in targets if d.link is not None]
        top = max([h for h in heights if np.isfinite(h)], default=1.0)
        t_land = self.options.land_time(top)
        for d in targets:
            if d.link is None:
                continue
            try:
                if d.link.lost is None:
                    d.link.hl.land(0.0, t_land, group_mask=0, yaw=0.0)
                else:
                    why = landnow.land_now([d.uri], t_land)[d.uri]
                    if why is not None:
                        logger.warning("drone %s: land over a fresh link failed: %s", d.name, why)
            except Exception:  # cflib raises bare Exception on a dead link; the next attempt sends again
                logger.exception("drone %s: land failed", d.name)
            self.observer.status(d.name, "landing")
        return t_land

    def _down(self) -> None:
        """The flight is over: the drones landed, or were tried for as long as the landing allows."""
        if self.phase.airborne:
            self._mark(DOWN)
        self.phase = Phase.DOWN
        self._release_watchdog()

    def _release_watchdog(self) -> None:
        """Dismiss the watchdog once every drone that took off is down (or stopped by the operator); else hand it
        the drones not confirmed down, which it lands on its own."""
        if self.watchdog is None:
            return
        if not self._took_off:
            self.watchdog.done()
            return
        down = [d.uri for d in self.drones if d.ending is not None and d.ending.down is not Down.NOT_DOWN]
        if len(down) == len(self.drones):
            self.watchdog.done()
        else:
            self.watchdog.hand_over(down)

    def _mark(self, stage: str, at: float | None = None) -> None:
        """Note when a stage of the flight began (its first time only)."""
        self._timeline.setdefault(stage, time.monotonic() if at is None else at)


def _stop(d: _Drone) -> None:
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


def _joined(*parts: str | None) -> str | None:
    """The parts given, joined by "; " (None when there are none)."""
    return "; ".join(p for p in parts if p) or None


def _xyz(p: np.ndarray) -> tuple[float, float, float] | None:
    """A position for run.json (mm), or None when unknown."""
    x, y, z = (round(float(v), 3) for v in p[:3])
    return (x, y, z) if np.all(np.isfinite([x, y, z])) else None


def _heard_until(link: DroneLink) -> float:
    """PC time of the drone's latest set-point sample (where the start instant comes), else of its latest state
    sample: how far its own clock has been heard from."""
    t_sp = link.setpoint[0]
    return t_sp if np.isfinite(t_sp) else link.state[0]


def _height(link: DroneLink) -> float:
    return float(link.state[1][2])


def _position(link: DroneLink) -> np.ndarray:
    return np.asarray(link.state[1][:3], float)


def _mean_position(link: DroneLink, seconds: float) -> np.ndarray:
    """The mean of the distinct state samples that arrive within `seconds` (the latest one if none do)."""
    samples: dict[float, np.ndarray] = {}
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        t, state = link.state
        if np.all(np.isfinite(state[:3])):
            samples[t] = state[:3]
        time.sleep(_WATCH_PERIOD / 2)
    return np.mean(list(samples.values()), axis=0) if samples else _position(link)


def _leave_time(plan: DroneLike, dt: float = 0.01) -> float | None:
    """First time (s, to dt) the drone's trajectory is LEAVE_M from its start, or None if it never is."""
    traj = plan.trajectory
    end = float(traj.duration)
    ts = np.arange(0.0, end + dt, dt)
    pos = np.asarray(traj.eval(ts))[..., :3].reshape(-1, 3)
    away = np.flatnonzero(np.linalg.norm(pos - np.asarray(plan.start[:3], float), axis=1) >= LEAVE_M)
    return float(ts[away[0]]) if len(away) else None


def _tau_of(plan: DroneLike, setpoint: np.ndarray, dt: float = 5e-4) -> float:
    """The trajectory time (s) at which the plan is nearest `setpoint`, searched from its start to a second after
    it leaves the start: how far into its trajectory a drone with that set-point is."""
    lead = _leave_time(plan) or 0.0
    ts = np.arange(0.0, lead + 1.0, dt)
    pos = np.asarray(plan.trajectory.eval(ts))[..., :3].reshape(-1, 3)
    return float(ts[int(np.argmin(np.linalg.norm(pos - setpoint, axis=1)))])


def _pause(seconds: float) -> None:
    """Sleep in short slices, so Ctrl-C is seen at once."""
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        time.sleep(min(_WATCH_PERIOD, left))


class _Refused(Exception):
    """One drone's reason to refuse the flight, inside `Flight._each`."""


def send_start(commanders: Sequence[Commander], t0: float, mode: Literal["sequential", "barrier"],
               trajectory_id: int, group: int) -> list[float]:
    """Send start-trajectory (time scale 1, addressed to `group`) on every link at PC monotonic time `t0`:
    back to back from this thread ("sequential") or from one thread per link released together ("barrier").
    Returns each link's send time. Python's GIL switch interval is cut to 50 µs meanwhile: every send releases
    the GIL, and a cflib thread that takes it would otherwise keep it for up to 5 ms."""
    interval = sys.getswitchinterval()
    sys.setswitchinterval(_START_SWITCH_INTERVAL)
    try:
        return _send_start(commanders, t0, mode, trajectory_id, group)
    finally:
        sys.setswitchinterval(interval)


def _send_start(commanders: Sequence[Commander], t0: float, mode: Literal["sequential", "barrier"],
                trajectory_id: int, group: int) -> list[float]:
    def go(hl: Commander) -> float:
        hl.start_trajectory(trajectory_id, time_scale=1.0, group_mask=group)
        return time.monotonic()

    if mode == "sequential":
        sleep_until(t0)
        return [go(hl) for hl in commanders]
    times = [0.0] * len(commanders)
    barrier = threading.Barrier(len(commanders))

    def run(i: int) -> None:
        barrier.wait(_BARRIER_TIMEOUT)
        sleep_until(t0)
        times[i] = go(commanders[i])

    threads = [threading.Thread(target=run, args=(i,), name=f"mapfly-start-{i}", daemon=True)
               for i in range(len(commanders))]
    for th in threads:
        th.start()
    deadline = max(t0, time.monotonic()) + _BARRIER_TIMEOUT
    for th in threads:
        th.join(max(0.0, deadline - time.monotonic()))
    return times


def _shifted(log: StateLog, t0: float) -> StateSink:
    """A state sink writing each sample to `log` at its time since `t0` (the planned synchronised start)."""
    return lambda t, state: log.write(t - t0, state)
