"""The library API end to end on the thesis scenario: load → plan → validate → compile → simulate → evaluate."""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

import mapfly
from analysis.runs import load_run
from compiler.pipeline import CompileOptions, CompileResult, OptionFields
from core.errors import InputError
from formats.boox import write_schedule
from formats.bundle import Bundle
from mapfly.cli import main
from uploader.ascent import with_bundle_limits
from uploader.fastflight import fly_bundle
from uploader.flight import FlightOptions, RunResult

MAPS = Path(__file__).resolve().parents[2] / "maps"


@pytest.fixture(scope="module")
def compiled() -> CompileResult:
    planned = mapfly.plan(mapfly.load(scene=MAPS / "aviary_4_1b.yaml"))
    assert planned.solved and planned.optimal
    assert mapfly.validate(planned.schedule).valid
    stages: list[str] = []
    result = mapfly.compile(planned.schedule, progress=lambda stage, done: stages.append(stage))
    assert "verify" in stages  # the progress callback follows the stages
    return result


def test_compile_returns_what_it_computed_and_writes_the_bundle_it_describes(compiled: CompileResult,
                                                                             tmp_path: Path) -> None:
    assert compiled.margins.min_separation is not None and compiled.margins.min_separation >= 1.0
    assert compiled.n_bytes == sum(len(d.data) for d in compiled.drones) > 0
    bundle = compiled.write(tmp_path / "bundle")
    assert isinstance(bundle, Bundle) and bundle.path == tmp_path / "bundle"
    assert bundle.manifest.margins == compiled.margins and bundle.duration == pytest.approx(compiled.duration)
    assert mapfly.load_bundle(bundle.path).sha256 == bundle.sha256
    raw = json.loads((bundle.path / "manifest.json").read_text())
    assert raw["margins"]["min_separation"] == compiled.margins.min_separation


def test_simulate_returns_a_run_that_evaluate_and_plot_take(compiled: CompileResult, tmp_path: Path) -> None:
    bundle = compiled.write(tmp_path / "bundle")
    run = mapfly.simulate(bundle, run_dir=tmp_path / "run", noise=0.0)
    assert isinstance(run, RunResult) and run.ok and run.stage == "done"
    metrics = mapfly.evaluate(run)
    assert metrics.min_separation >= 0.99 and metrics.tracking.avg < 0.02  # ideal drones on their trajectories
    assert mapfly.plot(run, tmp_path / "run.png").is_file()
    loaded = load_run(tmp_path / "run")  # the run folder `fly` writes: run.json, bundle copy, logs, truth
    assert [f.name for f in loaded.truth] == [d.name for d in bundle.drones]
    assert json.loads((tmp_path / "run" / "run.json").read_text())["outcome"] == "ok"


def test_the_fast_forward_flight_keeps_flights_timeline_and_lands(compiled: CompileResult, tmp_path: Path) -> None:
    bundle = compiled.write(tmp_path / "bundle")
    options = with_bundle_limits(FlightOptions(), bundle)  # the take-off timed within the bundle's limits
    result, flown, plan = fly_bundle(bundle, options, run_dir=tmp_path / "run", noise=0.0)
    starts = np.array([d.start for d in bundle.drones])
    t_up = options.climb_time(float(starts[:, 2].max()))  # from the floor: the pads of this scene are below starts
    assert plan.t0 == pytest.approx(t_up + options.settle + options.move_time(0.0) + options.settle)
    during = (flown.t >= plan.t0) & (flown.t <= plan.t0 + bundle.duration)
    for i, d in enumerate(bundle.drones):
        intended = d.trajectory.eval(flown.t[during] - plan.t0)[:, :3]
        error = np.linalg.norm(flown.pos[i, during] - intended, axis=1)
        assert error.mean() < 0.02, f"drone {d.name} strays {error.mean():.3f} m on average"
    # after the landing every drone is back on the floor, motors off, and the run says so
    assert np.all(flown.pos[:, -1, 2] < 0.05) and not flown.motors_on[:, -1].any() and result.ok


