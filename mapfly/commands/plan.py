"""`mapfly plan`: plan a collision-free schedule (SMT-CBS^R or prioritized) and write it in boOX's schedule format."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import TYPE_CHECKING

from core.errors import InputError
from mapf.planning import ALGORITHMS, GUARANTEES
from mapfly import exitcodes
from mapfly.commands._defaults import MAX_MARGIN
from mapfly.commands._problem import add_problem_args, load_problem_from_args

if TYPE_CHECKING:
    from rich.console import Console
    from rich.status import Status

    from mapf.planning import PlanResult

#: Seconds of work before the progress line appears.
PROGRESS_AFTER = 1.0
#: Seconds between two heartbeat lines when stderr is not a terminal (a log file, CI).
HEARTBEAT = 10.0

_EXIT = {"solved": exitcodes.OK, "timeout": exitcodes.TIMEOUT, "unsolvable": exitcodes.UNSOLVABLE}


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    algos = "\n".join(f"  {name:<12} {GUARANTEES[name]}" for name in ALGORITHMS)
    parser = subparsers.add_parser(
        "plan",
        help="plan collision-free schedules (makespan-optimal SMT-CBS^R, or prioritized for large swarms)",
        description="Plan a schedule for every agent of the problem and write it in boOX's schedule format\n"
        "(3D coordinates stay in the map or scene, so 2D boOX users read it unchanged). Every schedule is\n"
        f"checked exactly for collisions before it is written.\n\nalgorithms:\n{algos}",
        epilog=exitcodes.epilog(exitcodes.OK, exitcodes.BAD_INPUT, exitcodes.TIMEOUT, exitcodes.UNSOLVABLE,
                                exitcodes.INTERRUPTED, c0="solved: the schedule was written"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_problem_args(parser)
    parser.add_argument("-o", "--output", metavar="SCHEDULE", required=True, help="schedule file to write")
    parser.add_argument("--algorithm", choices=ALGORITHMS, default="smtcbsr", help="planner (default: smtcbsr)")
    parser.add_argument("--timeout", type=float, metavar="S",
                        help="stop after S seconds of wall time: smtcbsr writes the best plan found with its proven "
                        "lower bound and gap (Ctrl-C does the same); exit 3 only when there is no plan at all")
    parser.add_argument("--margin", type=float, metavar="M",
                        help="metres to keep beyond every pair's envelope, for the compiler to keep in flight "
                        "(default: the scene's defaults.margin, else the error budget of the scene's localisation: "
                        "at its limits, mocap when it names none; 0 for boOX files); the bodies are grown by "
                        "M/2 plus a few mm of room")
    parser.add_argument("--json", action="store_true",
                        help='print {"solved", "optimal", "makespan", "lower_bound", "gap", "sum_of_costs", '
                        '"seconds", …} on stdout')
    parser.set_defaults(run=run)


class _ProgressLine:
    """A one-line status on stderr (bound, clauses, conflicts), shown once planning takes over a second; when
    stderr is not a terminal, a heartbeat line every HEARTBEAT seconds instead."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.t0 = time.monotonic()
        self.status: Status | None = None
        self.last_beat = self.t0

    def __call__(self, info: dict[str, float]) -> None:
        now = time.monotonic()
        if now - self.t0 < PROGRESS_AFTER:
            return
        if "bound" in info:
            best = info.get("incumbent", math.inf)
            text = (f"bound {info['bound']:.3f} s" + (f" (best plan {best:.3f} s)" if math.isfinite(best) else "")
                    + f"  clauses {int(info['clauses'])}  conflicts {int(info['conflicts'])}"
                    f"  SAT calls {int(info['iterations'])}")
        else:
            text = f"round {int(info['round'])}: planned {int(info['planned'])}/{int(info['agents'])} agents"
        if not self.console.is_terminal:
            if now - self.last_beat >= HEARTBEAT:
                self.last_beat = now
                self.console.print(f"mapfly plan: still planning after {now - self.t0:.0f} s: {text}",
                                   highlight=False)
            return
        if self.status is None:
            self.status = self.console.status(text)
            self.status.start()
        else:
            self.status.update(text)

    def stop(self) -> None:
        if self.status is not None:
            self.status.stop()


def _summary(result: PlanResult) -> str:
    if result.solved:
        stopped = " (interrupted)" if result.interrupted else ""
        return (f"solved in {result.seconds:.2f} s{stopped}: makespan {result.makespan:.3f}, sum of costs "
                f"{result.sum_of_costs:.3f} — {result.guarantee}")
    why = result.stats.get("reason")
    return f"{result.status} after {result.seconds:.2f} s" + (f": {why}" if why else "")


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from core.files import check_output_file
    from formats.boox import write_schedule
    from mapf.planning import plan

    if args.timeout is not None and not args.timeout > 0:
        raise InputError(f"--timeout: expected a positive number of seconds, got {args.timeout}")
    if args.margin is not None and not (math.isfinite(args.margin) and 0 <= args.margin <= MAX_MARGIN):
        raise InputError(f"--margin: expected metres in 0..{MAX_MARGIN:g}, got {args.margin}")
    problem = load_problem_from_args(args)
    check_output_file(args.output)  # before planning, which can take minutes
    err = Console(stderr=True, soft_wrap=True)
    line = _ProgressLine(err)
    try:
        result = plan(problem, args.algorithm, timeout=args.timeout, progress=line, margin=args.margin)
    finally:
        line.stop()
    if result.schedule is not None:
        write_schedule(result.schedule, args.output, result.lower_bound)
    if args.json:
        json.dump(result.to_json(), sys.stdout)
        sys.stdout.write("\n")
    else:
        err.print(f"mapfly plan: {_summary(result)}" + (f" → {args.output}" if result.solved else ""), markup=False)
        if result.assignment:
            err.print("mapfly plan: team goals: " + ", ".join(f"{k} → {v}" for k, v in result.assignment.items()),
                      highlight=False)
    return exitcodes.INTERRUPTED if result.interrupted else _EXIT[result.status]
