"""Tracking benchmark: the seed's go_to sequences vs linear and smoothed bundles, flown in the simulator.

Each scenario is planned (mapf.planning.plan), compiled twice (compiler.compile_schedule, linear and smooth) and
flown three ways with the same dynamics, controller, noise and seed (sim.fastforward.fly):
  goto    the seed's method: at each schedule step's start a go_to(target vertex, duration = step duration)
  linear  the linear baseline bundle, uploaded and started as a trajectory
  smooth  the smoothed bundle
Tracking error is the true flown position against what the method intends at that instant (the schedule's
constant-velocity motion for goto and linear, the compiled trajectory for smooth); path deviation is the time-free
distance to the scheduled polyline. Writes benchmarks/results/tracking.{md,json} and tracking_*.png.

    python benchmarks/tracking.py [--quick] [--json] [--out benchmarks/results]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import Progress

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.evaluate import Flight, Mission, RunMetrics, evaluate_flights  # noqa: E402
from analysis.metrics import peak_acceleration  # noqa: E402
from analysis.plots import drone_colours, save_figure  # noqa: E402
from analysis.reference import ScheduleIntent, TimeWarp  # noqa: E402
from analysis.runs import missions  # noqa: E402
from mapf.model import Problem, Scene, Schedule  # noqa: E402

METHODS = ("goto", "linear", "smooth")
#: Take-off (s, to the start height at ≤ 0.5 m/s), then a go_to onto the exact start, then the mission.
TAKEOFF_SPEED = 0.5
SETTLE_BEFORE = 2.0
#: Flown after the plan's end to see where each drone comes to rest (s).
SETTLE_AFTER = 3.0
SEED = 7
PLAN_TIMEOUT = 240.0  # s


@dataclass(frozen=True)
class Scenario:
    """A scene file flown as is, or with its obstacle boxes removed (`board=False`)."""

    name: str
    scene: str
    board: bool = True
    drones: int | None = None  # keep the first n agents of the scene (None: all)
    view: tuple[int, int] | None = None  # axes of the path panels (None: drop the flattest axis)


SCENARIOS = (
    Scenario("horizontal, board", "maps/foam_board_horizontal.yaml"),
    Scenario("horizontal, no board", "maps/foam_board_horizontal.yaml", board=False),
    Scenario("vertical, board", "maps/foam_board_vertical.yaml", view=(1, 2)),  # side view: under or over the wall
    Scenario("vertical, no board", "maps/foam_board_vertical.yaml", board=False, view=(1, 2)),
    Scenario("aviary 3D", "maps/aviary_3d_8.yaml"),
    Scenario("hall 3D", "maps/hall_3d.yaml"),
)


@dataclass(frozen=True, eq=False)
class Flown:
    """One scenario flown by one method: its metrics, peak acceleration and what the plots need."""

    scenario: str
    method: str
    noise: float
    metrics: RunMetrics
    peak_accel: float
    flights: tuple[Flight, ...]
    missions: tuple[Mission, ...]
    step_times: np.ndarray  # flight times at which schedule steps begin (the corners)

    def row(self) -> dict[str, object]:
        m = self.metrics
        settle = [d.settle_time for d in m.drones]
        return {
            "scenario": self.scenario,
            "method": self.method,
            "noise": self.noise,
            "drones": len(m.drones),
            "mean_error": _r(m.tracking.avg),
            "mse": _r(m.tracking.mse),
            "max_error": _r(m.tracking.max),
            "path_deviation": _r(float(np.mean([d.path_deviation.avg for d in m.drones]))),
            "max_path_deviation": _r(max(d.path_deviation.max for d in m.drones)),
            "arrival_error": _r(max(d.arrival_error for d in m.drones)),
            "min_separation": _r(m.min_separation),
            "min_clearance": _r(m.min_clearance),
            "duration": None if None in settle else _r(max(settle)),  # type: ignore[type-var]
            "planned_duration": _r(m.duration),
            "peak_acceleration": _r(self.peak_accel),
            "safe": m.safe,
        }


def _r(x: float) -> float | None:
    return round(float(x), 4) if np.isfinite(x) else None


def load(s: Scenario) -> Problem:
    """The scenario's problem: its scene file, optionally without boxes, optionally fewer agents."""
    from mapf.scene_file import load_scene

    pb = load_scene(ROOT / s.scene)
    scene = pb.scene
    if not s.board and scene is not None:
        scene = Scene(scene.arena, (), scene.name)
    agents = pb.agents if s.drones is None else pb.agents[: s.drones]
    return replace(pb, scene=scene, agents=agents)


