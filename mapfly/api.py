"""The library API, one call per stage: load → plan → compile → fly (or simulate) → evaluate.

    import mapfly
    problem = mapfly.load(scene="maps/aviary_3d.yaml")
    result = mapfly.plan(problem)                       # PlanResult; result.schedule is validated
    bundle = mapfly.compile(result.schedule, "out/bundle")
    run = mapfly.fly(bundle, sim=True)                  # or uris=[...], or the scene's URIs: fly(bundle)
    metrics = mapfly.evaluate(run.run_dir)

Each stage's own package has the full options; these wrappers pick the defaults a lab would.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from core.errors import InputError
from core.model import Problem, Schedule

if TYPE_CHECKING:
    from analysis.evaluate import RunMetrics
    from mapf.planning import PlanResult
    from sim.fastforward import FlownStates
    from uploader.flight import FlightOptions, RunResult

#: Seconds the fast-forward flight spends on take-off and on settling at the start, before the trajectory starts.
TAKEOFF_S = 2.0
SETTLE_S = 1.5


def load(scene: str | Path | None = None, *, map_path: str | Path | None = None,
         agents_path: str | Path | None = None) -> Problem:
    """A problem from a YAML scene, or from a boOX `.mapR` + `.kruR` pair."""
    if scene is not None and map_path is None and agents_path is None:
        from formats.scene import load_scene

        return load_scene(scene)
    if scene is None and map_path is not None and agents_path is not None:
        from formats.boox import load_problem

        return load_problem(map_path, agents_path)
    raise InputError("expected either scene=, or both map_path= and agents_path=")


def plan(problem: Problem, algorithm: str = "smtcbsr", timeout: float | None = None,
         margin: float | None = None) -> PlanResult:
    """Collision-free schedules (makespan-optimal with smtcbsr) keeping `margin` (default the problem's); see
    `mapf.planning.plan`."""
    from mapf.planning import plan as _plan

    return _plan(problem, algorithm=algorithm, timeout=timeout, margin=margin)


def compile(schedule: Schedule, out: str | Path, mode: str = "smooth", **options: Any) -> Path:
    """Compile a schedule into verified trajectories and write the bundle folder `out`; returns its path.

    `options` go to `compiler.compile_schedule` (limits, fastest, tube, iterations, workers, margin)."""
    from compiler import compile_schedule

    return compile_schedule(schedule, mode=mode, **options).write(out)


def fly(bundle_dir: str | Path, uris: Sequence[str] | Mapping[str, str] | None = None, *, sim: bool = False,
        options: FlightOptions | None = None, run_dir: str | Path | None = None,
        sim_noise: float | None = None, sim_localisation: str | None = None) -> RunResult:
    """Upload and fly a bundle on the drones at `uris` (bundle order, or a name → URI map), on a simulated swarm
    started at the bundle's start positions (`sim=True`), or else on the URIs the scene gave; the run folder holds
    the logs (and, simulated, the true states in truth/). `sim_noise` and `sim_localisation` (a preset of
    sim.localisation) set the simulated positioning system."""
    from uploader import fly as _fly
    from uploader import map_by_bundle, read_bundle

    if sim and uris is not None:
        raise InputError("expected uris or sim=True, not both")
    bundle = read_bundle(bundle_dir)
    if not sim:
        return _fly(bundle_dir, map_by_bundle(bundle) if uris is None else uris, options, run_dir=run_dir)
    from mapfly.truth import write_truth
    from uploader.simlink import simulate as _simulate

    with _simulate(bundle, noise=sim_noise, localisation=sim_localisation) as drones:
        names = [d.name for d in bundle.drones]
        result = _fly(bundle_dir, dict(zip(names, drones.uris, strict=True)), options, run_dir=run_dir)
        if result.run_dir is not None:
            write_truth(result.run_dir, names, drones.swarm.truth(), result.started_at)
        return result


def simulate(bundle_dir: str | Path, noise: float | None = None, seed: int = 0) -> tuple[FlownStates, float]:
    """Fly a bundle in the fast-forward simulator (no UDP): take off below each start, start every trajectory at
    once, hold, land. `noise` is the localisation's measurement σ in m (default: the simulator's; 0 = ideal
    drones). Returns the flown states and the moment (s) the trajectories started."""
    import numpy as np

    from sim.commands import DefineTrajectory, GoTo, Land, StartTrajectory, Takeoff, TrajectoryKind
    from sim.fastforward import fly as _ff
    from uploader import read_bundle

    bundle = read_bundle(bundle_dir)
    starts = np.array([d.start for d in bundle.drones], dtype=float).reshape(-1, 3)
    t_start = TAKEOFF_S + SETTLE_S + 0.5
    t_land = t_start + float(bundle.duration) + 1.0
    plan = []
    for d, p in zip(bundle.drones, starts, strict=True):
        kind = TrajectoryKind.COMPRESSED if d.format == "compressed" else TrajectoryKind.POLY4D
        plan.append([
            Takeoff(0.0, height=float(p[2]), duration=TAKEOFF_S),
            GoTo(TAKEOFF_S, *map(float, p), yaw=0.0, duration=SETTLE_S),
            DefineTrajectory(0.0, trajectory_id=1, offset=0, n_pieces=d.n_pieces, kind=kind, data=d.data),
            StartTrajectory(t_start, trajectory_id=1),
            Land(t_land, height=0.0, duration=TAKEOFF_S),
        ])
    floor = starts * np.array([1.0, 1.0, 0.0])
    return _ff(plan, floor, noise=noise, seed=seed), t_start


def evaluate(run_dir: str | Path, reference: str | None = None) -> RunMetrics:
    """Tracking error, separation and clearance flown in a run folder; see `analysis.evaluate_run`."""
    from analysis.runs import evaluate_run

    return evaluate_run(run_dir, reference)  # type: ignore[arg-type]
