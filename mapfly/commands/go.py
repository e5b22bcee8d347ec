"""`mapfly go`: upload a bundle's trajectories to Crazyflies (or the simulator), start them in sync, log, land."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from core.errors import InputError
from mapfly import exitcodes
from mapfly.commands import _fleet, _mocap
from mapfly.commands._defaults import POSITIONING, SIM_LOCALISATIONS

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress, TaskID

    from uploader import RunResult

EPILOG = exitcodes.epilog(
    exitcodes.OK, exitcodes.BAD_INPUT, exitcodes.PREFLIGHT_FAILED, exitcodes.FLIGHT_FAILED, exitcodes.NOT_DOWN,
    exitcodes.UNSAFE, exitcodes.INTERRUPTED,
    c0="every drone flew its whole trajectory and landed, and the verdict is SAFE (dry run: every check and upload "
       "passed)",
    c2="bad input, or a bundle changed since it was compiled or failing the compiler's checks (file named)",
    c6="refused before take-off (drone unreachable or flown by another `go`, check failed, upload mismatch, a "
       "margin below the positioning system's error budget without --below-budget): none flew",
    c7="a drone failed or dropped out in flight: the others were landed (or held, then landed)",
    c8="a drone that took off is NOT confirmed down (last height and time named): it may still be flying",
    c9="flown and landed, but UNSAFE: the verdict `mapfly eval` gives the run folder (on the simulator's truth "
       "with --sim), the crossing named",
    c130="interrupted (Ctrl-C, SIGTERM or SIGHUP): every drone was landed (the last line names any stopped in "
         "the air by a second Ctrl-C)")
_EXIT = {"preflight": exitcodes.PREFLIGHT_FAILED, "flight": exitcodes.FLIGHT_FAILED,
         "interrupted": exitcodes.INTERRUPTED}


#: Longest hold (s) that --hover-time accepts: a Crazyflie's battery lasts about seven minutes.
MAX_HOVER = 300.0


def _check_run_dir(run_dir: str | None) -> None:
    """The --run-dir rules of uploader.runlog.RunFolder, checked before any link opens or progress is drawn."""
    from core.files import check_output_file

    if run_dir is None:
        return
    root = Path(run_dir)
    if root.exists() and not root.is_dir():
        raise InputError("exists and is not a folder; choose another --run-dir", run_dir)
    if root.is_dir() and any(root.iterdir()):
        raise InputError("run folder exists and is not empty; choose another --run-dir", run_dir)
    check_output_file(root / "run.json")


def _flown_with(args: argparse.Namespace, fleet: _fleet.Fleet | None) -> str | None:
    """The positioning system the flight flies with: --sim-localisation, else crazyflies.yaml's where it says, else
    None (the bundle's: its scene's localisation:)."""
    if args.sim_localisation not in (None, "external"):
        return str(args.sim_localisation)
    return fleet.localisation if fleet is not None else None


def _log_rate(text: str) -> float:
    try:
        rate = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of Hz, got {text!r}") from None
    if not 1.0 <= rate <= 100.0:
        raise argparse.ArgumentTypeError(f"expected 1..100 Hz, got {text}")
    return rate


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "go",
        help="upload a bundle to Crazyflies (or the simulator) and fly it, started in sync",
        description="Check the bundle is what was compiled (digests) and re-run the compiler's checks on the bytes to\n"
        "upload (as `mapfly verify`); connect every drone in parallel; preflight (position estimate\n"
        "converged, battery, each drone within 0.25 m of its start unless --goto-start, trajectory fits the\n"
        "memory); upload, read back and compare; define; plan the take-off's abort contingency from where\n"
        "the drones sit and verify it (an abort during the take-off or the move to start brakes on the\n"
        "drone's own path and lands it back on its pad; one not safe is refused, naming the instant and the\n"
        "pair); take off; move to start; start all drones at one planned moment (group mask) and confirm\n"
        "each drone started (a lost start lands everybody); wait; land. Per drone a CSV log\n"
        "t,x,y,z,vx,vy,vz (t = s since the start) and run.json go to the run folder. A drone that drops out\n"
        "or fails makes the others land (or hover with --on-fault hover); any error, Ctrl-C, SIGTERM or\n"
        "SIGHUP (a closed terminal) in the air lands every drone; a second Ctrl-C within 2 s of the\n"
        "previous one while landing is an emergency stop: every motor is cut and the drones fall (`mapfly\n"
        "stop` does the same from another terminal). `go` never cuts a motor in the air by itself: a drone\n"
        "that does not land is sent land again, then reported not confirmed down (exit 8). If `go` itself\n"
        "dies (killed, crashed), a watchdog process it started lands its drones within seconds (`mapfly\n"
        "land` remains for the rest). A drone another `go` is flying is refused (a lock per URI). A log\n"
        "that cannot be written (full disk) is one warning; the flight goes on. Drones map to the bundle's\n"
        "drones in bundle order (--uris), by name (--crazyflies: robot NAME or cfNAME), or --sim starts\n"
        "simulated drones on the floor below the bundle's start positions; with none of these, each drone\n"
        "flies on the URI its scene gave it (carried in the bundle). A bundle whose margin is below the error\n"
        "budget of the positioning system it flies with (the scene's localisation:, crazyflies.yaml's where it\n"
        "says: every robot's loco.mode, a lighthouse: section, or motion_capture enabled in every robot's type;\n"
        "or --sim-localisation) is refused unless --below-budget; take-off and landing are checked with the\n"
        "planned pads, the estimates and that system's error together. `go` ends with the flight's duration,\n"
        "closest pair, clearance and the verdict, judged as `mapfly eval` judges it (the truth with --sim).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("bundle", metavar="BUNDLE", help="bundle folder written by `mapfly compile`")
    _fleet.add_arguments(parser)
    parser.add_argument("--only", nargs="+", metavar="NAME",
                        help="fly only these drones of the bundle; the others stay on their pads, and every flown "
                        "drone's take-off, trajectory and landing must keep clear of them (else refused, exit 6)")
    parser.add_argument("--on-fault", choices=("land", "hover"), default="land",
                        help="what the other drones do when one fails (default %(default)s; hover holds "
                        "--hover-time s, then lands)")
    parser.add_argument("--hover-time", type=float, default=10.0, metavar="S",
                        help="seconds to hold with --on-fault hover before landing (default %(default)s)")
    parser.add_argument("--reach-time", type=float, default=10.0, metavar="S",
                        help="seconds the landing goes on sending land to a drone it no longer hears from (its "
                        "trajectory runs on board without the link) before reporting it not confirmed down "
                        "(default %(default)s)")
    parser.add_argument("--log-rate", type=_log_rate, default=50.0, metavar="HZ",
                        help="state log rate, 1..100 Hz (default %(default)s)")
    parser.add_argument("--goto-start", action="store_true",
                        help="fly each drone to its start instead of refusing one that is not there "
                        "(the moves are not collision-checked)")
    parser.add_argument("--dry-run", action="store_true", help="everything but take off: connect, check, upload")
    parser.add_argument("--unsafe-aborts", action="store_true",
                        help="fly a bundle without a verified abort contingency: without one (an older mapfly's) "
                        "an abort lands each drone where it is; one compiled with --unsafe-aborts, or a take-off whose "
                        "abort contingency is not safe, is flown as it is")
    parser.add_argument("--run-dir", metavar="DIR", help="run folder (default runs/<UTC timestamp>/)")
    parser.add_argument("--sim-noise", type=float, default=None, metavar="M",
                        help="with --sim: the positioning system's measurement σ in m (default: the simulator's "
                        "calibrated preset)")
    parser.add_argument("--sim-localisation", choices=SIM_LOCALISATIONS, default=None,
                        help="with --sim: the positioning system the simulated drones fuse (default: the one the "
                        f"bundle was compiled for, its scene's localisation:, {POSITIONING} when it names none); "
                        "the margin must cover its error budget")
    parser.add_argument("--below-budget", action="store_true",
                        help="fly a bundle whose margin is below the error budget of the positioning system it "
                        "flies with (`mapfly verify` itemises the budget); run.json records the override")
    _mocap.add_arguments(parser)
    parser.add_argument("--json", action="store_true",
                        help='print {"ok", "run_dir", "start_skew_ms", "skew_source", "reason", '
                        '"drones": [{name, uri, outcome, reason, ending}], "not_confirmed_down": [names]} on stdout')
    parser.set_defaults(run=run)


class _Board:
    """The CLI's observer: a status line and an upload bar per drone (rich, on stderr)."""

    def __init__(self, progress: Progress, names: list[str], sizes: list[int]) -> None:
        self._progress = progress
        self._tasks: dict[str, TaskID] = {
            name: progress.add_task(name, total=size, status="waiting", name=name)
            for name, size in zip(names, sizes, strict=True)
        }

    def status(self, name: str, text: str) -> None:
        if text.startswith("refused: "):  # the last line names every refused drone with its reason, once
            text = "refused (why: the last line)"
        with contextlib.suppress(OSError):  # a closed terminal (SIGHUP) must not break the landing
            self._progress.update(self._tasks[name], status=text)

    def upload(self, name: str, done: int, total: int) -> None:
        with contextlib.suppress(OSError):
            self._progress.update(self._tasks[name], completed=done, total=total)


