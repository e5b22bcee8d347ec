"""The library API, one call per stage: load → plan → compile → fly (or simulate) → evaluate.

    import mapfly
    problem = mapfly.load(scene="maps/aviary_3d_margin.yaml")
    planned = mapfly.plan(problem, algorithm="prioritized")  # PlanResult; planned.schedule is validated
    compiled = mapfly.compile(planned.schedule)               # CompileResult: margins, duration, bytes
    bundle = compiled.write("out/bundle")                     # Bundle: the folder as read back, what will fly
    run = mapfly.simulate(bundle)                             # RunResult (fast-forward); or mapfly.fly(bundle, …)
    metrics = mapfly.evaluate(run)

Each stage's own package has the full options; these wrappers pick the defaults a lab would. A bad argument raises
`mapfly.InputError` (a `MapflyError`, naming this API's arguments, not the CLI's flags) before any work; otherwise
each call returns the object the next stage takes: a plan that failed is a PlanResult (`.reason`), a flight refused
or failed is a RunResult (`.ok`, `.stage`, `.reason`).
"""

from __future__ import annotations

import dataclasses
import functools
import re
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, ParamSpec, TypeVar

from core.errors import InputError
from core.model import Problem, Schedule

if TYPE_CHECKING:
    from analysis.evaluate import RunMetrics
    from analysis.runs import Reference
    from compiler.pads import GivenPads
    from compiler.pipeline import CompileOptions, CompileProgress, CompileResult
    from formats.bundle import Bundle
    from mapf.planning import PlanResult
    from mapf.smtcbsr import SearchProgress
    from mapf.validate import Validation
    from uploader.crazyflies import FirmwareParam
    from uploader.flight import FlightOptions, Observer, RunResult
    from uploader.mocap import MocapStream
    from uploader.protocol import LinkFactory


class SimulatorLagWarning(UserWarning):
    """A simulated real-time flight whose simulator ran behind wall time (a busy machine); run.json has the
    figures ("sim_lag")."""



#: The CLI flags the stages' own errors name, as this API's arguments (`mapfly go --run-dir` is `run_dir=`).
_ARGUMENTS = {"--run-dir": "run_dir=", "--uris": "uris=", "--only": "only=", "--mocap": "mocap=",
              "--crazyflies": "params=", "--margin": "margin=", "--timeout": "timeout=", "--algorithm": "algorithm="}
_FLAG = re.compile("|".join(re.escape(f) for f in sorted(_ARGUMENTS, key=len, reverse=True)) + r"\b")


P = ParamSpec("P")
R = TypeVar("R")