def plan(problem: Problem) -> Schedule:
    """A makespan-optimal schedule (SMT-CBS^R) for the scenario."""
    from mapf.planning import plan as mapf_plan

    result = mapf_plan(problem, timeout=PLAN_TIMEOUT)
    if result.schedule is None:
        raise RuntimeError(f"planning {problem.scene.name if problem.scene else ''}: {result.status}")
    return result.schedule


def compile_modes(schedule: Schedule) -> dict[str, Any]:
    """The linear baseline and the smoothed compilation of one schedule (compiler.compile_schedule results), or
    for a mode the compiler cannot do, its error message (reported as a failed method, not flown)."""
    from compiler.pipeline import compile_schedule
    from mapf.errors import MapflyError

    out: dict[str, Any] = {}
    for mode in ("linear", "smooth"):
        try:
            out[mode] = compile_schedule(schedule, mode=mode)
        except MapflyError as exc:
            out[mode] = f"compile {mode}: {exc}"
    return out


@dataclass(frozen=True)
class Failed:
    """A method that could not fly a scenario (its bundle did not compile)."""

    scenario: str
    method: str
    noise: float
    reason: str

    def row(self) -> dict[str, object]:
        return {"scenario": self.scenario, "method": self.method, "noise": self.noise, "failed": self.reason,
                **dict.fromkeys(("mean_error", "max_error", "path_deviation", "min_separation", "min_clearance",
                                 "duration"))}


def _takeoff(starts: np.ndarray) -> tuple[list[list[object]], float]:
    """Commands taking each drone from the floor below its start onto its start; the mission start time T0."""
    from sim.commands import GoTo, Takeoff

    rise = float(max(1.0, starts[:, 2].max() / TAKEOFF_SPEED))
    cmds = [[Takeoff(0.0, float(p[2]), rise), GoTo(rise + 0.2, *map(float, p), 0.0, 1.5)] for p in starts]
    return cmds, rise + 0.2 + 1.5 + SETTLE_BEFORE


def fly_method(method: str, bundle: Any, noise: float) -> tuple[np.ndarray, Any, float]:
    """Fly every drone of the bundle by `method`; returns flight times (since T0), the sim's states, the end."""
    from sim.commands import DefineTrajectory, GoTo, StartTrajectory, TrajectoryKind
    from sim.fastforward import fly

    drones = bundle.drones
    starts = np.array([d.start for d in drones], dtype=float)
    cmds, t0 = _takeoff(starts)
    if method == "goto":
        end = float(bundle.makespan)
        for c, d in zip(cmds, drones, strict=True):
            for a0, a1, *_, x1, y1, z1 in np.asarray(d.schedule, dtype=float):
                if a1 > a0:
                    c.append(GoTo(t0 + a0, x1, y1, z1, 0.0, a1 - a0))
    else:
        end = float(bundle.duration)
        for c, d in zip(cmds, drones, strict=True):
            kind = TrajectoryKind.COMPRESSED if d.format == "compressed" else TrajectoryKind.POLY4D
            c.append(DefineTrajectory(0.0, 1, 0, d.n_pieces, kind, d.data))
            c.append(StartTrajectory(t0, 1))
    initial = starts * np.array([1.0, 1.0, 0.0])
    states = fly(cmds, initial, noise=noise, seed=SEED, duration=t0 + end + SETTLE_AFTER)
    return states.t - t0, states, end


