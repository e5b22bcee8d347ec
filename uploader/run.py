"""`fly()`: the whole sequence on a bundle folder, with its run folder (run.json, bundle copy, logs).

`read_bundle` is the compiler's, re-exported for the uploader's users."""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

from compiler.pads import GivenPads
from compiler.recheck import recheck
from core.errorbudget import Positioning
from core.errors import InputError
from formats.bundle import MANIFEST, Bundle, read_bundle
from uploader import preflight, subset
from uploader.crazyflies import FirmwareParam
from uploader.errors import FlightError, PreflightError
from uploader.flight import FAILED, INTERRUPTED, REFUSED, Flight, FlightOptions, Observer, RunResult, Stage
from uploader.link import CrazyflieLink
from uploader.mocap import MocapStream
from uploader.protocol import LinkFactory
from uploader.runlog import RunFolder
from uploader.watchdog import Watchdog

__all__ = ["fly", "read_bundle", "recheck_for_flight", "record", "sequence"]

logger = logging.getLogger(__name__)


def fly(bundle_dir: str | Path, uris: Mapping[str, str] | Sequence[str], options: FlightOptions | None = None, *,
        run_dir: str | Path | None = None, observer: Observer | None = None,
        link_factory: LinkFactory = CrazyflieLink, mocap: MocapStream | None = None,
        pads: GivenPads | None = None, params: Mapping[str, Sequence[FirmwareParam]] | None = None,
        only: Sequence[str] | None = None) -> RunResult:
    """Fly the bundle at `bundle_dir` with the Crazyflies at `uris` and record the run folder.

    Never raises for a refused or failed flight: the RunResult says what happened (stage preflight, flight or
    interrupted) and run.json records it. Any exception while airborne lands every drone; SIGINT, SIGTERM and
    SIGHUP raise KeyboardInterrupt meanwhile whatever handlers were set (a shell leaves SIGINT ignored in background
    jobs), so each lands every drone (`uploader.interrupts`: a second Ctrl-C within 2 s cuts the motors). A
    bundle that is not what was compiled (digests) or fails the compiler's checks on the bytes to upload raises
    InputError before anything connects. `pads` name pads beyond the scene's
    (crazyflies.yaml's initial_position, as `compiler.pads.GivenPads`; the rest planned), `params` the firmware
    parameters set and read back per drone at the preflight; `only` flies those drones (uploader.subset: the
    others must stay clear on their pads, else PreflightError before anything connects). With `mocap` every
    drone's rigid body is streamed to it as external position from connect to disconnect, and checked
    (uploader.mocap). A bundle without a verified abort contingency is refused (InputError) unless
    `options.unsafe_aborts`. A bundle whose margin is below the error budget of the positioning system it flies with
    (`options.localisation`, default the bundle's) is refused at the preflight unless `options.below_budget`
    (run.json records the system, the budget and the override)."""
    options = options or FlightOptions()
    bundle = read_bundle(bundle_dir)
    recheck_for_flight(bundle, options.unsafe_aborts)
    below_budget = options.below_budget
    need = bundle.manifest.budget(Positioning(options.localisation) if options.localisation else None)
    short = preflight.budget_problem(bundle.manifest.margins.margin, need)
    judged = {"localisation": str(need.system), "margin_m": bundle.manifest.margins.margin,
              "budget_m": need.total, "budget_phase": need.worst, "below_budget": short is not None,
              "override": below_budget and short is not None}
    if only is not None:  # the others stay on their pads, checked clear of every flown drone's whole flight
        if not isinstance(uris, Mapping):
            uris = dict(zip([d.name for d in bundle.drones], uris, strict=True))
        chosen = subset.only(bundle, only, pads)
        bundle, pads = chosen.bundle, chosen.pads
        if options.start_mode == "broadcast":  # a grounded drone on the channel may still hold the group mask (an
            options = dataclasses.replace(options, start_mode="sequential")  # earlier flight): it would start too
    run = RunFolder.create(run_dir, bundle_dir)
    if short is not None and not below_budget:  # nothing connects
        refused = Flight(bundle, uris, options, run=run, link_factory=link_factory, pads=pads)
        for d in refused.drones:
            d.outcome, d.reason = REFUSED, short
        result = refused.result(Stage.PREFLIGHT, f"refused before take-off: {short}")
        record(run, bundle, result, budget=judged)
        return result
    if short is not None:
        logger.warning("flying below the error budget (--below-budget): %s", short)
    watchdog = Watchdog(run.path / "watchdog.log") if link_factory is CrazyflieLink else None
    flight = Flight(bundle, uris, options, observer=observer, run=run, link_factory=link_factory, mocap=mocap,
                    pads=pads, params=params, watchdog=watchdog)
    record(run, bundle, flight.result(Stage.RUNNING, "the run did not finish"), final=False, budget=judged)
    try:
        result = sequence(flight)
    except InputError as exc:  # a mistake in the lab's files found on the drones (a parameter they lack)
        record(run, bundle, flight.result(Stage.PREFLIGHT, f"refused before take-off: {exc}"), budget=judged)
        raise
    except KeyboardInterrupt:  # after the steps (their own Ctrl-C lands every drone), while the links closed
        result = flight.result(Stage.INTERRUPTED, "interrupted while disconnecting")
    record(run, bundle, result, budget=judged)
    return result