def _api_words(call: Callable[P, R]) -> Callable[P, R]:
    """`call`, its InputErrors naming this API's arguments where the stages below name the CLI's flags."""

    @functools.wraps(call)
    def wrapped(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return call(*args, **kwargs)
        except InputError as exc:
            if not _FLAG.search(exc.reason):
                raise
            reason = _FLAG.sub(lambda m: _ARGUMENTS[m.group(0)], exc.reason)
            same = type(exc).__init__ is InputError.__init__  # a subclass with its own arguments: plain InputError
            raise (type(exc) if same else InputError)(reason, exc.file, exc.line) from None

    return wrapped


@_api_words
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


@_api_words
def load_bundle(path: str | Path) -> Bundle:
    """A bundle folder written by `mapfly compile` or `CompileResult.write`, checked as it is read."""
    from formats.bundle import read_bundle

    return read_bundle(path)


@_api_words
def validate(schedule: Schedule) -> Validation:
    """The exact collision check of a schedule (every pair of actions in closed form); `.valid`, `.collisions`."""
    from mapf.validate import validate as _validate

    return _validate(schedule)


@_api_words
def plan(problem: Problem, algorithm: str = "smtcbsr", timeout: float | None = None, margin: float | None = None,
         progress: SearchProgress | None = None) -> PlanResult:
    """Collision-free schedules (makespan-optimal with smtcbsr) keeping `margin` (default the problem's); `progress`
    gets the search's figures as it goes. With smtcbsr, a `timeout` (or Ctrl-C) returns the best plan found:
    `.optimal` False, `.lower_bound` proven and `.gap`. See `mapf.planning.plan`."""
    from mapf.planning import plan as _plan

    return _plan(problem, algorithm=algorithm, timeout=timeout, progress=progress, margin=margin)


@_api_words
def compile(schedule: Schedule, options: CompileOptions | None = None, *,
            progress: CompileProgress | None = None) -> CompileResult:
    """Verified, memory-fitting trajectories for a schedule (`options`: mode, limits, fastest, margin, …);
    `progress(stage, fraction)` follows the stages. Write the bundle with `.write(path)`."""
    from compiler.pipeline import CompileOptions, compile_schedule

    return compile_schedule(schedule, options or CompileOptions(), progress=progress)


def _bundle(bundle: Bundle | str | Path) -> Bundle:
    from formats.bundle import Bundle

    return bundle if isinstance(bundle, Bundle) else load_bundle(bundle)


@_api_words
def fly(bundle: Bundle | str | Path, uris: Sequence[str] | Mapping[str, str] | None = None, *, sim: bool = False,
        options: FlightOptions | None = None, run_dir: str | Path | None = None, observer: Observer | None = None,
        sim_noise: float | None = None, sim_localisation: str | None = None, only: Sequence[str] | None = None,
        mocap: MocapStream | None = None, pads: GivenPads | None = None,
        params: Mapping[str, Sequence[FirmwareParam]] | None = None, below_budget: bool = False) -> RunResult:
    """Upload and fly a bundle in real time on the drones at `uris` (bundle order, or a name → URI map), on a
    simulated swarm over UDP on the bundle's pads (`sim=True`), or else on the URIs the scene gave; the run folder
    holds the logs (and, simulated, the true states in truth/ and the simulator's lag in run.json, with a
    SimulatorLagWarning when it ran 0.1 s or more behind wall time); a run that flew is judged as `mapfly eval`
    judges it (`mapfly.judged`): an UNSAFE verdict makes it not ok. `observer` hears each drone's status and upload
    progress; `sim_noise` and `sim_localisation` (a preset of sim.localisation, default the system the bundle was
    compiled for) set the simulated positioning, and the error budget its margin must cover (`below_budget` flies
    it anyway, recorded in run.json).
    `only`, `mocap`, `pads` and `params` are `uploader.fly`'s: fly a subset (the others must stay clear on their
    pads), stream motion capture, take off from given pads, set firmware parameters (crazyflies.yaml's).

    Every flight, refused or flown, is one RunResult: with no Crazyradio (or a drone that does not answer) `ok` is
    False, `stage` is "preflight" and `reason` names the drones and why, once per reason ("refused before take-off:
    drones cf1, cf2: connection failed: no Crazyradio found …"); cflib's tracebacks are not printed. A bad argument
    or a changed bundle raises InputError before any link opens."""
    from mapfly.judged import judge
    from uploader import FlightOptions, map_by_bundle
    from uploader import fly as _fly

    if sim and uris is not None:
        raise InputError("expected uris or sim=True, not both")
    read = _bundle(bundle)
    system = None if not sim or sim_localisation in (None, "external") else sim_localisation

    def go(to: Sequence[str] | Mapping[str, str], **link: LinkFactory) -> RunResult:
        base = options or FlightOptions()
        flying = dataclasses.replace(base, localisation=system or base.localisation,
                                     below_budget=below_budget or base.below_budget)
        return _fly(read.path, to, flying, run_dir=run_dir, observer=observer, only=only, mocap=mocap, pads=pads,
                    params=params, **link)

    if not sim:
        if uris is not None and not isinstance(uris, Mapping) and len(uris) != len(read.drones):
            raise InputError(f"uris=: expected {len(read.drones)} URIs (one per drone of the bundle, in bundle "
                             f"order), got {len(uris)}")
        return judge(go(map_by_bundle(read) if uris is None else uris))[0]
    from mapfly.truth import record_simulation
    from uploader.options import FlightOptions as _FlightOptions
    from uploader.simlink import simulate as _simulate

    with _simulate(read, noise=sim_noise, localisation=sim_localisation, process=True) as drones:
        names = [d.name for d in read.drones]
        options = dataclasses.replace(options or _FlightOptions(), broadcasts=drones.broadcasts)
        result = go(dict(zip(names, drones.uris, strict=True)), link_factory=drones.link_factory)
        lag = drones.swarm.lag()
        if result.run_dir is not None:
            lag = record_simulation(result.run_dir, names, drones.swarm, result.started_at)
    if lag.matters:
        warnings.warn(lag.describe(), SimulatorLagWarning, stacklevel=2)
    return judge(result)[0]


@_api_words
def simulate(bundle: Bundle | str | Path, *, options: FlightOptions | None = None, run_dir: str | Path | None = None,
             localisation: str | None = None, noise: float | None = None, seed: int = 0,
             abort_at: float | None = None) -> RunResult:
    """Fly a bundle in the fast-forward simulator (no UDP, many times faster than real time) on the timeline `fly`
    flies: from the pads, take-off, move to the starts, the trajectories, landing. Writes the same run folder as
    `fly(…, sim=True)` (logs, truth/) and returns the same RunResult. `localisation` is a preset of
    sim.localisation (default the system the bundle was compiled for), `noise` its measurement σ in m (0: ideal
    drones); `abort_at` (s since the synchronised start, negative before it) aborts the flight then as Ctrl-C does
    (the bundle's contingency)."""
    from mapfly.judged import judge
    from uploader.fastflight import fly_bundle

    result, _, _ = fly_bundle(_bundle(bundle), options, run_dir=run_dir, localisation=localisation, noise=noise,
                              seed=seed, abort_at=abort_at)
    return judge(result)[0]


def _run_dir(run: RunResult | str | Path) -> str | Path:
    from uploader.flight import RunResult

    if not isinstance(run, RunResult):
        return run
    if run.run_dir is None:
        raise InputError("this run wrote no run folder (a dry run or a refused bundle): nothing to evaluate")
    return run.run_dir


@_api_words
def evaluate(run: RunResult | str | Path, reference: Reference | None = None) -> RunMetrics:
    """Tracking error, separation and clearance flown in a run (its RunResult or folder); see
    `analysis.evaluate_run` (`reference` "schedule" or "trajectory", default the bundle's mode)."""
    from analysis.runs import evaluate_run

    return evaluate_run(_run_dir(run), reference)


@_api_words
def plot(run: RunResult | str | Path, out_png: str | Path) -> Path:
    """A PNG of a run: 3D and top views, plan over flight, closest approaches, tracking error over time."""
    from analysis.show import plot_run

    return plot_run(_run_dir(run), out_png)