def evaluate_method(method: str, scenario: str, bundles: dict[str, Any], noise: float, scene: Scene | None) -> Flown:
    """Fly and measure one method on one scenario."""
    bundle = bundles["linear" if method == "goto" else method]
    t, states, end = fly_method(method, bundle, noise)
    if method == "goto":
        ms = tuple(
            Mission(m.name, ScheduleIntent(d.schedule, TimeWarp.identity(end)), m.path, m.goal, m.body_radii,
                    m.obstacle_radius)
            for m, d in zip(missions(bundle, "schedule"), bundle.drones, strict=True)
        )
    else:
        ms = missions(bundle, "schedule" if method == "linear" else "trajectory")
    step_starts = np.unique(np.concatenate([np.asarray(d.schedule)[:, 0] for d in bundle.drones]))
    steps = step_starts if method == "goto" else TimeWarp(np.asarray(bundle.time_warp)).flight_time(step_starts)
    flights = tuple(Flight(m.name, t, states.pos[i], states.vel[i]) for i, m in enumerate(ms))
    metrics = evaluate_flights(flights, ms, scene, end, arrival_hold=SETTLE_AFTER)
    w = (t >= 0) & (t <= end)
    peak = max(peak_acceleration(t[w], states.vel[i][w]) for i in range(len(ms)))
    return Flown(scenario, method, noise, metrics, peak, flights, ms, steps)


METHOD_COLOURS = {"goto": "#c0392b", "linear": "#e67e22", "smooth": "#2471a3"}


def _projection(flown: Flown) -> tuple[int, int]:
    """The two axes to draw: drop the one along which the scheduled paths spread least (x–z for a vertical
    sequence, x–y otherwise)."""
    pts = np.vstack([m.path for m in flown.missions])
    flat = int(np.argmin(np.ptp(pts, axis=0)))
    return (0, 1) if flat == 2 else (0, 2) if flat == 1 else (1, 2)


