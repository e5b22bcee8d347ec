"""Tracking benchmark: the seed's go_to sequences vs linear and smoothed bundles, flown in the simulator.

Each scenario is planned (mapf.planning.plan), compiled twice (compiler.compile_schedule, linear and smooth) and
flown three ways with the same dynamics, controller, localisation and seed (sim.fastforward.fly):
  goto    the seed's method: at each schedule step's start a go_to(target vertex, duration = step duration)
  linear  the schedule's constant-velocity motion
  smooth  the smoothed bundle
At equal timing (the headline) goto and linear fly the schedule through the smooth bundle's time warp (manifest
`time_warp`; linear as constant-velocity go_tos between the warp's and the schedule's knots), so every method
flies the same plan in the same time; at native timing goto flies schedule time and linear its own bundle.
The error is the true flown position against the verified motion at that instant (the schedule through the warp
for goto and linear, the compiled trajectory for smooth), split into tracking (flown vs the set-point given) and
the set-point's own deviation from the verified motion. Writes benchmarks/results/tracking.{md,json}, *.png.

    python benchmarks/tracking.py [--quick] [--json] [--out benchmarks/results]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import Progress

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.evaluate import FlownTrack, Mission, RunMetrics, evaluate_flights  # noqa: E402
from analysis.metrics import peak_acceleration  # noqa: E402
from analysis.plots import drone_colours, save_figure  # noqa: E402
from analysis.reference import ScheduleIntent, TimeWarp  # noqa: E402
from analysis.runs import missions  # noqa: E402
from compiler.pads import bundle_pads  # noqa: E402
from core.files import atomic_write_text  # noqa: E402
from core.model import Problem, Scene, Schedule  # noqa: E402
from uploader.flight import FlightOptions  # noqa: E402
from uploader.stages import FlightStage  # noqa: E402
from uploader.timeline import plan_flight  # noqa: E402

METHODS = ("goto", "linear", "smooth")
#: Every method takes off from the bundle's pads on `mapfly go`'s timeline (uploader.timeline.plan_flight) and lands as
#: `go` lands (the same plan) SETTLE_AFTER s after the plan's end (at rest until then, to see where
#: each drone comes to rest); separation and clearance are judged over all of it, motors on to motors off.
TAKEOFF = FlightOptions()
SETTLE_AFTER = 3.0
SEED = 7
PLAN_TIMEOUT = 240.0  # s
#: Localisation presets flown (sim.localisation): the full run, and --quick.
LOCALISATIONS = ("mocap", "lps-twr", "lps-tdoa")
QUICK_LOCALISATIONS = ("mocap",)
#: The error breakdown (full run, motion capture, linear and smooth at equal timing): the simulator with one
#: source of error after another switched off, to see what the smoothed flights' error is made of.
AS_SIMULATED = "as simulated"
VARIANTS: dict[str, dict[str, Any]] = {
    AS_SIMULATED: {},
    "exact estimate": {"exact_estimate": True},
    "exact estimate, no thrust noise": {"noise": 0.0},
    "ideal, no downwash": {"noise": 0.0, "downwash": False},
}


@dataclass(frozen=True)
class Scenario:
    """A scene file flown as is, or with its obstacle boxes removed (`board=False`)."""

    name: str
    scene: str
    board: bool = True
    drones: int | None = None  # keep the first n agents of the scene (None: all)
    view: tuple[int, int] | None = None  # axes of the path panels (None: drop the flattest axis)
    algorithm: str = "smtcbsr"  # planner (prioritized where a margin makes SMT-CBS^R too slow)


SCENARIOS = (
    Scenario("horizontal, board", "maps/foam_board_horizontal.yaml"),
    Scenario("horizontal, no board", "maps/foam_board_horizontal.yaml", board=False),
    Scenario("vertical, board", "maps/foam_board_vertical.yaml", view=(1, 2)),  # side view: under or over the wall
    Scenario("vertical, no board", "maps/foam_board_vertical.yaml", board=False, view=(1, 2)),
    Scenario("aviary 3D", "maps/aviary_3d_8_margin.yaml", algorithm="prioritized"),
    Scenario("hall 3D", "maps/hall_3d.yaml"),
)


@dataclass(frozen=True, eq=False)
class Flown:
    """One scenario flown by one method at one timing with one localisation: its metrics and what plots need.

    `setpoint_error` is the mean distance from the true position to the set-point the drone was given (how well
    it tracks), `setpoint_deviation` the mean distance from that set-point to the verified motion (how far the
    method's own commands stray from it); the metrics' tracking error is their combined effect.
    """

    scenario: str
    method: str
    timing: str
    localisation: str
    metrics: RunMetrics
    peak_accel: float
    setpoint_error: float
    setpoint_deviation: float
    flights: tuple[FlownTrack, ...]
    missions: tuple[Mission, ...]
    step_times: np.ndarray  # flight times at which schedule steps begin (the corners)
    variant: str = "as simulated"  # the simulator as it is, or a breakdown variant (VARIANTS)

    def row(self) -> dict[str, object]:
        m = self.metrics
        settle = [d.settle_time for d in m.drones]
        return {
            "scenario": self.scenario,
            "method": self.method,
            "timing": self.timing,
            "localisation": self.localisation,
            "variant": self.variant,
            "drones": len(m.drones),
            "mean_error": _r(m.tracking.avg),
            "mse": _r(m.tracking.mse),
            "max_error": _r(m.tracking.max),
            "setpoint_error": _r(self.setpoint_error),
            "setpoint_deviation": _r(self.setpoint_deviation),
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
    from formats.scene import load_scene

    pb = load_scene(ROOT / s.scene)
    scene = pb.scene
    if not s.board and scene is not None:
        scene = Scene(scene.arena, (), scene.name)
    agents = pb.agents if s.drones is None else pb.agents[: s.drones]
    return replace(pb, scene=scene, agents=agents)


def plan(problem: Problem, algorithm: str = "smtcbsr") -> Schedule:
    """A schedule for the scenario keeping the scene's margin (SMT-CBS^R: makespan-optimal)."""
    from mapf.planning import plan as mapf_plan

    result = mapf_plan(problem, algorithm=algorithm, timeout=PLAN_TIMEOUT)
    if result.schedule is None:
        raise RuntimeError(f"planning {problem.scene.name if problem.scene else ''}: {result.status}")
    return result.schedule


def compile_modes(schedule: Schedule) -> dict[str, Any]:
    """The linear baseline and the smoothed compilation of one schedule (compiler.compile_schedule results), or
    for a mode the compiler cannot do, its error message (reported as a failed method, not flown)."""
    from compiler.pipeline import compile_schedule
    from core.errors import MapflyError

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
    timing: str
    localisation: str
    reason: str

    def row(self) -> dict[str, object]:
        return {"scenario": self.scenario, "method": self.method, "timing": self.timing,
                "localisation": self.localisation, "failed": self.reason,
                **dict.fromkeys(("mean_error", "max_error", "setpoint_error", "setpoint_deviation", "path_deviation",
                                 "min_separation", "min_clearance", "duration", "planned_duration",
                                 "peak_acceleration"))}


def _goto_steps(rows: np.ndarray, warp: TimeWarp, t0: float) -> list[object]:
    """The seed's method: one go_to per schedule step, to the step's end vertex, at the warped step times."""
    from sim.commands import GoTo

    out: list[object] = []
    for a0, a1, *_, x1, y1, z1 in rows:
        b0, b1 = (float(v) for v in warp.flight_time(np.array([a0, a1])))
        if b1 > b0:
            out.append(GoTo(t0 + b0, x1, y1, z1, 0.0, b1 - b0))
    return out


def _linear_steps(rows: np.ndarray, warp: TimeWarp, t0: float) -> list[object]:
    """The schedule's constant-velocity motion through the warp as constant-velocity go_tos, one per interval
    between schedule step boundaries and warp knots (the composition is linear there); waits hold the point."""
    from sim.commands import GoTo

    intent = ScheduleIntent(rows, warp)
    times = np.unique(np.concatenate([rows[:, 0], rows[:, 1], warp.knots[:, 0]]))
    times = times[(times >= rows[0, 0]) & (times <= rows[-1, 1])]
    flight = warp.flight_time(times)
    points = intent.position(flight)
    out: list[object] = []
    for k in range(len(times) - 1):
        if flight[k + 1] > flight[k] and np.any(points[k + 1] != points[k]):
            out.append(GoTo(t0 + float(flight[k]), *map(float, points[k + 1]), 0.0, float(flight[k + 1] - flight[k]),
                            linear=True))
    return out


def fly_method(method: str, timing: str, bundles: dict[str, Any], localisation: str, **sim: Any
               ) -> tuple[np.ndarray, Any, float, tuple[Mission, ...], np.ndarray, dict[FlightStage, float]]:
    """Fly every drone by `method` at `timing` ("equal": the smooth bundle's time warp for every method;
    "native": goto at schedule time, linear as its own bundle), pad to pad as `mapfly go` flies it. Returns
    flight times (since T0), the sim's states, the plan's end (s), the verified motion per drone (with its pads),
    the flight times of the schedule's steps and when each stage of the flight began (s since T0). `sim` are
    further options of sim.fastforward.fly (the error breakdown's switches)."""
    from sim.commands import DefineTrajectory, StartTrajectory, TrajectoryKind
    from sim.fastforward import fly
    from sim.localisation import box_anchors

    bundle = bundles["smooth" if timing == "equal" else "linear"]
    drones = bundle.drones
    starts = np.array([d.start for d in drones], dtype=float)
    where = bundle_pads(bundle)
    pads = where.pads
    step_starts = np.unique(np.concatenate([np.asarray(d.schedule)[:, 0] for d in drones]))
    if method == "goto" and timing == "native":
        end = float(bundle.makespan)
        warp = TimeWarp.identity(end)
    else:
        warp = TimeWarp(np.asarray(bundle.time_warp, dtype=float))
        end = float(bundle.duration)
    goals = np.array([d.goal for d in drones], dtype=float)
    # mapfly go's plan, the trajectories SETTLE_AFTER s long before the landing; each method flies its own middle
    plan = plan_flight(pads, starts, goals, where.landings, end + SETTLE_AFTER - TAKEOFF.settle, TAKEOFF)
    t0 = plan.t0
    cmds = plan.commands((FlightStage.TAKE_OFF, FlightStage.MOVE_TO_START))
    for c, d in zip(cmds, drones, strict=True):
        rows = np.asarray(d.schedule, dtype=float)
        if method == "goto":
            c += _goto_steps(rows, warp, t0)
        elif method == "linear" and timing == "equal":
            c += _linear_steps(rows, warp, t0)
        else:
            kind = TrajectoryKind.COMPRESSED if d.format == "compressed" else TrajectoryKind.POLY4D
            c += [DefineTrajectory(0.0, 1, 0, d.n_pieces, kind, d.data), StartTrajectory(t0, 1)]
    if method == "smooth":
        ms = missions(bundle, "trajectory")
    else:
        ms = tuple(Mission(m.name, ScheduleIntent(d.schedule, warp), m.path, m.goal, m.body_radii, m.obstacle_radius)
                   for m, d in zip(missions(bundle, "schedule"), drones, strict=True))
    ms = tuple(replace(m, pads=np.array([p, q])) for m, p, q in zip(ms, pads, where.landings, strict=True))
    after = [s.stage for s in plan.steps if s.at >= plan.t0 and s.stage is not FlightStage.TRAJECTORY]
    for c, own in zip(cmds, plan.commands(after), strict=True):
        c += own
    arena = bundle.scene.arena if bundle.scene is not None else None  # Loco anchors in the arena's corners
    anchors = None if arena is None else box_anchors(arena.lo, arena.hi)
    states = fly(cmds, pads, localisation=localisation, seed=SEED, duration=plan.end, anchors=anchors, **sim)
    return states.t - t0, states, end, ms, warp.flight_time(step_starts), plan.stages()


def evaluate_method(method: str, timing: str, scenario: str, bundles: dict[str, Any], localisation: str,
                    scene: Scene | None, variant: str = AS_SIMULATED) -> Flown:
    """Fly and measure one method at one timing on one scenario (true positions: what the drones really did),
    with the simulator as it is or with one of the breakdown's VARIANTS."""
    t, states, end, ms, steps, timeline = fly_method(method, timing, bundles, localisation, **VARIANTS[variant])
    flights = tuple(FlownTrack(m.name, t, states.pos[i], states.vel[i]) for i, m in enumerate(ms))
    metrics = evaluate_flights(flights, ms, scene, end, arrival_hold=SETTLE_AFTER, timeline=timeline)
    w = (t >= 0) & (t <= end)
    peak = max(peak_acceleration(t[w], states.vel[i][w]) for i in range(len(ms)))
    to_setpoint = np.concatenate([np.linalg.norm(states.pos[i][w] - states.sp_pos[i][w], axis=1)
                                  for i in range(len(ms))])
    setpoint_off = np.concatenate([np.linalg.norm(states.sp_pos[i][w] - m.intent.position(t[w]), axis=1)
                                   for i, m in enumerate(ms)])
    return Flown(scenario, method, timing, localisation, metrics, peak, float(to_setpoint.mean()),
                 float(setpoint_off.mean()), flights, ms, steps, variant)


def hover(localisation: str) -> dict[str, float]:
    """The hover figures of a localisation preset: six drones hover 10 s at 1 m. `avg` is the seed's (mean over
    drones of the logged estimate's mean distance from its centre), `error` Crazyswarm's (the true position's
    mean distance from the set-point), m."""
    from sim.commands import Takeoff
    from sim.fastforward import fly

    starts = [[x, y, 0.0] for x in (0.0, 1.5, 3.0) for y in (0.0, 1.5)]
    flown = fly([[Takeoff(0.0, 1.0, 1.5)]] * len(starts), starts, localisation=localisation, seed=SEED,
                duration=12.0)
    w = flown.t >= 2.0
    est = flown.est_pos[:, w]
    return {"avg": float(np.linalg.norm(est - est.mean(axis=1, keepdims=True), axis=2).mean()),
            "error": float(np.linalg.norm(flown.pos[:, w] - flown.sp_pos[:, w], axis=2).mean())}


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


def summary_figure(rows: list[dict[str, object]], localisations: tuple[str, ...]) -> object:
    """Mean error against the verified motion per scenario and method at equal timing, one panel per
    localisation, annotated; then the closest approach flown (truth). Failures marked."""
    from matplotlib.figure import Figure

    equal = [r for r in rows if r["timing"] == "equal" and r.get("variant", AS_SIMULATED) == AS_SIMULATED]
    scen = list(dict.fromkeys(str(r["scenario"]) for r in equal))
    fig = Figure(figsize=(13, 4.2 * (len(localisations) + 1)), dpi=100, layout="constrained")
    width = 0.27
    x = np.arange(len(scen))

    def panel(ax: Any, key: str, loc: str, labels: str) -> None:
        for k, method in enumerate(METHODS):
            found = {str(r["scenario"]): r[key] for r in equal if r["method"] == method and r["localisation"] == loc}
            vals = np.array([np.nan if found.get(s) is None else float(found[s]) for s in scen])  # type: ignore[arg-type]
            bars = ax.bar(x + (k - 1) * width, np.nan_to_num(vals), width, color=METHOD_COLOURS[method], label=method)
            ax.bar_label(bars, labels=["not\ncompiled" if np.isnan(v) else f"{v:{labels}}" for v in vals],
                         fontsize=8, padding=2)
        ax.set_xticks(x, scen)
        ax.grid(axis="y", alpha=0.3)

    for p, loc in enumerate(localisations):
        ax = fig.add_subplot(len(localisations) + 1, 1, p + 1)
        panel(ax, "mean_error", loc, ".3f")
        ax.set_ylabel("mean error vs verified motion (m)")
        ax.set_ylim(0, None)
        ax.margins(y=0.15)
        ax.set_title(f"equal timing (the smooth bundle's time warp for every method), localisation {loc}",
                     fontsize=11)
        ax.legend(loc="upper left")
    ax = fig.add_subplot(len(localisations) + 1, 1, len(localisations) + 1)
    panel(ax, "min_separation", localisations[0], ".2f")
    ax.axhline(1.0, color="red", lw=1.2, ls="--", label="bodies touch (1.0)")
    ax.set_yscale("log")
    ticks = [0.125, 0.25, 0.5, 1, 2, 4, 8]
    ax.set_yticks(ticks, [f"{v:g}" for v in ticks])
    ax.minorticks_off()
    ax.set_ylabel("min separation flown (log)")
    ax.set_title(f"closest approach of two drones in truth, ellipsoid-normalised (equal timing, "
                 f"{localisations[0]})", fontsize=11)
    ax.legend(loc="upper right", fontsize=9)
    fig.suptitle("Tracking in the simulator at equal flight time: the seed's go_to steps, the linear baseline and "
                 "the smoothed bundle", fontsize=13, weight="bold")
    return fig


def run_scenario(s: Scenario, localisations: tuple[str, ...], boarded: dict[str, Schedule],
                 breakdown: bool = False) -> list[Flown | Failed]:
    """Plan (or reuse the boarded variant's schedule, as the seed flew the same sequence), compile, fly every
    method at equal timing and goto/linear also at their native timing, with each localisation, and measure;
    with `breakdown` also linear and smooth at equal timing with motion capture in every VARIANTS."""
    pb = load(s)
    if not s.board and s.scene in boarded:
        schedule = Schedule(pb, boarded[s.scene].plans)
    else:
        schedule = plan(pb, s.algorithm)
        boarded[s.scene] = schedule
    bundles = compile_modes(schedule)
    out: list[Flown | Failed] = []
    for loc in localisations:
        for timing, methods in (("equal", METHODS), ("native", METHODS[:2])):
            for m in methods:
                bundle = bundles["smooth" if timing == "equal" else "linear"]
                if isinstance(bundle, str):
                    out.append(Failed(s.name, m, timing, loc, bundle))
                else:
                    out.append(evaluate_method(m, timing, s.name, bundles, loc, pb.scene))
    if breakdown and s.board and not isinstance(bundles["smooth"], str):  # the boarded twin says it for both
        for variant in list(VARIANTS)[1:]:
            for m in ("linear", "smooth"):
                out.append(evaluate_method(m, "equal", s.name, bundles, "mocap", pb.scene, variant))
    return out


def markdown(rows: list[dict[str, object]], localisations: tuple[str, ...], hover: dict[str, dict[str, float]],
             elapsed: float) -> str:
    """The results page: per localisation the equal-timing headline, the native-timing table, every figure; the
    error breakdown if it was flown."""
    variants = [r for r in rows if r.get("variant", AS_SIMULATED) != AS_SIMULATED]
    rows = [r for r in rows if r.get("variant", AS_SIMULATED) == AS_SIMULATED]

    def f(x: object, d: int = 3) -> str:
        return "—" if x is None else f"{float(x):.{d}f}"  # type: ignore[arg-type]

    out = ["# Tracking benchmark (simulator)", "",
           "Generated by `python benchmarks/tracking.py`: each scenario is planned, compiled linear and smooth, and",
           "flown by three methods with the same simulated Crazyflies (dynamics with motor thrust noise and",
           "downwash, Mellinger controller, the Kalman filter fusing the named localisation system, seed):",
           "goto = the seed's one go_to per schedule step; linear = the schedule's constant-velocity motion;",
           "smooth = the smoothed bundle. **Equal timing**: goto and linear fly the schedule through the smooth",
           "bundle's time warp (manifest `time_warp`), so all three fly the same plan in the same flight time;",
           "**native timing**: goto at the schedule's own times, linear as its own bundle.", "",
           "Figures in metres, from the true positions. mean err = distance to the verified motion at that",
           "instant (the schedule through the warp for goto and linear, the compiled trajectory for smooth);",
           "to setpoint = distance to the set-point the drone was given (how well it tracks); setpoint dev =",
           "that set-point's distance from the verified motion (how far the method's own commands stray);",
           "separation ellipsoid-normalised (≥ 1 safe); clearance = obstacle sphere to nearest box or wall",
           "(≥ 0 safe); flight s = the plan's duration; settle s = until every drone stays within 0.1 m of its",
           "goal; peak acc from the true velocity.", "",
           "Hover calibration (six drones, 10 s at 1 m after a 1.5 s take-off; AVG = the logged estimate's mean",
           "distance from its centre, the seed's figure; error = the true position's mean distance from the",
           "set-point, Crazyswarm's): "
           + ", ".join(f"{k} AVG {v['avg'] * 100:.2f} cm, error {v['error'] * 100:.2f} cm" for k, v in hover.items())
           + ". Published: the seed's Loco (TWR) AVG 3.1–4.1 cm; Crazyswarm's motion-capture hover error 0.58 cm.",
           "",
           f"Total run time {elapsed:.0f} s.", "", *targets(rows, variants)]
    for loc in localisations:
        sub = [r for r in rows if r["localisation"] == loc]
        eq = [r for r in sub if r["timing"] == "equal"]
        out += [f"## Equal timing, localisation {loc}", "",
                "| scenario | drones | flight s | goto mean | linear mean | smooth mean | smooth / linear | "
                "smooth / goto | to setpoint g / l / s | setpoint dev g / l / s | min sep g / l / s | "
                "smooth min clear | smooth safe |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for scen in dict.fromkeys(str(r["scenario"]) for r in eq):
            by = {r["method"]: r for r in eq if r["scenario"] == scen}
            g, li, sm = (by[m]["mean_error"] for m in METHODS)
            ratio = [f"{sm / x:.2f}" if sm is not None and x else "—" for x in (li, g)]  # type: ignore[operator]
            safe = "failed" if "failed" in by["smooth"] else "yes" if by["smooth"]["safe"] else "**no**"
            three = {k: " / ".join(f(by[m][k], 2 if k == "min_separation" else 3) for m in METHODS)
                     for k in ("setpoint_error", "setpoint_deviation", "min_separation")}
            drones = next((r["drones"] for r in by.values() if "drones" in r), "—")
            out.append(f"| {scen} | {drones} | {f(by['smooth']['planned_duration'], 1)} | {f(g)} | {f(li)} | "
                       f"{f(sm)} | {ratio[0]} | {ratio[1]} | {three['setpoint_error']} | "
                       f"{three['setpoint_deviation']} | {three['min_separation']} | "
                       f"{f(by['smooth']['min_clearance'])} | {safe} |")
        out += ["", f"## Native timing, localisation {loc} (goto at schedule time, linear as its own bundle; smooth "
                "as above)", "",
                "| scenario | goto flight s | goto mean | linear flight s | linear mean | smooth flight s | "
                "smooth mean | smooth / linear | smooth / goto |",
                "|---|---|---|---|---|---|---|---|---|"]
        for scen in dict.fromkeys(str(r["scenario"]) for r in eq):
            nat = {r["method"]: r for r in sub if r["scenario"] == scen and r["timing"] == "native"}
            sm_row = next(r for r in eq if r["scenario"] == scen and r["method"] == "smooth")
            sm = sm_row["mean_error"]
            g, li = nat["goto"]["mean_error"], nat["linear"]["mean_error"]
            ratio = [f"{sm / x:.2f}" if sm is not None and x else "—" for x in (li, g)]  # type: ignore[operator]
            out.append(f"| {scen} | {f(nat['goto']['planned_duration'], 1)} | {f(g)} | "
                       f"{f(nat['linear']['planned_duration'], 1)} | {f(li)} | {f(sm_row['planned_duration'], 1)} | "
                       f"{f(sm)} | {ratio[0]} | {ratio[1]} |")
        out += ["", f"## All figures, localisation {loc}", "",
                "| scenario | method | timing | mean err | MSE | max err | to setpoint | setpoint dev | path dev | "
                "arrival | min sep | min clear | flight s | settle s | peak acc m/s² |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in sub:
            if "failed" in r:
                out.append(f"| {r['scenario']} | {r['method']} | {r['timing']} | failed: {r['failed']} |" + " |" * 11)
                continue
            out.append(f"| {r['scenario']} | {r['method']} | {r['timing']} | {f(r['mean_error'])} | "
                       f"{f(r['mse'], 4)} | {f(r['max_error'])} | {f(r['setpoint_error'])} | "
                       f"{f(r['setpoint_deviation'])} | {f(r['path_deviation'])} | {f(r['arrival_error'])} | "
                       f"{f(r['min_separation'], 2)} | {f(r['min_clearance'])} | {f(r['planned_duration'], 1)} | "
                       f"{f(r['duration'], 1)} | {f(r['peak_acceleration'], 2)} |")
        out.append("")
    if variants:
        out += breakdown_table(rows, variants)
        out += reading(rows, hover)
    return "\n".join(out)


def reading(rows: list[dict[str, object]], hover: dict[str, dict[str, float]]) -> list[str]:
    """What the breakdown says about the ratio target: how low smooth would have to go against the hover error."""
    linear = [float(r["mean_error"]) for r in rows if r["localisation"] == "mocap" and r["timing"] == "equal"  # type: ignore[arg-type]
              and r["method"] == "linear" and r["mean_error"] is not None]
    if not linear or "mocap" not in hover:
        return []
    need = 0.30 * min(linear), 0.30 * max(linear)
    return [f"Reading: smooth ≤ 0.30 × linear asks for a smooth mean error of {need[0] * 100:.2f}–{need[1] * 100:.2f} "
            f"cm here, while a drone merely hovering with motion capture errs by {hover['mocap']['error'] * 100:.2f} "
            "cm in this simulator (Crazyswarm measured 0.58 cm on real Crazyflies). Only with the estimator's",
            "error taken away (the exact-estimate column, its range in the targets above) does the ratio come",
            "near 0.30, i.e. by simulating a drone that hovers better than a real one; with the firmware's filter",
            "a smoothed flight cannot err much less than the same drone does hovering.", ""]


def targets(rows: list[dict[str, object]], variants: list[dict[str, object]] | None = None) -> list[str]:
    """Issue 12's targets judged on this run (motion capture, equal timing): smooth ≤ 0.30 × linear and ≤ 0.20 ×
    goto in every scenario, no smoothed flight below separation 1 or clearance 0 in truth; the first ratio again
    with the exact estimate, if the breakdown was flown; and issue 10's: the smoothed flight no more than 10 %
    longer than the linear baseline's own (native timing)."""
    eq = [r for r in rows if r["localisation"] == "mocap" and r["timing"] == "equal"]
    by = {(str(r["scenario"]), str(r["method"])): r for r in eq}
    scen = list(dict.fromkeys(str(r["scenario"]) for r in eq))
    ratio: dict[str, list[float]] = {"linear": [], "goto": []}
    for sc in scen:
        sm = by.get((sc, "smooth"), {}).get("mean_error")
        for m in ratio:
            base = by.get((sc, m), {}).get("mean_error")
            if isinstance(sm, float) and isinstance(base, float) and base > 0:
                ratio[m].append(sm / base)
    smooth = [by[(sc, "smooth")] for sc in scen if (sc, "smooth") in by]
    if not smooth or not ratio["linear"] or not ratio["goto"]:
        return []
    unsafe = [str(r["scenario"]) for r in smooth if "failed" in r or not r["safe"]]
    worst_sep = min(float(r["min_separation"]) for r in smooth if r.get("min_separation") is not None)  # type: ignore[arg-type]
    worst_clear = min(float(r["min_clearance"]) for r in smooth if r.get("min_clearance") is not None)  # type: ignore[arg-type]

    def met(ok: bool) -> str:
        return "met" if ok else "**not met**"

    native = {str(r["scenario"]): r for r in rows
              if r["localisation"] == "mocap" and r["timing"] == "native" and r["method"] == "linear"}
    longer = {str(r["scenario"]): float(r["planned_duration"]) / float(native[str(r["scenario"])]["planned_duration"])  # type: ignore[arg-type]
              for r in smooth if str(r["scenario"]) in native}
    lin, goto = ratio["linear"], ratio["goto"]
    slowest = max(longer, key=longer.__getitem__) if longer else None
    return ["## Targets (motion capture; issue 12: equal timing, issue 10: flight time)", "",
            f"- smooth ≤ 0.30 × linear in every scenario: {min(lin):.2f}–{max(lin):.2f}, {met(max(lin) <= 0.30)}.",
            f"- smooth ≤ 0.20 × goto in every scenario: {min(goto):.2f}–{max(goto):.2f}, {met(max(goto) <= 0.20)}.",
            f"- no smoothed flight below separation 1 or clearance 0 in truth: closest {worst_sep:.2f}, clearance "
            f"{worst_clear:.3f} m, {met(not unsafe and worst_sep >= 1.0 and worst_clear >= 0.0)}.",
            *_exact_ratio(variants or []),
            *([f"- issue 10: the smoothed flight ≤ 1.10 × the linear baseline's own (native timing): up to "
               f"{longer[slowest]:.3f} × ({slowest}), {met(longer[slowest] <= 1.10)}."] if slowest else []), ""]


def _exact_ratio(variants: list[dict[str, object]]) -> list[str]:
    """The smooth / linear range with the exact estimate (the breakdown's first variant), as a target line."""
    exact = list(VARIANTS)[1]
    by = {(str(r["scenario"]), str(r["method"])): r["mean_error"] for r in variants if r.get("variant") == exact}
    ratios = [float(sm) / float(li) for (sc, m), sm in by.items() if m == "smooth"  # type: ignore[arg-type]
              if isinstance(sm, float) and isinstance(li := by.get((sc, "linear")), float) and li > 0]
    if not ratios:
        return []
    return [f"- the same smooth / linear with the {exact} (the controller given the true state; breakdown "
            f"below): {min(ratios):.2f}–{max(ratios):.2f}."]


def breakdown_table(rows: list[dict[str, object]], variants: list[dict[str, object]]) -> list[str]:
    """The error breakdown: mean error of linear and smooth (equal timing, motion capture) with one source of error
    after another switched off, and their ratio."""
    out = ["## What the error is made of (motion capture, equal timing)", "",
           "Linear and smooth flown again with sources of error switched off one after another: the estimator (the",
           "controller gets the true state and rates; the thrust noise stays), then the thrust noise too (the ideal",
           "drone, downwash still on), then the downwash (what is left is the controller's own lag behind the",
           "set-point, jerk feed-forward included). Mean error (m) linear / smooth, and smooth / linear; the",
           "no-board twins fly the same paths and are left out.", "",
           "| scenario | " + " | ".join(VARIANTS) + " |", "|---|" + "---|" * len(VARIANTS)]
    every = [r for r in rows if r["localisation"] == "mocap" and r["timing"] == "equal"] + variants
    for scen in dict.fromkeys(str(r["scenario"]) for r in variants):
        cells = []
        for v in VARIANTS:
            by = {r["method"]: r["mean_error"] for r in every
                  if r["scenario"] == scen and r.get("variant", AS_SIMULATED) == v}
            li, sm = by.get("linear"), by.get("smooth")
            ratio = f"{sm / li:.2f}" if isinstance(li, float) and isinstance(sm, float) and li else "—"
            cells.append("—" if li is None or sm is None else f"{li:.4f} / {sm:.4f} ({ratio})")
        out.append(f"| {scen} | " + " | ".join(cells) + " |")
    mean = {v: [float(r["mean_error"]) for r in every if r.get("variant", AS_SIMULATED) == v  # type: ignore[arg-type]
                and r["method"] == "smooth" and r["mean_error"] is not None and r["scenario"] in
                {x["scenario"] for x in variants}] for v in VARIANTS}
    if all(mean.values()):
        m = {v: float(np.mean(x)) for v, x in mean.items()}
        names = list(VARIANTS)
        parts = [("the estimator", m[names[0]] - m[names[1]]), ("the thrust noise", m[names[1]] - m[names[2]]),
                 ("the downwash", m[names[2]] - m[names[3]]), ("the controller's lag", m[names[3]])]
        out += ["", f"Smooth's mean error, {m[names[0]] * 100:.2f} cm over these scenarios, splits as: "
                + ", ".join(f"{k} {v * 100:.2f} cm" for k, v in parts) + " (differences of the means)."]
    return [*out, ""]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true",
                        help="motion capture only (the full run adds the Loco presets lps-twr and lps-tdoa)")
    parser.add_argument("--json", action="store_true", help='print {"runs": [...]} as JSON on stdout')
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results"), help="folder for md, json, png")
    args = parser.parse_args(argv)
    localisations = QUICK_LOCALISATIONS if args.quick else LOCALISATIONS
    scenarios = list(SCENARIOS)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    err = Console(stderr=True)
    flown: list[Flown | Failed] = []
    started = time.perf_counter()
    with Progress(console=err, transient=True) as bar:
        task = bar.add_task("flying scenarios", total=len(scenarios) + 1)
        from sim.localisation import PRESETS, Measures

        hovered = {loc: hover(loc) for loc, p in PRESETS.items()  # the calibration line; 'external' has no
                   if p.measures is not Measures.EXTERNAL}  # onboard measurement: without packets it drifts away
        bar.advance(task)
        boarded: dict[str, Schedule] = {}
        for s in scenarios:
            bar.update(task, description=f"flying {s.name}")
            runs = run_scenario(s, localisations, boarded, breakdown=not args.quick)
            flown += runs
            first = [r for r in runs if isinstance(r, Flown) and r.localisation == localisations[0]
                     and r.timing == "equal" and r.variant == AS_SIMULATED]
            slug = s.name.replace(" ", "_").replace(",", "")
            if first:
                title = (f"{s.name}: {len(first[0].missions)} drones, equal timing "
                         f"({first[0].metrics.duration:.1f} s), {localisations[0]}")
                save_figure(scenario_figure(first, load(s).scene, title, s.view), out / f"tracking_{slug}.png")
            bar.advance(task)
    elapsed = time.perf_counter() - started
    rows = [r.row() for r in flown]
    save_figure(summary_figure(rows, localisations), out / "tracking_summary.png")
    page = markdown(rows, localisations, hovered, elapsed)
    atomic_write_text(out / "tracking.md", page)
    atomic_write_text(out / "tracking.json", json.dumps({"hover": hovered, "runs": rows}, indent=1) + "\n")
    if args.json:
        json.dump({"hover": hovered, "runs": rows}, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(page + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
