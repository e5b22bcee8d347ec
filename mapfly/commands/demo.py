"""`mapfly demo`: the main job end to end — the thesis scenario and a 3D mission planned, compiled, flown on the
embedded simulated swarm through the real cflib, evaluated and plotted into one folder."""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from core.errors import InputError
from mapfly import exitcodes
from mapfly.commands._defaults import SIM_LOCALISATIONS

#: The repository's maps/ folder (the demo's inputs), found beside the installed source.
if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

MAPS = Path(__file__).resolve().parents[2] / "maps"


@dataclass(frozen=True)
class DemoMission:
    """One demo mission: a scene to plan and fly, and optionally a boOX schedule from the thesis to validate."""

    name: str
    scene: str
    thesis_map: str | None = None
    thesis_agents: str | None = None
    thesis_schedule: str | None = None
    algorithm: str = "smtcbsr"


MISSIONS = (
    DemoMission("thesis", "aviary_4_1b.yaml", "aviary_4_1b.mapR", "thesis_4_1b.kruR", "thesis_4_1b.schedule"),
    DemoMission("aviary_3d_margin", "aviary_3d_margin.yaml", algorithm="prioritized"),
)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="plan, compile, fly (simulated swarm), evaluate and plot the thesis scenario and a 3D mission",
        description="The main job: validate the thesis' own boOX schedule, then for the thesis scenario\n"
        "(aviary graph 4.1b, two drones; SMT-CBS^R) and a 3D aviary mission keeping a 3 cm margin (six drones;\n"
        "prioritized): plan, compile (smooth and\n"
        "linear bundles), fly the smooth bundle on simulated Crazyflies through cflib over UDP, evaluate the\n"
        "logs and draw the flight. Everything goes to --out; a summary table is printed.",
        epilog=exitcodes.epilog(exitcodes.OK, exitcodes.BAD_INPUT, exitcodes.FLIGHT_FAILED, exitcodes.INTERRUPTED,
                                c0="every mission planned, compiled, flew and landed",
                                c7="a mission failed (planning, compiling or flying; see the table)"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", default="out", metavar="DIR", help="output folder (default %(default)s)")
    parser.add_argument("--maps", default=str(MAPS), metavar="DIR", help="folder with the demo's maps")
    parser.add_argument("--localisation", choices=SIM_LOCALISATIONS, default=None,
                        help="positioning system of the simulated drones (default: each scene's localisation:, "
                        "motion capture for both missions); the missions keep the thesis' margins (0 and 3 cm), "
                        "below the error budget, and are flown anyway (--below-budget), saying by how much")
    parser.add_argument("--noise", type=float, default=None, metavar="M",
                        help="the positioning system's measurement σ in m (default: the preset's calibrated value)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    parser.set_defaults(run=run)


def _thesis_check(m: DemoMission, maps: Path, console: Console) -> dict[str, object]:
    """Validate the schedule boOX returned in the thesis, on the thesis' own map and agents."""
    from formats.boox import load_problem, read_schedule
    from mapf.validate import validate

    problem = load_problem(maps / str(m.thesis_map), maps / str(m.thesis_agents))
    check = validate(read_schedule(maps / str(m.thesis_schedule), problem))
    names = tuple(a.name for a in problem.agents)
    console.print(f"[bold]thesis schedule[/bold] ({m.thesis_schedule}): "
                  f"{'[green]valid[/green]' if check.valid else '[red]collisions[/red]'}, makespan "
                  f"{check.makespan:.3f} s, sum of costs {check.sum_of_costs:.3f} s, closest approach "
                  f"{check.min_separation:.2f} × the summed radii")
    return check.to_json(names)


def _clear_previous_run(run: Path) -> None:
    """Remove the run folder an earlier demo left (so that the demo runs again); refuse anything else there."""
    import shutil

    if not run.exists():
        return
    if run.is_dir() and ((run / "run.json").is_file() or (run / "bundle").is_dir()):
        shutil.rmtree(run)
    else:
        raise InputError("exists and is not a demo run folder; move it away or choose another --out", str(run))


def _mission(m: DemoMission, maps: Path, out: Path, noise: float | None, localisation: str | None,
             console: Console) -> dict[str, object]:
    """Plan, compile, fly, evaluate and plot one mission; returns its summary row."""
    import mapfly
    from analysis import plot_run

    folder = out / m.name
    folder.mkdir(parents=True, exist_ok=True)
    _clear_previous_run(folder / "run")
    row: dict[str, object] = {"mission": m.name}
    if m.thesis_schedule:
        row["thesis_schedule"] = _thesis_check(m, maps, console)
    problem = mapfly.load(scene=maps / m.scene)
    with console.status(f"{m.name}: planning {problem.n_agents} drones ({m.algorithm})"):
        planned = mapfly.plan(problem, algorithm=m.algorithm, timeout=60)
    schedule = planned.schedule
    if schedule is None:  # not solved
        console.print(f"[red]{m.name}: planning ended {planned.status}[/red]")
        return {**row, "ok": False, "stage": "plan", "status": planned.status}
    from formats.boox import write_schedule

    write_schedule(schedule, folder / "plan.schedule")
    thesis = row.get("thesis_schedule")
    console.print(f"[bold]{m.name}[/bold]: planned {problem.n_agents} drones in {planned.seconds:.2f} s, "
                  f"makespan {planned.makespan:.3f} s ({planned.guarantee})"
                  + (_versus_thesis(planned.makespan, float(thesis["makespan"])) if isinstance(thesis, dict) else ""))
    from compiler import InfeasibleError
    from compiler.pipeline import CompileOptions
    from core.errorbudget import Positioning

    with console.status(f"{m.name}: compiling smooth and linear bundles"):
        t0 = time.perf_counter()
        try:
            compiled = mapfly.compile(schedule, CompileOptions(mode="smooth"))
            smooth = compiled.write(folder / "bundle-smooth")
            mapfly.compile(schedule, CompileOptions(mode="linear")).write(folder / "bundle-linear")
        except InfeasibleError as exc:
            console.print(f"[red]{m.name}: compile refused: {exc}[/red]")
            return {**row, "ok": False, "stage": "compile", "reason": str(exc)}
        compile_s = time.perf_counter() - t0
    margins = compiled.margins
    console.print(f"  compiled in {compile_s:.2f} s: flight {compiled.duration:.2f} s, min separation "
                  f"{margins.min_separation:.2f}, peak |a| {margins.max_accel:.2f} m/s²")
    need = smooth.manifest.budget(None if localisation in (None, "external") else Positioning(localisation))
    if margins.margin < need.total:
        console.print(f"  [yellow]margin {margins.margin * 100:.1f} cm is below the {need.label} error budget "
                      f"{need.total * 100:.1f} cm ({need.worst}): flown anyway, as `mapfly go --below-budget` does "
                      "(run.json records it)[/yellow]", highlight=False)
    console.print(f"  flying {problem.n_agents} simulated Crazyflies through cflib (real time)…")
    run_dir = folder / "run"
    from mapfly.api import SimulatorLagWarning

    with warnings.catch_warnings(record=True, action="always", category=SimulatorLagWarning) as caught:
        run = mapfly.fly(smooth, sim=True, run_dir=run_dir, sim_noise=noise, sim_localisation=localisation,
                         below_budget=True)
    for w in caught:  # the simulator's lag as one line of the demo's; any other warning as Python shows it
        if issubclass(w.category, SimulatorLagWarning):
            console.print(f"[yellow]  warning: {w.message}[/yellow]", highlight=False)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    row.update(ok=run.ok, stage=run.stage, reason=run.reason, drones=problem.n_agents,
               makespan=planned.makespan, duration=compiled.duration, start_skew_ms=run.start_skew_ms,
               sim_lag=json.loads((run_dir / "run.json").read_text()).get("sim_lag"))
    if not run.ok:
        console.print(f"[red]  {_failure(m.name, run.stage, run.reason)}[/red]")
        return row
    from analysis.verdict import judge_run

    judged = judge_run(run_dir)  # what `mapfly eval` says of the run
    metrics, truth = judged.estimate, judged.truth
    plot_run(run_dir, folder / "flight.png")
    row.update(mean_error=metrics.tracking.avg, max_error=metrics.tracking.max,
               min_separation=metrics.min_separation, min_clearance=metrics.min_clearance,
               truth_mean_error=None if truth is None else truth.tracking.avg,
               truth_min_separation=None if truth is None else truth.min_separation,
               truth_min_clearance=None if truth is None else truth.min_clearance,
               safe=judged.verdict.safe, verdict=judged.verdict.to_json(), flagged=judged.lag_note)
    console.print(f"  flown: mean tracking error {metrics.tracking.avg * 100:.1f} cm (estimate), min separation "
                  f"{metrics.min_separation:.2f} (estimate)"
                  + ("" if truth is None else f", {truth.min_separation:.2f} (truth)")
                  + f", start skew {run.start_skew_ms:.2f} ms, {judged.verdict.lines()[0]} → {folder / 'flight.png'}")
    return row


def _versus_thesis(makespan: float | None, thesis: float) -> str:
    """Why this plan's makespan differs from the thesis' boOX schedule's (printed just before it)."""
    if makespan is None or abs(makespan - thesis) < 5e-4:
        return ""
    if makespan < thesis:
        return (f"; {thesis - makespan:.3f} s shorter than the thesis' boOX schedule ({thesis:.3f} s): both pass "
                "the same closed-form collision check, the thesis plan waits longer than it needs to")
    return f"; {makespan - thesis:.3f} s longer than the thesis' boOX schedule ({thesis:.3f} s)"


def _failure(mission: str, stage: str | None, reason: str | None) -> str:
    """The line of a mission whose flight failed: which mission, at which stage, why."""
    where = {"preflight": "before take-off (preflight)", "flight": "in the air", "interrupted": "(interrupted)"}
    return f"{mission}: the flight failed {where.get(str(stage), f'at stage {stage}')}: {reason or 'no reason given'}"


def _table(rows: list[dict[str, object]]) -> Table:
    """The summary: one row per measure, one column per mission (mission names whole, every label whole at 80
    columns; metres and seconds, separation 1.0 = bodies touching)."""
    from rich.table import Table

    table = Table(title="mapfly demo: flown on simulated Crazyflies; errors from the logged estimates, verdict on "
                  "the true positions", title_justify="left")
    labels = {"drones": "drones", "makespan": "plan makespan s", "duration": "flight s",
              "mean_error": "mean error m", "max_error": "max error m",
              "min_separation": "min separation (estimate)", "truth_min_separation": "min separation (truth)",
              "safe": "safe (truth)", "start_skew_ms": "start skew ms", "stage": "ended"}
    table.add_column("mission", no_wrap=True)
    for r in rows:
        table.add_column(str(r.get("mission", "")), justify="right", no_wrap=True)
    for key, label in labels.items():
        table.add_row(label, *(f"{v:.3f}" if isinstance(v, float) else str(v) for v in (r.get(key, "") for r in rows)))
    return table


def run(args: argparse.Namespace) -> int:
    if args.noise is not None and not args.noise >= 0:
        raise InputError(f"--noise: expected metres >= 0, got {args.noise}")
    maps, out = Path(args.maps), Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError("--out: exists and is not a folder", str(out))
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out: cannot make the output folder: {exc.strerror}", str(out)) from None
    from rich.console import Console

    console = Console(stderr=True)
    rows = [_mission(m, maps, out, args.noise, args.localisation, console) for m in MISSIONS]
    (out / "summary.json").write_text(json.dumps(rows, indent=2) + "\n")
    if args.json:
        json.dump(rows, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        console = Console()
        console.print(_table(rows))
        console.print(f"pictures, bundles, run logs: {out}/")
    return exitcodes.OK if all(r.get("ok") for r in rows) else exitcodes.FLIGHT_FAILED