def scenario_figure(runs: list[Flown], scene: Scene | None, title: str, view: tuple[int, int] | None = None) -> object:
    """Per method the flown paths over the schedule's (projected; a ring marks the worst error), tracking error
    over time, and one drone's speed against its intended speed: where go_to lingers (speed falls to zero at each
    vertex) and the linear baseline overshoots corners (speed steps the drone cannot follow)."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    fig = Figure(figsize=(16, 12), dpi=100, layout="constrained")
    grid = fig.add_gridspec(3, len(runs), height_ratios=(1.6, 0.8, 0.8))
    ax_i, ax_j = view or _projection(runs[0])
    names = "xyz"
    focus = int(np.argmax([len(m.path) for m in runs[0].missions]))  # the drone with the most schedule steps
    for k, fl in enumerate(runs):
        ax = fig.add_subplot(grid[0, k])
        if scene is not None:
            for b in scene.obstacles:
                ax.add_patch(Rectangle((b.lo[ax_i], b.lo[ax_j]), b.size[ax_i], b.size[ax_j], facecolor="#d9822b",
                                       edgecolor="#8a4b0f", alpha=0.35))
        colours = drone_colours(len(fl.missions))
        worst = (-1.0, np.zeros(3))
        for m, f, c in zip(fl.missions, fl.flights, colours, strict=True):
            w = (f.t >= 0) & (f.t <= fl.metrics.duration)
            ax.plot(m.path[:, ax_i], m.path[:, ax_j], color="k", lw=0.8, ls=":", alpha=0.7)
            ax.plot(f.position[w, ax_i], f.position[w, ax_j], color=c, lw=1.4)
            ax.scatter(m.path[:, ax_i], m.path[:, ax_j], color="k", s=6, zorder=4)
            err = np.linalg.norm(f.position[w] - m.intent.position(f.t[w]), axis=1)
            if len(err) and err.max() > worst[0]:
                worst = (float(err.max()), f.position[w][int(err.argmax())])
        ax.scatter(worst[1][ax_i], worst[1][ax_j], s=260, facecolor="none", edgecolor="red", lw=2, zorder=6,
                   label=f"worst error {worst[0]:.2f} m")
        ax.legend(loc="lower right", fontsize=8)
        d = fl.metrics
        ax.set_title(f"{fl.method}: mean {d.tracking.avg:.3f} m, path dev "
                     f"{np.mean([x.path_deviation.avg for x in d.drones]):.3f} m, min sep {d.min_separation:.2f}",
                     fontsize=10, color=METHOD_COLOURS[fl.method])
        ax.set_aspect("equal")
        ax.set_xlabel(f"{names[ax_i]} (m)")
        ax.set_ylabel(f"{names[ax_j]} (m)")
        ax.grid(alpha=0.25)
        if scene is not None:
            ax.set_xlim(scene.arena.lo[ax_i], scene.arena.hi[ax_i])
            ax.set_ylim(scene.arena.lo[ax_j], scene.arena.hi[ax_j])
    err_ax = fig.add_subplot(grid[1, :])
    speed_ax = fig.add_subplot(grid[2, :], sharex=err_ax)
    few = len(runs[0].missions) <= 4  # with many drones the step starts would fill the axis
    for fl in runs:
        t = fl.flights[0].t
        w = (t >= 0) & (t <= fl.metrics.duration)
        err = np.stack([np.linalg.norm(f.position[w] - m.intent.position(t[w]), axis=1)
                        for f, m in zip(fl.flights, fl.missions, strict=True)])
        c = METHOD_COLOURS[fl.method]
        err_ax.plot(t[w], err.mean(axis=0), color=c, lw=1.8, label=f"{fl.method} (mean over drones; band: min–max)")
        err_ax.fill_between(t[w], err.min(axis=0), err.max(axis=0), color=c, alpha=0.15)
        f, m = fl.flights[focus], fl.missions[focus]
        intended = np.linalg.norm(np.gradient(m.intent.position(t[w]), t[w], axis=0), axis=1)
        speed_ax.plot(t[w], np.linalg.norm(f.velocity[w], axis=1), color=c, lw=1.6, label=f"{fl.method} flown")
        speed_ax.plot(t[w], intended, color=c, lw=1.0, ls="--", alpha=0.8, label=f"{fl.method} intended")
        if few:
            for s in fl.step_times:
                for ax in (err_ax, speed_ax):
                    ax.axvline(s, color=c, lw=0.5, alpha=0.25)
    err_ax.set_ylabel("tracking error (m)")
    err_ax.set_ylim(bottom=0)
    err_ax.grid(alpha=0.3)
    err_ax.legend(loc="upper right", fontsize=9)
    speed_ax.set_xlabel("flight time since start (s)" + ("; faint lines: schedule step starts (corners, waits)"
                                                         if few else ""))
    speed_ax.set_ylabel(f"speed of drone {runs[0].missions[focus].name} (m/s)")
    speed_ax.set_ylim(bottom=0)
    speed_ax.grid(alpha=0.3)
    speed_ax.legend(loc="upper right", fontsize=8, ncol=3)
    fig.suptitle(title, fontsize=14, weight="bold")
    return fig


def summary_figure(rows: list[dict[str, object]], noises: tuple[float, ...]) -> object:
    """Mean tracking error per scenario and method, one panel per noise level, annotated; failures marked."""
    from matplotlib.figure import Figure

    scen = list(dict.fromkeys(str(r["scenario"]) for r in rows))
    fig = Figure(figsize=(13, 4.2 * (len(noises) + 1)), dpi=100, layout="constrained")
    width = 0.27
    x = np.arange(len(scen))
    for p, noise in enumerate(noises):
        ax = fig.add_subplot(len(noises) + 1, 1, p + 1)
        for k, method in enumerate(METHODS):
            found = {str(r["scenario"]): r["mean_error"] for r in rows if r["method"] == method and r["noise"] == noise}
            vals = np.array([np.nan if found.get(s) is None else float(found[s]) for s in scen])  # type: ignore[arg-type]
            bars = ax.bar(x + (k - 1) * width, np.nan_to_num(vals), width, color=METHOD_COLOURS[method], label=method)
            ax.bar_label(bars, labels=["not\ncompiled" if np.isnan(v) else f"{v:.3f}" for v in vals], fontsize=8,
                         padding=2)
        ax.set_xticks(x, scen)
        ax.set_ylabel("mean tracking error (m)")
        ax.set_ylim(0, None)
        ax.margins(y=0.15)
        ax.set_title(f"position noise {noise * 100:g} cm", fontsize=11)
        ax.legend(loc="upper left")
        ax.grid(axis="y", alpha=0.3)
    ax = fig.add_subplot(len(noises) + 1, 1, len(noises) + 1)
    for k, method in enumerate(METHODS):
        found = {str(r["scenario"]): r["min_separation"] for r in rows
                 if r["method"] == method and r["noise"] == noises[0]}
        vals = np.array([np.nan if found.get(s) is None else float(found[s]) for s in scen])  # type: ignore[arg-type]
        bars = ax.bar(x + (k - 1) * width, np.nan_to_num(vals), width, color=METHOD_COLOURS[method], label=method)
        ax.bar_label(bars, labels=["" if np.isnan(v) else f"{v:.2f}" for v in vals], fontsize=8, padding=2)
    ax.axhline(1.0, color="red", lw=1.2, ls="--", label="bodies touch (1.0)")
    ax.set_yscale("log")
    ticks = [0.125, 0.25, 0.5, 1, 2, 4, 8]
    ax.set_yticks(ticks, [f"{v:g}" for v in ticks])
    ax.minorticks_off()
    ax.set_xticks(x, scen)
    ax.set_ylabel("min separation flown (log)")
    ax.set_title(f"closest approach of two drones, ellipsoid-normalised (noise {noises[0] * 100:g} cm)", fontsize=11)
    ax.legend(loc="upper right", fontsize=9)
    ax.grid(axis="y", alpha=0.3, which="both")
    fig.suptitle("Tracking error in the simulator: the seed's go_to steps vs the linear and the smoothed bundle",
                 fontsize=13, weight="bold")
    return fig


def run_scenario(s: Scenario, noises: tuple[float, ...], boarded: dict[str, Schedule]) -> list[Flown | Failed]:
    """Plan (or reuse the boarded variant's schedule, as the seed flew the same sequence), compile, fly, measure."""
    pb = load(s)
    if not s.board and s.scene in boarded:
        schedule = Schedule(pb, boarded[s.scene].plans)
    else:
        schedule = plan(pb)
        boarded[s.scene] = schedule
    bundles = compile_modes(schedule)
    out: list[Flown | Failed] = []
    for noise in noises:
        for m in METHODS:
            bundle = bundles["linear" if m == "goto" else m]
            if isinstance(bundle, str):
                out.append(Failed(s.name, m, noise, bundle))
            else:
                out.append(evaluate_method(m, s.name, bundles, noise, pb.scene))
    return out


def markdown(rows: list[dict[str, object]], noises: tuple[float, ...], elapsed: float) -> str:
    """The results page: headline ratios, then every figure per noise level."""

    def f(x: object, d: int = 3) -> str:
        return "—" if x is None else f"{float(x):.{d}f}"  # type: ignore[arg-type]

    out = ["# Tracking benchmark (simulator)", "",
           "Generated by `python benchmarks/tracking.py`: each scenario is planned, compiled linear and smooth,",
           "and flown three ways with the same simulated Crazyflie (dynamics, Mellinger controller, estimator noise,",
           "seed). Errors in metres against each method's own intent at the same instant (schedule at constant",
           "velocity for goto and linear, the compiled trajectory for smooth); path deviation is time-free (distance",
           "to the scheduled polyline); separation ellipsoid-normalised (≥ 1 safe); clearance = obstacle sphere to",
           "nearest box or wall (≥ 0 safe); duration = time until every drone stays within 0.1 m of its goal.", "",
           f"Total run time {elapsed:.0f} s.", ""]
    for noise in noises:
        sub = [r for r in rows if r["noise"] == noise]
        out += [f"## Headline, position noise {noise * 100:g} cm", "",
                "| scenario | drones | goto mean | linear mean | smooth mean | smooth / linear | smooth / goto "
                "| min sep goto / linear / smooth | smooth min clear | smooth safe |",
                "|---|---|---|---|---|---|---|---|---|---|"]
        for scen in dict.fromkeys(str(r["scenario"]) for r in sub):
            by = {r["method"]: r for r in sub if r["scenario"] == scen}
            g, li, sm = (by[m]["mean_error"] for m in METHODS)
            ratio = [f"{sm / x:.2f}" if sm is not None and x else "—" for x in (li, g)]  # type: ignore[operator]
            safe = "failed" if "failed" in by["smooth"] else "yes" if by["smooth"]["safe"] else "**no**"
            seps = " / ".join(f(by[m]["min_separation"], 2) for m in METHODS)
            out.append(f"| {scen} | {by['goto'].get('drones', '—')} | {f(g)} | {f(li)} | {f(sm)} | {ratio[0]} | "
                       f"{ratio[1]} | {seps} | {f(by['smooth']['min_clearance'])} | {safe} |")
        out += ["", f"## All figures, position noise {noise * 100:g} cm", "",
                "| scenario | method | mean err | MSE | max err | path dev | max path dev | arrival | min sep | "
                "min clear | duration s | plan s | peak acc m/s² |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in sub:
            if "failed" in r:
                out.append(f"| {r['scenario']} | {r['method']} | failed: {r['failed']} |" + " |" * 11)
                continue
            out.append(f"| {r['scenario']} | {r['method']} | {f(r['mean_error'])} | {f(r['mse'], 4)} | "
                       f"{f(r['max_error'])} | {f(r['path_deviation'])} | {f(r['max_path_deviation'])} | "
                       f"{f(r['arrival_error'])} | {f(r['min_separation'], 2)} | {f(r['min_clearance'])} | "
                       f"{f(r['duration'], 1)} | {f(r['planned_duration'], 1)} | {f(r['peak_acceleration'], 2)} |")
        out.append("")
    return "\n".join(out)


def _atomic_text(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="default noise only (the full run adds noise 0)")
    parser.add_argument("--json", action="store_true", help='print {"runs": [...]} as JSON on stdout')
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results"), help="folder for md, json, png")
    args = parser.parse_args(argv)
    from sim.estimator import DEFAULT_NOISE

    noises = (DEFAULT_NOISE,) if args.quick else (DEFAULT_NOISE, 0.0)
    scenarios = list(SCENARIOS)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    err = Console(stderr=True)
    flown: list[Flown | Failed] = []
    started = time.perf_counter()
    with Progress(console=err, transient=True) as bar:
        task = bar.add_task("flying scenarios", total=len(scenarios))
        boarded: dict[str, Schedule] = {}
        for s in scenarios:
            bar.update(task, description=f"flying {s.name}")
            runs = run_scenario(s, noises, boarded)
            flown += runs
            first = [r for r in runs if r.noise == noises[0] and isinstance(r, Flown)]
            slug = s.name.replace(" ", "_").replace(",", "")
            if first:
                title = f"{s.name}: {len(first[0].missions)} drones, noise {noises[0] * 100:g} cm"
                save_figure(scenario_figure(first, load(s).scene, title, s.view), out / f"tracking_{slug}.png")
            bar.advance(task)
    elapsed = time.perf_counter() - started
    rows = [r.row() for r in flown]
    save_figure(summary_figure(rows, noises), out / "tracking_summary.png")
    _atomic_text(out / "tracking.md", markdown(rows, noises, elapsed))
    _atomic_text(out / "tracking.json", json.dumps({"runs": rows}, indent=1) + "\n")
    if args.json:
        json.dump({"runs": rows}, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(markdown(rows, noises, elapsed) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
