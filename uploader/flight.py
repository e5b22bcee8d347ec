"""Fly a bundle: connect, preflight, upload and verify, take off, move to start, start in sync, wait, land.

`Flight` is the sequence as steps for scripts, a thin orchestrator over small parts: the drones and their
parallel calls (`uploader.swarm`), the preflight (`uploader.prechecks`) and upload (`uploader.upload`), the
synchronised start (`uploader.start`), a pure monitor from what is seen to reasons (`uploader.monitor`), the fault
policy (`uploader.faults`), the landing (`uploader.landing`) and the stages flown (`uploader.stages`). `fly()`
(uploader.run) runs all of them with a run folder and returns a `RunResult`. The flight moves through explicit
phases (`Phase`: connected → checked → uploaded → airborne → flying → down) and each step checks it is in the
phase it needs. Every wait is bounded. A drone that drops out, fails in flight or whose start is not confirmed
makes the others land (or hold with on_fault="hover"); leaving a `Flight` by any exception while airborne lands
every drone before the links close; Ctrl-C lands every drone (a second Ctrl-C during the landing stops the
motors). The flight talks to drones through `uploader.protocol` (`DroneLink`, made by a `LinkFactory`: cflib's
`CrazyflieLink` by default).

Clock: every time here is PC `time.monotonic()`. The synchronised start is planned at take-off for a fixed
moment T0 (after the take-off and the move to start); logs give t = sample time − T0, where the sample time is
the drone's log timestamp mapped to the PC clock (`DroneClock`). The drones' data may reach the PC late (a loaded
simulator) while a command acts when it arrives: the take-off and the move are each checked on the data up to
their motion's end, not the settle's, so the next command still goes out at its planned instant.
"""

from __future__ import annotations

import enum
import logging
import signal
import time
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from compiler.pads import GivenPads, Pads, bundle_margin, bundle_pads
from compiler.verticals import Uncertainty
from core.errorbudget import Positioning
from core.errors import InputError, UsageError
from formats.bundle import Manifest
from uploader import ascent, contingency, faults, geofence, monitor, prechecks
from uploader.bundlelike import BundleLike, DroneLike, TrajectoryLike
from uploader.crazyflies import FirmwareParam
from uploader.endings import Down, summary
from uploader.errors import FlightError, PreflightError
from uploader.interrupts import EmergencyStop, Interrupts
from uploader.landing import Landing
from uploader.link import CrazyflieLink
from uploader.locks import UriLocks
from uploader.mocap import MocapStream
from uploader.observer import Observer, Quiet
from uploader.options import FlightOptions
from uploader.protocol import DroneLink, LinkFactory, StateSink
from uploader.results import (
    DRY_RUN,
    FAILED,
    INTERRUPTED,
    LANDED,
    NOT_DOWN,
    OK,
    PENDING,
    REFUSED,
    STOPPED,
    DroneResult,
    Outcome,
    RunResult,
    SkewSource,
    Stage,
    joined,
    xyz,
)
from uploader.runlog import RunFolder, StateLog
from uploader.stages import (
    BACK_ABOVE_PADS,
    DOWN,
    LANDING,
    MOVE_TO_START,
    TAKE_OFF,
    TO_LANDING_SPOTS,
    TRAJECTORY,
    Progress,
)
from uploader.start import LEAVE_M, broadcast_start, confirm_deadline, send_start, skew, start_problems
from uploader.swarm import WATCH_PERIOD, Drone, Swarm
from uploader.timeline import FlightPlan, Step, ascent_times, plan_flight, send
from uploader.upload import upload as upload_drone
from uploader.watchdog import Watchdog, WatchPlan

__all__ = ["BACK_ABOVE_PADS", "DOWN", "DRY_RUN", "FAILED", "INTERRUPTED", "LANDED", "LANDING", "LEAVE_M",
           "MOVE_TO_START", "NOT_DOWN", "OK", "PENDING", "REFUSED", "STOPPED", "TAKE_OFF", "TO_LANDING_SPOTS",
           "TRAJECTORY", "BundleLike", "DroneLike", "DroneResult", "Flight", "FlightOptions", "Observer", "Outcome",
           "Phase", "Quiet", "RunResult", "SkewSource", "Stage", "TrajectoryLike", "send_start"]

logger = logging.getLogger(__name__)