def test_compile_options_are_compile_schedules_keywords() -> None:
    keywords = set(OptionFields.__optional_keys__ | OptionFields.__required_keys__)
    assert {f.name for f in fields(CompileOptions)} == keywords


def test_bad_compile_options_are_the_projects_errors(compiled: CompileResult) -> None:
    planned = mapfly.plan(mapfly.load(scene=MAPS / "aviary_4_1b.yaml"))
    with pytest.raises(InputError, match="mode"):
        mapfly.compile(planned.schedule, CompileOptions(mode="fast"))
    with pytest.raises(InputError, match="margin"):
        mapfly.compile(planned.schedule, CompileOptions(margin=-1.0))


def test_boox_pair_loads_like_the_scene() -> None:
    pair = mapfly.load(map_path=MAPS / "aviary_4_1b.mapR", agents_path=MAPS / "thesis_4_1b.kruR")
    scene = mapfly.load(scene=MAPS / "aviary_4_1b.yaml")
    assert np.allclose(pair.start_positions(), scene.start_positions())
    assert np.allclose(pair.goal_positions(), scene.goal_positions())


@pytest.mark.parametrize("kwargs", [{}, {"scene": "a.yaml", "map_path": "m.mapR"}, {"map_path": "m.mapR"}])
def test_load_needs_a_scene_or_a_boox_pair(kwargs: dict[str, str]) -> None:
    with pytest.raises(InputError):
        mapfly.load(**kwargs)


def test_fly_refuses_two_drone_sources_and_a_bundle_without_uris(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not both"):
        mapfly.fly(tmp_path, ["udp://127.0.0.1:1"], sim=True)
    problem = mapfly.load(map_path=MAPS / "aviary_4_1b.mapR", agents_path=MAPS / "thesis_4_1b.kruR")  # no URIs
    bundle = mapfly.compile(mapfly.plan(problem).schedule, CompileOptions(mode="linear")).write(tmp_path / "bundle")
    with pytest.raises(InputError, match="drone 1 has no URI in the bundle"):
        mapfly.fly(bundle)


def test_fly_passes_the_uploaders_subset_through(compiled: CompileResult, tmp_path: Path) -> None:
    """`only` reaches uploader.fly, which refuses an unknown drone before anything connects (dead URIs)."""
    bundle = compiled.write(tmp_path / "bundle")
    with pytest.raises(InputError, match="only=: no drone '9' in the bundle"):  # the API's argument
        mapfly.fly(bundle, ["udp://127.0.0.1:9", "udp://127.0.0.1:10"], only=["9"], run_dir=tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_evaluate_refuses_a_run_without_a_folder() -> None:
    with pytest.raises(InputError, match="no run folder"):
        mapfly.evaluate(RunResult(ok=False, stage="preflight", reason="refused", drones=()))


@pytest.mark.slow
def test_the_api_and_the_cli_fly_the_same_dense_plan(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """aviary_3d_8's SMT-CBS^R plan compiled in memory (exact times) and from its 1 ms-rounded schedule file through
    `mapfly compile` flies the same within 1 % (once 54.6 s against 29.8 s on a lab plan)."""
    planned = mapfly.plan(mapfly.load(scene=MAPS / "aviary_3d_8.yaml"))
    api = mapfly.compile(planned.schedule)
    write_schedule(planned.schedule, tmp_path / "plan.schedule")
    capsys.readouterr()
    assert main(["compile", "--scene", str(MAPS / "aviary_3d_8.yaml"), str(tmp_path / "plan.schedule"),
                 "-o", str(tmp_path / "b"), "--json"]) == 0
    cli = json.loads(capsys.readouterr().out)["duration"]
    assert cli == pytest.approx(api.duration, rel=0.01)
