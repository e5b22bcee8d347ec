"""compile_schedule: a validated schedule → per-drone verified, memory-fitting trajectories (smooth or linear)."""

from __future__ import annotations

import dataclasses
import hashlib
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import NoReturn, TypedDict, Unpack

import numpy as np

from compiler import contingency, linear, phases
from compiler.budget import pack
from compiler.contingency import ContingencyCheck
from compiler.diagnostics import CompileProgress, Diagnostics, Recorder
from compiler.errors import InfeasibleError
from compiler.flight import Swarm, Timed
from compiler.grid import StepGrid, quantise_ms, step_grid
from compiler.options import CompileOptions
from compiler.pads import PadDrones, plan_pads, scene_pads
from compiler.verify import Fleet, Tube, Verification, verify
from core.errorbudget import DEFAULT_POSITIONING, Positioning
from core.errors import InputError
from core.model import MAX_MARGIN, Limits, Scene, Schedule
from core.trajectory import Mode, Trajectory
from formats.boox import format_schedule, parse_schedule
from formats.bundle import Bundle, BundleDrone, Manifest, Margins, Timing, read_bundle, write_bundle
from formats.contingency import Contingency
from mapf.validate import validate

#: Default tube radius (m) around the scheduled segments when the scene has no obstacle boxes.
DEFAULT_TUBE = 0.1

__all__ = ["CompileOptions", "CompileProgress", "CompileResult", "OptionFields", "compile_schedule"]


@dataclass(frozen=True, eq=False)
class CompileResult:
    """The compiled plan: drones, shared duration and time warp, limits, margins and what it cost to compute.

    `uniform_duration` is the flight time a uniform stretch of the schedule-timed smoothing would need to meet the
    limits; `optimal_duration` the joint time-optimal flight time toppra found for the schedule-timed smoothed path
    (acceleration bounded per axis: a relaxation), with `fastest` along the flown paths under the verifier's limits;
    `schedule_sha256` hashes boOX's text of the schedule (the CLI replaces it by the hash of the file it read)."""

    mode: Mode
    drones: tuple[BundleDrone, ...]
    makespan: float
    duration: float
    time_warp: np.ndarray  # (m, 2) knots [schedule time, flight time]
    limits: Limits
    scene: Scene | None
    tube: float | None
    verification: Verification
    schedule_sha256: str
    seconds: float
    uniform_duration: float | None = None
    optimal_duration: float | None = None
    iterations: int = 0
    timings: dict[str, float] = field(default_factory=dict)
    diagnostics: Diagnostics = field(default_factory=Diagnostics)
    contingency: Contingency | None = None  # what every drone does on an abort (compiler.contingency)
    contingency_check: ContingencyCheck | None = None
    #: the take-off's contingency and the landing on the planned pads (`compiler.phases`; none: no safe pads)
    phase_checks: tuple[ContingencyCheck, ...] = ()
    localisation: Positioning = DEFAULT_POSITIONING  # the problem's: what the margin is budgeted for

    @property
    def margins(self) -> Margins:
        """What the verifier measured on the bytes: separation, clearance, joint jumps, peak speed and acceleration."""
        v = self.verification
        return Margins(v.margin, v.min_separation, v.separation_m, v.min_clearance, v.max_jump, v.max_accel_jump,
                       v.max_speed, v.max_accel)

    @property
    def n_bytes(self) -> int:
        """Bytes uploaded to all the drones together."""
        return sum(len(d.data) for d in self.drones)

    def manifest(self) -> Manifest:
        """The bundle's manifest of this result."""
        return Manifest(
            mode=self.mode,
            schedule_sha256=self.schedule_sha256,
            makespan=self.makespan,
            duration=self.duration,
            limits=self.limits,
            scene=self.scene,
            tube=self.tube,
            margins=self.margins,
            time_warp=self.time_warp,
            drones=self.drones,
            timing=Timing(self.uniform_duration, self.optimal_duration, self.iterations),
            contingency=self.contingency,
            localisation=self.localisation,
        )

    def write(self, path: str | Path) -> Bundle:
        """Write the bundle folder atomically (see `formats.bundle.write_bundle`) and return it as read back: what
        will fly."""
        return read_bundle(write_bundle(self.manifest(), path))

    def summary(self) -> dict[str, object]:
        """The `mapfly compile --json` object."""
        v = self.verification
        return {
            "drones": len(self.drones),
            "mode": str(self.mode),
            "makespan": round(self.makespan, 6),
            "duration": round(self.duration, 6),
            "uniform_duration": _round(self.uniform_duration),
            "optimal_duration": _round(self.optimal_duration),
            "margin": round(v.margin, 6),
            "localisation": str(self.localisation),
            "budget": round(self.manifest().budget().total, 6),
            "min_separation": _round(v.min_separation),
            "separation_margin_m": _round(v.separation_m),
            "min_clearance": _round(v.min_clearance),
            "max_velocity_jump": _round(v.max_jump),
            "max_accel_jump": _round(v.max_accel_jump),
            "max_tube": _round(v.max_tube),
            "max_speed": _round(v.max_speed),
            "max_accel": _round(v.max_accel),
            "pieces": [d.n_pieces for d in self.drones],
            "bytes": [len(d.data) for d in self.drones],
            "format": [d.format for d in self.drones],
            "seconds": round(self.seconds, 4),
            "timings": {k: round(t, 4) for k, t in self.timings.items()},
            "diagnostics": dataclasses.asdict(self.diagnostics),
            "contingency": None if self.contingency_check is None else
            self.contingency_check.to_json([d.name for d in self.drones]),
            "phases": [c.to_json([d.name for d in self.drones]) for c in self.phase_checks],
        }