#: m a drone may sit beside the pad its take-off's contingency was verified for (farther: verified again from
#: where it sits); the flight keeps the verified plan's timing, the estimate's few cm off it are within the geofence's
PAD_TOL = 0.05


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
        self.options = ascent.with_bundle_limits(options or FlightOptions(), bundle)  # moves within its limits
        self.observer: Observer = observer or Quiet()
        self.run = run
        self._factory = link_factory
        names = [d.name for d in bundle.drones]
        mapping = dict(uris) if isinstance(uris, Mapping) else dict(zip(names, uris, strict=True))
        missing = [n for n in names if n not in mapping]
        if missing:
            raise InputError(f"uris: no URI for drone(s) {', '.join(missing)}")
        self.swarm = Swarm([Drone(d, mapping[d.name]) for d in bundle.drones], self.observer,
                           self.options.limits.silence)
        self.drones = self.swarm.drones
        self.progress = Progress()  # the stages begun, T0 and the motion planned for the stage flown now
        self.started_at: float | None = None  # T0, unix s
        self.aborted_at: float | None = None  # s since t0 when the flight was cut short
        self.start_skew_ms: float | None = None
        self.skew_source: SkewSource | None = None
        self.phase = Phase.IDLE
        self.plan: FlightPlan | None = None  # the flight's timed commands (uploader.timeline), planned at take-off
        self._motors_on: float | None = None  # PC monotonic s the take-off went out: the plan's time 0
        self.contingency = contingency.of_bundle(bundle)  # the bundle's verified abort contingency, if any
        #: the take-off's verified abort contingency (its instants s since motors on), planned before take-off
        self.ascent: ascent.AscentPlan | None = None
        self.verticals_checked = False  # take-off, move to start and landing checked at the preflight
        self.margin = bundle_margin(bundle)  # m kept beyond every envelope in take-off and landing, as compiled
        self.uncertainty = _uncertainty(bundle, self.options, self.margin)  # what take-off and landing allow for
        self.pads: Pads = bundle_pads(bundle, pads)  # where each drone sits before take-off and lands
        self.sat_on: np.ndarray | None = None  # (n, 3) where the drones sat at the preflight
        self.interrupts = Interrupts()  # which signal cut the flight; a second Ctrl-C while landing stops the motors
        self.locks = UriLocks({})  # one per drone URI from connect to disconnect: no other flight flies them
        self._took_off = False  # motors went on: closing a link may cut them only once its drone is known down
        arena = getattr(getattr(bundle, "scene", None), "arena", None)  # watched from motors on to motors off
        self.fence = geofence.Fence(None if arena is None else np.asarray(arena.lo, float),
                                    None if arena is None else np.asarray(arena.hi, float),
                                    self.options.limits.tracking_error)
        self.landing = Landing(self.swarm, self.options, self.progress, self.fence, watchdog)

    @property
    def t0(self) -> float | None:
        """The planned synchronised start, PC monotonic s (None before take-off)."""
        return self.progress.t0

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
                self.swarm.refuse(why, PreflightError)
        # the take-off's contingency from the planned pads, before any link opens (planning it takes a while);
        # the preflight plans it again if the drones sit elsewhere, and refuses one not safe
        self.ascent = ascent.plan(self.bundle, self.pads.pads, *self._ascent_times(self.pads.pads), opts.settle)
        self.locks, taken = UriLocks.acquire([d.uri for d in self.drones])
        if taken:
            self.locks.release()
            self.swarm.refuse({d.name: f"{d.uri}: {taken[d.uri]}" for d in self.drones if d.uri in taken},
                              PreflightError)
        if self.watchdog is not None:
            self.watchdog.start(tuple(self.locks.fds.values()))

        def one(d: Drone) -> None:
            self.observer.status(d.name, f"connecting {d.uri}")
            link = self._factory(d.uri, opts.connect_timeout)
            link.connect()
            link.timeout = opts.timeout
            d.link = link
            if self.mocap is not None:
                self.mocap.attach(d.name, link)
            link.start_logging(opts.log_period_ms)
            self.observer.status(d.name, "connected")

        self.swarm.each(one, "connecting", PreflightError)
        self.phase = Phase.CONNECTED

    def preflight(self) -> None:
        """Check every drone: estimate converged, battery, at its start (unless goto_start), trajectory fits; then
        the take-off, move to start, moves to the landing spots and landing pairwise (`uploader.prechecks`)."""
        self._require((Phase.CONNECTED,), "the preflight runs once, after connecting")
        prechecks.check_params(self.swarm, self.params)
        pads = {d.name: pad for d, pad in zip(self.drones, self.pads.pads, strict=True)}
        self.swarm.each(lambda d: prechecks.check_drone(d, self.swarm.link(d), pads[d.name], self.options,
                                                        self.mocap, self.params.get(d.name, ()), self.observer),
                        "preflight", PreflightError)
        if self.pads.problem is not None:
            i, why = self.pads.problem
            self.drones[i].outcome, self.drones[i].reason = REFUSED, why
            raise PreflightError({self.drones[i].name: why})
        sat = np.array([d.sits_at if d.sits_at is not None else self.swarm.link(d).state[1][:3] for d in self.drones])
        self.sat_on = sat
        prechecks.check_verticals(self.swarm, self.pads.pads, sat, self.pads.landings, self.uncertainty)
        if self.ascent is not None and np.abs(sat - self.ascent.pads)[:, :2].max() > PAD_TOL:  # elsewhere: again
            self.ascent = ascent.plan(self.bundle, sat, *self._ascent_times(sat), self.options.settle)
        self._refuse_unsafe_ascent()
        self.verticals_checked = True
        self.phase = Phase.CHECKED

    def upload(self) -> None:
        """Upload each trajectory, read it back and compare, define it and put the drone in the start group."""
        self._require((Phase.CHECKED,), "nothing is uploaded before the preflight has passed")
        self.swarm.each(lambda d: upload_drone(d, self.swarm.link(d), self.options, self.observer), "uploading",
                        PreflightError)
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
        states = np.array([self._link(d).state[1][:3] for d in self.drones])
        times = self._ascent_times(self.ascent.pads if self.ascent is not None else states)  # as verified
        plan = plan_flight(states, self._starts(), self._goals(), self.pads.landings, float(self.bundle.duration),
                           opts, times)
        take_off, move = plan.step(TAKE_OFF), plan.step(MOVE_TO_START)
        assert take_off is not None and move is not None  # every plan takes off and moves to its start
        t_move = move.until - move.at - opts.settle
        if self.watchdog is not None:
            sat = self.sat_on if self.sat_on is not None else states
            spots = tuple((float(p[0]), float(p[1]), float(p[2])) for p in sat)
            self.watchdog.arm(WatchPlan(tuple(d.uri for d in self.drones), spots,
                                        tuple(float(d.plan.start[2]) for d in self.drones), t_move,
                                        opts.land_time(max(float(d.plan.start[2]) for d in self.drones)),
                                        contingency=contingency.watch_table(self.contingency)),
                              tuple(self.locks.fds.values()))
        self.phase = Phase.AIRBORNE
        self._took_off = True
        self._send(take_off)
        now = time.monotonic()  # the timeline runs from when the take-off went out
        self.progress.mark(TAKE_OFF, now)
        self.plan, self._motors_on = plan, now
        self.progress.t0 = now + plan.t0
        self.started_at = time.time() + plan.t0
        self._open_logs()
        for d in self.drones:
            self.observer.status(d.name, f"taking off to {d.plan.start[2]:.2f} m")
        self.progress.enter(geofence.PhasePlan(TAKE_OFF, states, self._tops(states)))
        # on time at the settle's end when the drones' data lag less than the settle
        self._watch(now + take_off.until, heard=now + take_off.until - opts.settle)
        self._check_reached([np.array([s[0], s[1], d.plan.start[2]]) for d, s in zip(self.drones, states, strict=True)],
                            "did not reach its take-off height")

    def _ascent_times(self, sat: np.ndarray) -> tuple[float, float]:
        """The take-off's and the move to start's durations (s) for drones sitting at `sat` (n, 3)."""
        return ascent_times(sat, self._starts(), self.options)

    def _refuse_unsafe_ascent(self) -> None:
        """Refuse (PreflightError naming the instant and the pair) a take-off whose abort contingency, verified
        from where the drones sit and the durations flown, is not safe, unless unsafe_aborts."""
        if self.ascent is None or self.ascent.check.ok:
            return
        check, names = self.ascent.check, [d.name for d in self.drones]
        why = check.describe(names)
        pairs = [u for u in check.unsafe if u.b is not None]
        if self.options.unsafe_aborts or not pairs:  # clearance or limits only: the compile checked them on its pads
            logger.warning("%s: taking off anyway (%s)", why, "unsafe_aborts" if pairs else "no pair named")
            return
        named = [names[pairs[0].a], names[int(pairs[0].b or 0)]]
        self.swarm.refuse({n: f"{why}; nothing took off (fly with --unsafe-aborts to take off anyway)"
                           for n in named}, PreflightError)

    def move_to_start(self) -> None:
        """Fly every drone to the first point of its trajectory and hold there until the synchronised start."""
        self._require((Phase.AIRBORNE,), "take off first")
        move = None if self.plan is None else self.plan.step(MOVE_TO_START)
        if move is None or self.t0 is None:
            raise UsageError("take off first")
        sat = np.array([self._link(d).state[1][:3] for d in self.drones])
        self.progress.enter(geofence.PhasePlan(MOVE_TO_START, self._tops(sat), self._starts()))
        self._send(move, "moving to start")
        t_move = move.until - move.at - self.options.settle
        self._watch(self.t0 - 0.05, heard=time.monotonic() + t_move)  # the move's end, as the drones' clocks run
        self._check_reached([np.asarray(d.plan.start[:3], float) for d in self.drones], "did not reach its start")

    def start(self) -> None:
        """At T0 send start-trajectory (with the group mask) as one broadcast per radio channel (start_mode
        "broadcast"; the links none reaches one by one) or to every link, then confirm each drone's start: by the
        start instant it reports (within start_deadline), else by its logged set-point leaving the start (within
        start_deadline of when its trajectory leaves it, checked on through `wait`). A drone whose start is not
        confirmed in time counts as lost: every drone lands (FlightError names it). The skew is the spread of the
        drones' own start instants."""
        self._require((Phase.AIRBORNE,), "start only after the take-off and the move to start")
        t0 = self.t0
        if t0 is None:
            raise UsageError("take off first")
        opts = self.options
        for d in self.drones:
            d.instant_before = self._link(d).start_instant
        self.phase = Phase.FLYING
        self.progress.enter(geofence.PhasePlan(TRAJECTORY), t0)  # tracking follows the trajectory; arena watched
        commanders = [self._link(d).hl for d in self.drones]
        if opts.start_mode == "broadcast":
            times = broadcast_start([d.uri for d in self.drones], commanders, t0, opts.trajectory_id, opts.group,
                                    broadcasts=opts.broadcasts, repeats=opts.broadcast_repeats,
                                    spacing=opts.broadcast_spacing)
        else:
            times = send_start(commanders, t0, opts.start_mode, opts.trajectory_id, opts.group)
        if self.watchdog is not None:
            self.watchdog.flying(t0)
        for d, t in zip(self.drones, times, strict=True):
            d.sent_start = t
            d.confirm_by = confirm_deadline(d, self._link(d), t, t0, opts.start_deadline)
            self.observer.status(d.name, "flying")
        reporting = [d.confirm_by for d in self.drones if d.confirm_by is not None and self._link(d).reports_start]
        self._watch(max(reporting, default=time.monotonic()) + WATCH_PERIOD, tracking=True,
                    done=lambda: all(d.started is not None for d in self.drones if self._link(d).reports_start))
        self._update_skew()

    def _update_skew(self) -> None:
        """Start skew from the drones' own start instants once all are known; until then from the send times."""
        measured = skew(self.drones, self.skew_source)
        if measured is not None:
            self.start_skew_ms, self.skew_source = measured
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
        if self.phase is Phase.FLYING:
            rest = self.landing.to_landing_spots(None if self.plan is None else self.plan.step(TO_LANDING_SPOTS))
            if rest is not None:
                self._watch(rest)
        self.move_above_pads()
        try:
            self.landing.bring_down([d for d in self.drones if d.outcome is None])
        finally:
            self._down()
        problems = faults.landed(self.drones)
        faults.settle(self.drones, self.observer)
        if problems:
            raise FlightError(problems)

    def move_above_pads(self) -> None:
        """Before the trajectories (airborne, not flying), fly every drone back above where it sat, at its height,
        all together (`Landing.above_pads`); otherwise nothing."""
        if self.phase is Phase.AIRBORNE:
            self.landing.above_pads(self.sat_on)

    def disconnect(self) -> None:
        """Close the logs and the links, in parallel (cflib takes up to a second per link), waiting at most
        close_timeout s; idempotent. Closing stops the motors, except of a drone not confirmed down (which may
        still fly): call it only on the ground."""
        if self.mocap is not None:  # the motors are off (or never ran): external position is no longer needed
            self.mocap.stop()
        self.swarm.close(self._may_stop, self.options.close_timeout)
        self._release_watchdog()
        self.locks.release()

    # faults ---------------------------------------------------------------------------------------------------------
    def abort(self, reasons: Mapping[str, str], outcome: Outcome = FAILED, cause: str | None = None) -> None:
        """The one abort path (a failed check, a geofence breach, an exception, Ctrl-C, SIGTERM, SIGHUP): mark the
        drones named in `reasons`, land or hold the rest, then land all; the others' reason is `cause` (default:
        another drone failed). No motor is cut in the air, except by the operator: a second Ctrl-C within
        `uploader.interrupts.EMERGENCY_WINDOW` s while landing stops every motor at once (said when the first
        Ctrl-C starts the landing)."""
        faults.mark(self.drones, reasons, outcome, self.observer)
        if not self.phase.airborne:
            return
        if self.t0 is not None and self.aborted_at is None:
            self.aborted_at = time.monotonic() - self.t0
        hover = faults.hover_time(self.options, outcome)
        try:
            if hover and not contingency.covers(self.contingency, self.progress, self.phase is Phase.FLYING):
                faults.hold_others(self.swarm, reasons, hover)
                hover = 0.0
        except KeyboardInterrupt:
            logger.warning("interrupted while holding: landing")
        ctrl_c = outcome == INTERRUPTED and self.interrupts.signal in (None, signal.SIGINT)
        try:
            with self.interrupts.landing(ctrl_c):
                self._abort_moves(hover)
                self.landing.bring_down([d for d in self.drones if d.link is not None])
        except EmergencyStop:
            self.landing.emergency_stop()
        finally:
            self._down()
        faults.others(self.drones, outcome, cause)
        faults.settle(self.drones, self.observer)

    def _abort_moves(self, hover: float) -> None:
        """Bring an aborted flight's drones to above where they land, for the landing: during the trajectories the
        bundle's verified contingency of the instant (held `hover` s at its hold points), before them the take-off's
        (`contingency.fly_ascent`); moves to the landing spots under way end first."""
        flying, began = self.phase is Phase.FLYING, self.progress.began
        spots = None if self.plan is None else self.plan.step(TO_LANDING_SPOTS)
        if contingency.covers(self.contingency, self.progress, flying) and self.contingency is not None:
            contingency.fly(self.contingency, self.swarm, self._t0(), self.watchdog, hover)
        elif not flying and self.ascent is not None and TAKE_OFF in began:  # before the trajectories: verified too
            contingency.fly_ascent(self.ascent, self.swarm, self.progress)
        elif not flying:  # a bundle-like object without limits: the move to start walked backwards
            self.move_above_pads()
        elif TO_LANDING_SPOTS in began and LANDING not in began and spots is not None:  # let those moves end
            contingency.pause_until(self.landing.to_landing_spots_end(spots))
        elif self.contingency is None:
            logger.warning("the bundle has no abort contingency: landing every drone where it is")

    # results --------------------------------------------------------------------------------------------------------
    def result(self, stage: Stage, reason: str | None) -> RunResult:
        """The RunResult of the flight as it stands; drones without an outcome get `default`."""
        stage = Stage(stage)
        default = {Stage.DONE: DRY_RUN if self.options.dry_run else OK, Stage.PREFLIGHT: REFUSED,
                   Stage.RUNNING: PENDING, Stage.INTERRUPTED: INTERRUPTED}.get(stage, FAILED)
        # a drone that passed its own checks when another was refused says so, rather than nothing
        passed = ("passed its own checks; nobody took off because another drone was refused"
                  if stage == Stage.PREFLIGHT else None)
        sat = self.sat_on if self.sat_on is not None else self.pads.pads
        drones = tuple(DroneResult(d.name, d.uri, d.outcome or default,
                                   joined(d.reason or (passed if d.outcome is None else None),
                                          None if d.log is None else d.log.problem),
                                   d.log.path.name if d.log is not None else None, xyz(pad), xyz(spot),
                                   None if d.ending is None else str(d.ending))
                       for d, pad, spot in zip(self.drones, sat, self.pads.landings, strict=True))
        ok = stage == Stage.DONE and all(r.outcome in (OK, DRY_RUN) for r in drones)
        return RunResult(ok, stage, reason, drones, self.start_skew_ms, self.skew_source, self.started_at,
                         str(self.run.path) if self.run is not None else None, self.aborted_at,
                         self.progress.since_t0())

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

    def _link(self, d: Drone) -> DroneLink:
        return self.swarm.link(d)

    def _open_logs(self) -> None:
        if self.run is None or self.t0 is None:
            return
        t0 = self.t0
        for d in self.drones:
            log = self.run.open_log(d.name)
            d.log = log
            self._link(d).set_sink(_shifted(log, t0))

    def _watch(self, until: float, tracking: bool = False, done: Callable[[], bool] | None = None,
               heard: float | None = None) -> None:
        """Look at every drone until `until` (monotonic s) and until its own clock has reached `heard` (default
        `until`: a sample it stamped then has arrived, so data that reach the PC late are judged, not skipped) or
        `done()`; on a failure (including a start not confirmed in time, or a drone silent) abort the flight and
        raise FlightError. A stage whose check needs the drones' data only up to the end of a motion (`heard`
        before `until`, the settle between) sends its next command on time while their data lag by less than
        the settle: a command acts at the instant it arrives, so the drones then fly the plan's timeline."""
        heard = until if heard is None else heard
        while (now := time.monotonic()) < until or any(self._link(d).state[0] < heard for d in self.drones):
            overdue: dict[str, str] = {}
            if self.phase is Phase.FLYING:
                overdue, confirmed = start_problems(self.drones, self.options.start_deadline)
                if confirmed and self.watchdog is not None:  # its contingency runs on each drone's own clock
                    self.watchdog.started([d.started for d in self.drones])
            reasons = monitor.reasons([self._look(d, tracking) for d in self.drones], self.options.limits,
                                      self.fence, self.progress.plan, overdue)
            if reasons:
                self.abort(reasons)
                raise FlightError(reasons)
            if done is not None and done():
                return
            time.sleep(min(WATCH_PERIOD, until - now) if now < until else WATCH_PERIOD)

    def _look(self, d: Drone, tracking: bool) -> monitor.Look:
        """What is seen of the drone now, for the monitor: where it should be is its trajectory when `tracking`
        (at the sample's instant of its own clock), else where it is (only the arena and phase are judged)."""
        link = self._link(d)
        t_sample, state = link.state
        if tracking and self.t0 is not None:  # a start not confirmed yet began no earlier than it was sent
            began = d.started if d.started is not None else max(self.t0, d.sent_start or self.t0)
            planned = monitor.planned_at(d.plan, t_sample, began, float(self.bundle.duration))
        else:
            planned = state[:3]
        return monitor.Look(d.name, link.lost, t_sample, state, monitor.battery(link.health), link.silent_for,
                            planned, None if self.mocap is None else self.mocap.flight_problem(d.name))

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

    def _tops(self, pads: np.ndarray) -> np.ndarray:
        """(n, 3): above each of `pads` at its drone's start height (the top of its take-off column)."""
        return np.column_stack([pads[:, :2], self._starts()[:, 2]])

    def _starts(self) -> np.ndarray:
        return np.array([np.asarray(d.plan.start[:3], float) for d in self.drones])

    def _goals(self) -> np.ndarray:
        return np.array([np.asarray(d.plan.goal[:3], float) for d in self.drones])

    def _send(self, step: Step, status: str | None = None) -> None:
        """Send every drone its commands of the plan's `step`, now (the checks between steps keep the timing)."""
        for d, commands in zip(self.drones, step.commands, strict=True):
            for command in commands:
                send(self._link(d).hl, command)
            if status is not None and commands:
                self.observer.status(d.name, status)

    def _may_stop(self, d: Drone) -> bool:
        """Whether closing the drone's link may stop its motors: it never took off, or it is known down."""
        return not self._took_off or (d.ending is not None and d.ending.down is not Down.NOT_DOWN)

    def _down(self) -> None:
        """The flight is over: the drones landed, or were tried for as long as the landing allows."""
        if self.phase.airborne:
            self.progress.mark(DOWN)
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


def _shifted(log: StateLog, t0: float) -> StateSink:
    """A state sink writing each sample to `log` at its time since `t0` (the planned synchronised start)."""
    return lambda t, state: log.write(t - t0, state)


def _uncertainty(bundle: BundleLike, options: FlightOptions, margin: float) -> Uncertainty:
    """What the take-off and landing checks allow for: the error of the positioning system flown (the options', else
    the bundle's) phase by phase, at least the margin, also below its budget; the margin alone for a plan with no
    manifest (a hover's)."""
    manifest = getattr(bundle, "manifest", None)
    if not isinstance(manifest, Manifest):
        return Uncertainty.of_margin(margin)
    system = Positioning(options.localisation) if options.localisation else None
    return Uncertainty.of_budget(manifest.budget(system), margin)