def recheck_for_flight(bundle: Bundle, unsafe_aborts: bool = False) -> None:
    """`compiler.recheck.recheck`, and refuse (InputError naming the manifest) a bundle whose abort contingency is
    missing or not verified safe, unless `unsafe_aborts` (then a warning)."""
    problem = recheck(bundle).contingency_problem
    if problem is None:
        return
    if not unsafe_aborts:
        raise InputError(f"{problem}; `mapfly go --unsafe-aborts` flies it anyway", str(bundle.path / MANIFEST))
    logger.warning("flying without a verified abort contingency: %s", problem)


def sequence(flight: Flight) -> RunResult:
    """The steps, each failure turned into a RunResult; drones always landed and links always closed."""
    with flight, flight.interrupts.flying():
        try:
            flight.connect()
            flight.preflight()
            flight.upload()
            if flight.options.dry_run:
                return flight.result(Stage.DONE, None)
            flight.takeoff()
            flight.move_to_start()
            flight.start()
            flight.wait()
            flight.land()
        except PreflightError as exc:
            return flight.result(Stage.PREFLIGHT, f"refused before take-off: {exc}")
        except InputError:
            if flight.phase.airborne:  # never the case (the files are checked before take-off); still land
                flight.abort({}, FAILED, cause="landed: a mistake in the input")
            raise
        except FlightError as exc:
            return flight.result(Stage.FLIGHT, _ending(f"flight failed: {exc}", flight))
        except KeyboardInterrupt:
            flight.abort({}, outcome=INTERRUPTED)
            return flight.result(Stage.INTERRUPTED, f"interrupted: {flight.down_text()}")
        except Exception as exc:  # a bug or an unforeseen error: nobody stays in the air because of it
            logger.exception("unexpected error during the flight")
            what = f"{type(exc).__name__}: {exc}"
            if not flight.phase.airborne and flight.t0 is None:
                return flight.result(Stage.PREFLIGHT, f"refused before take-off: unexpected error: {what}")
            flight.abort({}, FAILED, cause=f"landed: unexpected error: {what}")
            return flight.result(Stage.FLIGHT, f"flight failed: unexpected error: {what}; {flight.down_text()}")
        return flight.result(Stage.DONE, None)


def record(run: RunFolder, bundle: Bundle, result: RunResult, final: bool = True,
           budget: dict[str, object] | None = None) -> None:
    """Write run.json (ARCHITECTURE.md) for the result as it stands (`final` False: while the run goes on); `budget`
    is how the margin was judged against the error budget (system, metres, whether --below-budget overrode it)."""
    run.write_run({
        "bundle_sha256": bundle.sha256,
        "mode": str(bundle.mode),
        "drones": [{"name": d.name, "uri": d.uri, "outcome": d.outcome, "log": d.log, "reason": d.reason,
                    "pad": d.pad and list(d.pad), "landing": d.landing and list(d.landing), "ending": d.ending}
                   for d in result.drones],
        "not_confirmed_down": result.not_down,
        "started_at": result.started_at,
        "start_skew_ms": result.start_skew_ms,
        "skew_source": result.skew_source,
        "outcome": "ok" if result.ok else "failed",
        "stage": result.stage,
        "reason": result.reason,
        "aborted_at": result.aborted_at,
        "timeline": dict(result.timeline),
        "log_time": "drone log timestamp mapped to the PC monotonic clock; t = 0 at the planned synchronised start",
        **({} if budget is None else {"budget": budget}),
    }, final)


def _ending(reason: str, flight: Flight) -> str:
    """`reason`, followed by which drones are not confirmed down when some are not."""
    text = flight.down_text()
    return reason if text == "every drone was landed" else f"{reason}; {text}"
