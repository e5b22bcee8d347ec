"""`mapfly compile`: a schedule → a bundle of smooth (or linear) Crazyflie trajectories, verified and memory-fitted."""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import sys
from typing import TYPE_CHECKING

from core.errors import InputError
from core.rounding import rounded
from mapfly import exitcodes
from mapfly.commands._defaults import COMPILE_TUBE as DEFAULT_TUBE
from mapfly.commands._defaults import MAX_MARGIN, POSITIONING
from mapfly.commands._problem import add_problem_args, load_problem_from_args

if TYPE_CHECKING:
    from compiler.pipeline import CompileResult
    from core.model import Limits


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "compile",
        help="compile a schedule into verified Crazyflie trajectories (a bundle folder)",
        description="Smooth every drone's scheduled path into degree-7 polynomial pieces (a QP in Bézier control\n"
        "points: obstacle-free corridors, separating planes against nearby drones, rest at both ends), give all\n"
        "drones one shared time warp (toppra) within |v| <= vmax and |a| <= amax, fit every trajectory into the\n"
        "drone's 4096-byte memory (poly4d, or the compressed format), and verify what is emitted. Without a scene\n"
        f"(a bare .mapR) every piece stays within a tube around its scheduled segment (default {DEFAULT_TUBE} m).\n"
        "--mode linear writes the schedule itself as constant-velocity pieces (the unsmoothed baseline).",
        epilog=exitcodes.epilog(exitcodes.OK, exitcodes.BAD_INPUT, exitcodes.INFEASIBLE, exitcodes.INTERRUPTED,
                                c0="compiled and verified: the bundle was written"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_problem_args(parser)
    parser.add_argument("schedule", metavar="SCHEDULE", help="boOX schedule file (e.g. from mapfly plan)")
    parser.add_argument("-o", "--output", metavar="BUNDLE", required=True, help="bundle folder to write")
    parser.add_argument("--mode", choices=("smooth", "linear"), default="smooth", help="default: smooth")
    parser.add_argument("--fastest", action="store_true",
                        help="let the time warp fly steps faster than the schedule (joint time-optimal)")
    parser.add_argument("--unsafe-aborts", action="store_true",
                        help="write the bundle even when the abort contingency is not safe at some instant (named); "
                        "`mapfly go` then refuses it without its own --unsafe-aborts")
    parser.add_argument("--tube", type=float, metavar="M",
                        help=f"tube radius around scheduled segments (default {DEFAULT_TUBE} m without a scene)")
    parser.add_argument("--iterations", type=int, default=0, metavar="N",
                        help="refinement rounds: re-separate the smoothed pieces and re-solve (default 0)")
    parser.add_argument("--margin", type=float, metavar="M",
                        help="metres kept beyond every envelope and obstacle radius (default: the scene's "
                        "defaults.margin, else the error budget of the scene's localisation: at its limits, "
                        f"{POSITIONING} when it names none; 0 for boOX files); a schedule that does not keep it is "
                        "refused (exit 5); `mapfly go` refuses a margin below the budget of the system it flies with")
    parser.add_argument("--vmax", type=float, metavar="M/S", help="speed limit (default: the scene's, else 1.0)")
    parser.add_argument("--amax", type=float, metavar="M/S2", help="acceleration limit (default: scene's, else 2.0)")
    parser.add_argument("--workers", type=int, metavar="N", help="QP processes (default: automatic, at most 2)")
    parser.add_argument("--json", action="store_true",
                        help='print {"drones", "duration", "min_separation", "min_clearance", "max_speed", '
                        '"max_accel", "pieces", "bytes", "format", "seconds", …} on stdout')
    parser.set_defaults(run=run)


def _limits(args: argparse.Namespace, default: Limits | None) -> Limits | None:
    from core.errors import ModelError
    from core.model import Limits

    if args.vmax is None and args.amax is None:
        return None
    base = default or Limits()
    try:
        vmax = args.vmax if args.vmax is not None else base.vmax
        return Limits(vmax, args.amax if args.amax is not None else base.amax)
    except ModelError as exc:
        raise InputError(f"--vmax/--amax: {exc.reason}") from None


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.markup import escape

    from compiler import InfeasibleError, compile_schedule
    from compiler.options import CompileOptions
    from core.files import check_output_folder, read_text
    from formats.boox import parse_schedule
    from formats.bundle import MANIFEST

    if args.tube is not None and not args.tube > 0:
        raise InputError(f"--tube: expected a positive radius in metres, got {args.tube}")
    if args.margin is not None and not (math.isfinite(args.margin) and 0 <= args.margin <= MAX_MARGIN):
        raise InputError(f"--margin: expected metres in 0..{MAX_MARGIN:g}, got {args.margin}")
    if args.iterations < 0:
        raise InputError(f"--iterations: expected 0 or more, got {args.iterations}")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers: expected 1 or more processes, got {args.workers}")
    err = Console(stderr=True)
    with err.status("loading…") as status:
        problem = load_problem_from_args(args)
        text = read_text(args.schedule)
        schedule = parse_schedule(text, problem, args.schedule)
        check_output_folder(args.output, MANIFEST)  # before compiling, which can take minutes
        status.update("compiling…")
        try:
            options = CompileOptions(mode=args.mode, limits=_limits(args, problem.limits), fastest=args.fastest,
                                     tube=args.tube, iterations=args.iterations, workers=args.workers,
                                     margin=args.margin, unsafe_aborts=args.unsafe_aborts)
            result = compile_schedule(schedule, options,
                                      progress=lambda stage, frac: status.update(f"compiling: {stage}…"))
        except InfeasibleError as exc:
            print(f"mapfly compile: infeasible: {exc}", file=sys.stderr)
            return exitcodes.INFEASIBLE
        result = dataclasses.replace(result, schedule_sha256=hashlib.sha256(text.encode()).hexdigest())
        status.update("writing the bundle…")
        try:
            result.write(args.output)
        except OSError as exc:
            raise InputError(f"cannot write the bundle: {exc.strerror or exc}", args.output) from None
    summary = result.summary()
    if args.json:
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return exitcodes.OK
    v = result.verification
    out = Console(soft_wrap=True)
    formats = ", ".join(d.name for d in result.drones if d.format == "compressed")
    clearance = "n/a" if v.min_clearance is None else f"{rounded(v.min_clearance, 3):.3f} m"
    gap = "" if v.separation_m is None else f" = {rounded(v.separation_m, 3):.3f} m outside the envelopes"
    out.print(f"{args.output}: {len(result.drones)} drones, mode {result.mode}, duration {result.duration:.3f} s "
              f"({_pace(result)})")
    out.print(f"margins (asked {v.margin:g} m): separation {v.min_separation:.3f} (1.0 = touching){gap}, "
              f"clearance {clearance} beyond the obstacle radius, "
              f"|v| {v.max_speed:.3f} / {result.limits.vmax:g} m/s, |a| {v.max_accel:.3f} / {result.limits.amax:g} m/s²"
              + (" (unsmoothed: velocity steps)" if result.mode == "linear" else ""))
    out.print(_budget_line(result, problem.limits))
    if result.mode == "smooth":
        out.print(f"joints: velocity jumps ≤ {v.max_jump * 1000:.2f} mm/s, acceleration ≤ {v.max_accel_jump:.4f} m/s²")
    pieces = [d.n_pieces for d in result.drones]
    out.print(f"pieces {min(pieces)}–{max(pieces)}, bytes {max(len(d.data) for d in result.drones)} max of 4096"
              + (f"; compressed format: drones {formats}" if formats else "")
              + (f"; tube {result.tube} m" if result.tube else "")
              + f"; {result.seconds:.2f} s")
    if result.contingency_check is not None:
        line = result.contingency_check.describe([d.name for d in result.drones])
        out.print(line if result.contingency_check.ok else f"[red]{escape(line)}[/red]")
    for check in result.phase_checks:
        line = check.describe([d.name for d in result.drones])
        out.print(line if check.ok else f"[red]{escape(line)}[/red]")
    return exitcodes.OK


def _budget_line(result: CompileResult, scene_limits: Limits | None) -> str:
    """What the margin is: the default (the budget at the limits) or given, and whether it covers this flight's
    error budget with the system it was compiled for."""
    from core.errorbudget import LABELS, default_margin
    from core.model import Limits

    need = result.manifest().budget()
    margin = result.verification.margin
    within = scene_limits or Limits()
    how = (f" = the {LABELS[need.system]} budget at the limits |v| ≤ {within.vmax:g} m/s, |a| ≤ {within.amax:g} m/s² "
           f"(the default)" if abs(margin - default_margin(need.system, within.vmax, within.amax)) < 1e-9 else "")
    head = (f"error budget ({LABELS[need.system]}, localisation {need.system}): {need.total * 100:.1f} cm at this "
            f"flight's {need.speed:.2f} m/s relative and {need.accel:.2f} m/s² ({need.worst} sets it); margin "
            f"{margin * 100:.1f} cm{how}")
    if margin >= need.total - 1e-9:
        return f"{head}: covered"
    return f"[red]{head}: NOT covered: `mapfly go` refuses it without --below-budget[/red]"


def _pace(result: CompileResult) -> str:
    """Why the flight lasts what it does, against the schedule's makespan and the two reference timings."""
    if result.duration > result.makespan + 5e-4:
        why = f"the schedule's makespan {result.makespan:.3f} s, slowed where it broke the |v| or |a| limits"
    elif result.duration < result.makespan - 5e-4:
        why = f"faster than the schedule's makespan {result.makespan:.3f} s (--fastest)"
    else:
        why = "the schedule's makespan, flown at the plan's pace within the limits; never shorter without --fastest"
    if result.uniform_duration:
        why += (f"; the first smoothing, at the schedule's times, slowed uniformly to the limits would take "
                f"{result.uniform_duration:.3f} s")
    if result.optimal_duration:
        why += f"; time-optimal along the same paths (toppra, what --fastest aims at): {result.optimal_duration:.3f} s"
    return why