def _rows(result: RunResult) -> list[tuple[list[str], str, str, str]]:
    """The report's rows: drones with the same outcome, reason (after their own URI) and ending share one, so that
    ten drones refused for one reason are one row naming the ten."""
    groups: dict[tuple[str, str, str], list[str]] = {}
    for d in result.drones:
        reason = (d.reason or "").removeprefix(f"{d.uri}: ")
        groups.setdefault((str(d.outcome), reason, d.ending or ""), []).append(d.name)
    return [(names, *key) for key, names in groups.items()]


def _report(result: RunResult, console: Console) -> None:
    """The run folder, the drones' outcomes (a table, unless every drone has the same one and the last line says
    it), the start skew and the last line."""
    from rich.markup import escape
    from rich.table import Table

    rows = _rows(result)
    console.print(f"run folder {escape(str(result.run_dir))}")
    if len(rows) > 1 or result.ok or (rows and rows[0][3]):
        table = Table(show_edge=False)
        for col in ("drones", "outcome", "reason", "ending"):
            table.add_column(col, overflow="fold")
        for names, outcome, reason, ending in rows:
            style = "green" if outcome in ("ok", "dry-run") else "red"
            table.add_row(escape(", ".join(names)), f"[{style}]{outcome}[/{style}]", escape(reason), escape(ending))
        console.print(table)
    if result.start_skew_ms is not None:
        how = {"drone": "the drones' own start instants",
               "setpoint": "the instants the drones' set-points left their starts"}.get(
                   result.skew_source or "", "send times (the drones' start instants unknown)")
        console.print(f"start skew {result.start_skew_ms:.3f} ms, from {how}")
    console.print("[green]ok[/green]" if result.ok else f"[red]{escape(result.reason or 'failed')}[/red]")


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, DownloadColumn, Progress, TextColumn
    from rich.table import Column

    from compiler.pads import bundle_pads
    from uploader import FlightOptions, fly, read_bundle
    from uploader.run import recheck_for_flight

    bundle = read_bundle(args.bundle)
    # before any drone connects or simulator starts (fly() checks again, for library callers)
    recheck_for_flight(bundle, args.unsafe_aborts)
    names = [d.name for d in bundle.drones]
    if not 0 <= args.reach_time <= 600:
        raise InputError(f"--reach-time: expected 0..600 s, got {args.reach_time}")
    if not 0 <= args.hover_time <= MAX_HOVER:
        raise InputError(f"--hover-time: expected 0..{MAX_HOVER:g} s (a battery lasts minutes), got {args.hover_time}")
    _check_run_dir(args.run_dir)
    if args.sim_localisation is not None and not args.sim:
        raise InputError("--sim-localisation: goes together with --sim")
    if args.sim_noise is not None and (not args.sim or not args.sim_noise >= 0):
        raise InputError("--sim-noise: expected metres >= 0, together with --sim")
    mocap_spec = _mocap.check(args)
    fleet = None if args.sim else _fleet.from_args(args, bundle, names)  # files checked before any radio traffic
    only = args.only
    if only is not None:
        from uploader.subset import only as check_only

        check_only(bundle, only, _fleet.given_pads(fleet, names))  # refused before anything connects
    options = FlightOptions(on_fault=args.on_fault, log_rate=args.log_rate, goto_start=args.goto_start,
                            dry_run=args.dry_run, hover_time=args.hover_time, reach_time=args.reach_time,
                            unsafe_aborts=args.unsafe_aborts, below_budget=args.below_budget,
                            localisation=_flown_with(args, fleet),
                            limits=_fleet.limits(fleet) if fleet is not None else _fleet.limits(_fleet.Fleet({})))
    err = Console(stderr=True)
    with contextlib.ExitStack() as stack:
        if args.sim:
            from uploader.simlink import simulate

            localisation = args.sim_localisation or ("external" if mocap_spec is not None else None)  # or the bundle's
            drones = stack.enter_context(simulate(bundle, noise=args.sim_noise, localisation=localisation,
                                                  process=mocap_spec is None))  # simulated mocap reads it here
            fleet = _fleet.Fleet(dict(zip(names, drones.uris, strict=True)))
            options = dataclasses.replace(options, broadcasts=drones.broadcasts)  # one broadcast starts them all
        assert fleet is not None
        flown = [n for n in names if only is None or n in only]
        mocap = None
        if mocap_spec is not None:
            pads = fleet.pads if fleet.pads is not None else bundle_pads(bundle).pads
            mocap = _mocap.open_stream(mocap_spec, args, names, fleet.bodies, pads,
                                       drones.swarm if args.sim else None, fleet.untracked)
        progress = stack.enter_context(Progress(
            TextColumn("drone {task.fields[name]:>4}", table_column=Column(no_wrap=True)), BarColumn(bar_width=20),
            DownloadColumn(), TextColumn("{task.fields[status]}", table_column=Column(overflow="fold", ratio=1)),
            console=err, transient=False))  # a long status folds onto the next line, never cut to "dro… refused"
        board = _Board(progress, flown, [len(d.data) for d in bundle.drones if d.name in flown])
        result = fly(args.bundle, fleet.uris, options, run_dir=args.run_dir, observer=board, mocap=mocap,
                     pads=_fleet.given_pads(fleet, names), params=fleet.params, only=only,
                     **({"link_factory": drones.link_factory} if args.sim else {}))
        lag = drones.swarm.lag() if args.sim else None
        if lag is not None and result.run_dir is not None:
            from mapfly.truth import record_simulation

            try:
                lag = record_simulation(result.run_dir, names, drones.swarm, result.started_at)
            except OSError as exc:  # a full disk: the flight's own record is written already
                logging.getLogger("uploader").warning("truth logs not written: %s", exc.strerror or exc)
    if lag is not None and lag.matters:
        err.print(f"warning: {lag.describe()}", style="yellow", soft_wrap=True, highlight=False)
    from mapfly.judged import judge, summary

    verdicted, judged = judge(result)  # as `mapfly eval` judges the run folder: on the truth when simulated
    if args.json:
        json.dump({**verdicted.to_json(), **({} if lag is None else {"sim_lag": lag.to_json()}),
                   "verdict": None if judged is None else judged.verdict.to_json()}, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        _report(verdicted, Console(soft_wrap=True))
        if judged is not None:
            for line in summary(verdicted, judged):
                Console(soft_wrap=True, highlight=False).print(line)
    if result.not_down:
        return exitcodes.NOT_DOWN
    if not result.ok:
        return _EXIT.get(result.stage, exitcodes.FLIGHT_FAILED)
    return exitcodes.UNSAFE if judged is not None and not judged.verdict.safe else exitcodes.OK
