"""`mapfly eval`: how well runs flew — tracking error (AVG, MSE, max), separation and clearance actually flown."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from core.errors import InputError
from mapfly import exitcodes
from mapfly.commands._defaults import EVAL_UNCERTAINTY as DEFAULT_UNCERTAINTY

if TYPE_CHECKING:
    from rich.console import Console

    from analysis.evaluate import RunMetrics
    from analysis.verdict import Judged

#: Columns of the text output when it goes to a file or a pipe (a terminal's own width otherwise).
WIDE = 200

EPILOG = exitcodes.epilog(exitcodes.OK, exitcodes.INVALID, exitcodes.BAD_INPUT, exitcodes.INTERRUPTED,
                         c0="every run flew safely", c1="a run flew too close: separation < 1 or clearance < 0 (in "
                         "truth when simulated, else in the estimate beyond its uncertainty)")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval",
        help="measure run folders: tracking error, separation and clearance flown, arrival, hover",
        description="Compare each drone's logged flight with what it was meant to fly, over flight time\n"
        "[0, duration] (t = 0 at the synchronised start). AVG = mean distance, MSE = mean squared distance, max =\n"
        "worst sample (the seed's definitions). Also: time-free deviation from the scheduled path, arrival error\n"
        "at the goal, and over the whole flight from motors on to motors off (take-off, move to start,\n"
        "trajectory, landing): minimum inter-drone separation (ellipsoid-normalised, 1.0 = bodies touching) and\n"
        "minimum clearance (obstacle sphere to nearest box or wall, m; < 0 = inside; the floor does not count\n"
        "within 0.15 m of above the drone's own pad or landing spot, where it sits, nor once the landing has\n"
        "begun), hover statistics of still drones, and over several runs the best and worst flights. Measured\n"
        "on the logged (estimated) positions and, for a simulated run, also on the true positions (RUN/truth/).\n"
        "The verdict is the truth's when there is one; otherwise the estimate's, counting a crossing only if it\n"
        "holds with every drone --uncertainty m further from the other (bodies and obstacle spheres shrunk by it),\n"
        "so estimate noise alone is not UNSAFE.\n"
        "An UNSAFE verdict names the pair or box, the moment and the stage of the flight, the distance in metres\n"
        "and the source. A simulated run whose simulator ran 0.1 s or more behind real time (run.json sim_lag)\n"
        "is flagged: its figures are the loaded simulator's.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("runs", metavar="RUN", nargs="+", help="run folder(s) written by `mapfly go` (or mapfly.fly)")
    parser.add_argument(
        "--reference", choices=("schedule", "trajectory"), default=None,
        help="compare with the schedule's constant-velocity motion (through the time warp) or the compiled "
        "trajectory (default: trajectory for smooth bundles, schedule for linear ones)",
    )
    parser.add_argument("--uncertainty", type=float, default=DEFAULT_UNCERTAINTY, metavar="M",
                        help="how far (m) a logged estimate may be from the truth, for runs without truth "
                        "(default %(default)s; motion capture: ~0.005)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON on stdout")
    parser.set_defaults(run=run)


def _fmt(x: float | None, digits: int = 3) -> str:
    return "—" if x is None or x != x or x in (float("inf"), float("-inf")) else f"{x:.{digits}f}"


#: What each column means, for the legend under the table (only the printed columns are explained).
_LEGEND = {
    "AVG": "AVG/MSE/max tracking error",
    "path": "path = mean deviation from the scheduled path",
    "goal": "goal = distance to the goal at the end",
    "settle": "settle = s until within 0.1 m of it for good",
    "clear": "clear = closest obstacle approach (sphere to box or wall)",
    "acc": "acc = peak acceleration m/s²",
    "hover": "hover = AVG around the centre of a still drone",
}


def _title(label: str, m: RunMetrics, run: dict[str, object], safe: bool) -> str:
    """The run's headline: tracking, which pair came closest and when, clearance, and whether the flight was cut."""
    stage = f", {m.closest_pair.stage}" if m.closest_pair is not None and m.closest_pair.stage else ""
    pair = (f" ({m.separation_pair[0]}, {m.separation_pair[1]} at t = {_fmt(m.separation_time, 1)} s{stage})"
            if m.separation_pair and m.separation_time is not None else "")
    cut = run.get("aborted_at")
    ended = (f", cut at t = {_fmt(float(cut), 1)} s ({run.get('reason') or run.get('outcome')})"
             if isinstance(cut, int | float) else "")
    return (f"{label} (estimate): AVG {_fmt(m.tracking.avg)} m, min separation {_fmt(m.min_separation, 2)}{pair}, "
            f"min clearance {_fmt(m.min_clearance)} m{ended}{'' if safe else '  [red]UNSAFE[/red]'}")