def _round(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else round(float(x), 6)


class OptionFields(TypedDict, total=False):
    """CompileOptions' fields, as keywords of compile_schedule."""

    mode: Mode | str
    limits: Limits | None
    fastest: bool
    tube: float | None
    iterations: int
    workers: int | None
    margin: float | None
    unsafe_aborts: bool


def compile_schedule(
    schedule: Schedule, options: CompileOptions | None = None, *, progress: CompileProgress | None = None,
    **fields: Unpack[OptionFields],
) -> CompileResult:
    """Compile a schedule into verified per-drone trajectories that fit the drones' memory: how, as `options` (a
    CompileOptions) or its fields as keywords (they replace those of `options`). The schedule is checked first (a
    colliding one raises InputError).

    mode "smooth": QP smoothing in Bézier control points + shared toppra time warp; "linear": the schedule itself.
    `limits` default to the problem's, else Limits(); without a scene (free space unknown) every piece stays in a
    tube of radius `tube` (default 0.1 m) around its scheduled segment, and with a scene only if `tube` is given;
    `fastest` flies the shortest flight found (else the plan's pace where the limits allow);
    `iterations` re-fits the relative planes and re-solves; `workers` caps QP processes (None = automatic);
    `margin` (m, default the problem's) is kept beyond every envelope and obstacle radius — a schedule whose own
    motion does not keep it is refused (InfeasibleError) before any QP; the abort contingency (`compiler.contingency`)
    is planned and verified too, one not safe refused unless `unsafe_aborts`. `progress(stage, fraction)` follows the
    stages. Raises InfeasibleError naming the drone and step when nothing verifiable exists."""
    t_start = time.perf_counter()
    opts = dataclasses.replace(options or CompileOptions(), **fields)
    mode = _check(opts)
    # the schedule as its boOX file says it (whole ms): the library and `mapfly compile FILE` fly the same plan
    schedule = parse_schedule(format_schedule(schedule), schedule.problem, "<schedule>")
    pb = schedule.problem
    margin_m = pb.margin if opts.margin is None else float(opts.margin)
    if not (np.isfinite(margin_m) and 0 <= margin_m <= MAX_MARGIN):
        raise InputError(f"margin: expected metres in 0..{MAX_MARGIN:g}, got {opts.margin}")
    lim = opts.limits or pb.limits or Limits()
    tube_r = opts.tube if opts.tube is not None else (DEFAULT_TUBE if pb.scene is None else None)
    rec = Recorder(report=progress or (lambda stage, frac: None))
    grid = _grid(schedule, rec)
    timed = _timed(grid, mode, Swarm.of(pb, margin_m, tube_r), lim, opts, rec)
    t0 = time.perf_counter()
    drones = _pack_all(schedule, timed.trajectories)
    rec.timings["pack"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    ver = _verify(drones, Tube(tube_r, timed.flight, grid.seg0, grid.seg1) if tube_r is not None else None,
                  lim, pb.scene, mode is Mode.SMOOTH, margin_m)
    rec.timings["verify"] = time.perf_counter() - t0
    rec.report("verify", 1.0)
    if not ver.ok:
        _refuse(ver, drones, grid, timed.flight)
    abort_plan, abort_check, ends = _abort_plan(drones, lim, pb.scene, margin_m, opts.unsafe_aborts, rec)
    return CompileResult(
        mode=mode, drones=tuple(drones), makespan=schedule.makespan,
        duration=float(max(d.trajectory.duration for d in drones)),
        time_warp=np.stack([grid.times, timed.flight], axis=1),
        limits=lim,
        scene=pb.scene,
        tube=tube_r,
        verification=ver,
        schedule_sha256=hashlib.sha256(format_schedule(schedule).encode()).hexdigest(),
        seconds=time.perf_counter() - t_start,
        uniform_duration=timed.uniform_duration,
        optimal_duration=timed.optimal_duration,
        iterations=opts.iterations if mode is Mode.SMOOTH else 0,
        timings=rec.timings,
        diagnostics=rec.diagnostics,
        contingency=abort_plan, contingency_check=abort_check, phase_checks=ends, localisation=pb.localisation,
    )


def _abort_plan(drones: list[BundleDrone], lim: Limits, scene: Scene | None, margin_m: float, unsafe: bool,
                rec: Recorder) -> tuple[Contingency, ContingencyCheck, tuple[ContingencyCheck, ...]]:
    """The abort contingency of the verified trajectories and its check, and the take-off's and landing's
    (`_phase_checks`); refused when unsafe, unless `unsafe`."""
    t0 = time.perf_counter()
    fleet = contingency.for_bundle(drones, lim, scene, margin_m)
    plan, check = contingency.planned(fleet, [d.name for d in drones], unsafe)
    rec.timings["contingency"] = time.perf_counter() - t0
    ends = _phase_checks(drones, lim, scene, margin_m, unsafe, rec)
    rec.report("contingency", 1.0)
    return plan, check, ends


def _phase_checks(drones: list[BundleDrone], lim: Limits, scene: Scene | None, margin_m: float, unsafe: bool,
                  rec: Recorder) -> tuple[ContingencyCheck, ...]:
    """The take-off's contingency and the landing on the pads `uploader` will plan (none when it finds none: `go`
    refuses then), refused when unsafe unless `unsafe`."""
    t0 = time.perf_counter()
    pads = plan_pads(PadDrones.of(drones), scene, margin_m, scene_pads(scene))
    out = () if pads.problem is not None else phases.checked(contingency.for_bundle(drones, lim, scene, margin_m),
                                                             pads.pads, pads.landings, [d.name for d in drones],
                                                             unsafe)
    rec.timings["phases"] = time.perf_counter() - t0
    return out


def _check(opts: CompileOptions) -> Mode:
    """The options' mode, once every field is checked (InputError naming the field)."""
    if opts.mode not in set(Mode):
        raise InputError(f"mode: expected 'smooth' or 'linear', got {opts.mode!r}")
    tube, iterations, workers = opts.tube, opts.iterations, opts.workers
    if tube is not None and not (np.isfinite(tube) and tube > 0):
        raise InputError(f"tube: expected a radius > 0 in m, got {tube}")
    if not (isinstance(iterations, int) and iterations >= 0):
        raise InputError(f"iterations: expected a whole number >= 0, got {iterations!r}")
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise InputError(f"workers: expected a whole number >= 1 or None, got {workers!r}")
    return Mode(opts.mode)


def _timed(
    grid: StepGrid, mode: Mode, swarm: Swarm, lim: Limits, opts: CompileOptions, rec: Recorder
) -> Timed:
    """The flight: the schedule at a uniform pace within the limits (linear), else smoothed and timed."""
    if mode is Mode.LINEAR:
        alpha = max(1.0, linear.schedule_speed(grid) / lim.vmax)
        flight = quantise_ms(grid.times * alpha)
        return Timed(linear.linear_trajectories(grid, flight), flight)
    from compiler.smooth import smooth_trajectories

    return smooth_trajectories(grid, swarm, lim, opts, rec)


def _grid(schedule: Schedule, rec: Recorder) -> StepGrid:
    """The schedule's step grid, once the schedule is checked (a colliding one raises InputError)."""
    _validated(schedule, rec)
    t0 = time.perf_counter()
    grid = step_grid(schedule)
    rec.timings["grid"] = time.perf_counter() - t0
    rec.report("grid", 1.0)
    return grid


def _validated(schedule: Schedule, rec: Recorder) -> None:
    """Refuse a colliding schedule (InputError naming the first pair)."""
    t0 = time.perf_counter()
    check = validate(schedule)
    if not check.valid:
        c = check.collisions[0]
        names = [a.name for a in schedule.problem.agents]
        raise InputError(
            f"schedule has {len(check.collisions)} collision(s), first agents {names[c.agent_a]} and "
            f"{names[c.agent_b]} at t = {c.time:.3f} s (separation {c.separation:.3f}); compile a validated schedule"
        )
    rec.timings["validate"] = time.perf_counter() - t0


def _refuse(ver: Verification, drones: list[BundleDrone], grid: StepGrid, flight: np.ndarray) -> NoReturn:
    """Raise InfeasibleError for the first failed check (its drone and step)."""
    f = ver.failures[0]
    step = int(np.clip(np.searchsorted(flight, f.time, side="right") - 1, 0, grid.n_steps - 1))
    more = f" (and {len(ver.failures) - 1} more failed checks)" if len(ver.failures) > 1 else ""
    raise InfeasibleError(f"verification failed at t = {f.time:.3f} s: {f.what}{more}", drones[f.drone].name, step)


def _pack_all(schedule: Schedule, trajs: list[Trajectory]) -> list[BundleDrone]:
    pb = schedule.problem
    a = schedule.arrays
    out = []
    for i, (agent, traj) in enumerate(zip(pb.agents, trajs, strict=True)):
        packed = pack(traj, agent.name)
        sl = slice(a.offsets[i], a.offsets[i + 1])
        rows = np.concatenate([a.t0[sl, None], a.t1[sl, None], a.p0[sl], a.p1[sl]], axis=1).reshape(-1, 8)
        out.append(
            BundleDrone(
                name=agent.name,
                uri=agent.uri,
                body_radii=agent.body.radii,
                obstacle_radius=agent.obstacle_radius,
                start=pb.roadmap.positions[agent.start].copy(),
                goal=pb.roadmap.positions[agent.goal].copy(),
                format=packed.format,
                data=packed.data,
                trajectory=packed.trajectory,
                schedule=rows,
            )
        )
    return out


def _verify(
    drones: list[BundleDrone], tube: Tube | None, lim: Limits, scene: Scene | None, smooth: bool, margin: float
) -> Verification:
    return verify([d.trajectory for d in drones], Fleet.of(drones, margin), lim, scene, tube, smooth)
