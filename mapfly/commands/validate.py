"""`mapfly validate`: check a boOX schedule exactly for collisions on its problem; print verdict, makespan, cost."""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

from mapfly import exitcodes
from mapfly.commands._problem import add_problem_args, load_problem_from_args

if TYPE_CHECKING:
    from rich.table import Table

    from mapf.validate import Validation

#: Slack of the exact check, m (mapf.validate.DIST_TOL; quoted in --help without importing numpy).
DIST_TOL = 2.0e-3
#: Collisions listed in the human-readable table (all of them go to --json).
SHOWN = 20


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "validate",
        help="check a schedule for collisions (exact, continuous time)",
        description="Check every pair of agents' time-overlapping actions in closed form: do two bodies come\n"
        "closer than their separation (spheres: r_a + r_b) allows? Agents stay at their goals after their plans.\n"
        f"Slack {DIST_TOL * 1000:g} mm for boOX's 3-decimal times. Separation is normalised: 1.0 = touching.",
        epilog=exitcodes.epilog(exitcodes.OK, exitcodes.INVALID, exitcodes.BAD_INPUT, exitcodes.INTERRUPTED,
                                c0="valid: no collision", c1="collisions (listed)"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_problem_args(parser)
    parser.add_argument("schedule", metavar="SCHEDULE", help="boOX schedule file")
    parser.add_argument("--json", action="store_true", help="print the verdict as JSON on stdout")
    parser.set_defaults(run=run)


def _table(result: Validation, names: tuple[str, ...]) -> Table:
    from rich.table import Table

    table = Table(title=f"{len(result.collisions)} collision(s)", title_justify="left")
    for col in ("agents", "actions", "time s", "distance m", "separation", "interval s"):
        table.add_column(col, justify="right")
    for c in result.collisions[:SHOWN]:
        table.add_row(f"{names[c.agent_a]}, {names[c.agent_b]}", f"{c.action_a + 1}, {c.action_b + 1}",
                      f"{c.time:.3f}", f"{c.distance:.3f}", f"{c.separation:.3f}", f"{c.t_enter:.3f}–{c.t_exit:.3f}")
    return table


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from formats.boox import read_schedule
    from mapf.validate import validate

    with Console(stderr=True).status("validating…"):  # shown on a terminal only; large schedules take a second
        problem = load_problem_from_args(args)
        schedule = read_schedule(args.schedule, problem)
        result = validate(schedule)
    names = tuple(a.name for a in problem.agents)
    if args.json:
        json.dump(result.to_json(names), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        out = Console(soft_wrap=True)
        verdict = "[green]valid[/green]" if result.valid else "[red]INVALID[/red]"
        out.print(f"{args.schedule}: {verdict}  agents {problem.n_agents}  makespan {result.makespan:.3f}  "
                  f"sum of costs {result.sum_of_costs:.3f}  min separation {result.min_separation:.3f}")
        if result.collisions:
            out.print(_table(result, names))
            if len(result.collisions) > SHOWN:
                out.print(f"… and {len(result.collisions) - SHOWN} more (see --json)")
    return exitcodes.OK if result.valid else exitcodes.INVALID