def _run_record(folder: str) -> dict[str, object]:
    """run.json of a run folder (already read and checked by evaluate_run), for the outcome and the cut time."""
    try:
        record = json.loads((Path(folder) / "run.json").read_text())
    except (OSError, ValueError):
        return {}
    return record if isinstance(record, dict) else {}


def _print_run(console: Console, label: str, m: RunMetrics, run: dict[str, object], safe: bool) -> None:
    """Headline, per-drone table and the legend of its columns (headline and legend unwrapped: a table would wrap
    them to its own width)."""
    from rich import box
    from rich.markup import escape
    from rich.table import Table

    hover = any(d.hover is not None for d in m.drones)
    columns = ("drone", "AVG", "MSE", "max", "path", "goal", "settle", "clear", "acc", *(("hover",) if hover else ()))
    table = Table(box=box.SIMPLE_HEAD)
    for col in columns:
        table.add_column(col, justify="right", no_wrap=True)
    for d in m.drones:
        cells = [d.name, _fmt(d.tracking.avg), f"{d.tracking.mse:.1e}", _fmt(d.tracking.max),
                 _fmt(d.path_deviation.avg), _fmt(d.arrival_error), _fmt(d.settle_time, 1), _fmt(d.min_clearance),
                 _fmt(d.peak_acceleration, 2)]
        if hover:
            cells.append("" if d.hover is None else _fmt(d.hover.stats.avg))
        table.add_row(*cells)
    console.print(_title(escape(label), m, run, safe), soft_wrap=True)
    console.print(table)
    console.print("metres (MSE m²): " + ", ".join(_LEGEND[c] for c in columns if c in _LEGEND), soft_wrap=True)


def _summary(judged: Judged) -> list[str]:
    """The flag of a lagged simulation, the truth's figures (simulated runs) and the verdict, one line each."""
    from rich.markup import escape

    out = [] if judged.lag_note is None else [f"[yellow]{escape(judged.lag_note)}[/yellow]"]
    t = judged.truth
    if t is not None:
        out.append(f"truth: AVG {_fmt(t.tracking.avg)} m, max {_fmt(t.tracking.max)} m, min separation "
                   f"{_fmt(t.min_separation, 2)}, min clearance {_fmt(t.min_clearance)} m")
    lines = judged.verdict.lines()
    colour = "green" if judged.verdict.safe else "red"
    return [*out, f"[{colour}]{escape(lines[0])}[/{colour}]", *(f"  {escape(line)}" for line in lines[1:])]


def run(args: argparse.Namespace) -> int:
    if not args.uncertainty >= 0:
        raise InputError(f"--uncertainty: expected metres >= 0, got {args.uncertainty}")
    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    from analysis.evaluate import best_and_worst
    from analysis.verdict import judge_run

    results: list[tuple[str, Judged]] = []
    err = Console(stderr=True)
    with Progress(console=err, transient=True, disable=len(args.runs) < 2) as progress:
        task = progress.add_task("evaluating runs", total=len(args.runs))
        for folder in args.runs:
            results.append((folder, judge_run(Path(folder), args.reference, args.uncertainty)))
            progress.advance(task)
    ranked = best_and_worst([(label, j.estimate) for label, j in results])
    if args.json:
        out = {
            "runs": [{"run": label, **j.estimate.to_json(), "truth": None if j.truth is None else j.truth.to_json(),
                      "verdict": j.verdict.to_json(), "flagged": j.lag_note} for label, j in results],
            "best_and_worst": {k: {"run": r.run, "drone": r.drone, **r.tracking.to_json()} for k, r in ranked.items()},
        }
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        console = Console() if sys.stdout.isatty() else Console(width=WIDE)  # piped: no wrapping at 80 columns
        for label, j in results:
            _print_run(console, label, j.estimate, _run_record(label), j.verdict.safe)
            for line in _summary(j):
                console.print(line, soft_wrap=True)
        if len(results) > 1 and ranked:
            table = Table(title="best and worst flights", title_justify="left")
            for col in ("", "run", "drone", "AVG m", "MSE m²", "max m"):
                table.add_column(col)
            for key, r in ranked.items():
                table.add_row(key.replace("_", " "), r.run, r.drone, _fmt(r.tracking.avg), _fmt(r.tracking.mse, 4),
                              _fmt(r.tracking.max))
            console.print(table)
    return exitcodes.OK if all(j.verdict.safe for _, j in results) else exitcodes.INVALID
