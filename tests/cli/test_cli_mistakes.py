"""The mistakes a new lab made on main (issue 15), one test each: no traceback, no hang, one line naming the option
or file:line, the documented exit code, and a JSON error object with --json."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from _cli_helpers import MAPS, SCHEDULE, THESIS, one_line, run

from mapfly import exitcodes

ROOT = Path(__file__).resolve().parents[2]
needs_proc = pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux /proc (nothing can be made there)")


def _mapfly(*argv: str, **kwargs: object) -> subprocess.Popen[str]:
    """`python -m mapfly argv…` in a fresh process, SIGINT delivered as on a terminal (not ignored)."""
    return subprocess.Popen([sys.executable, "-m", "mapfly", *argv], cwd=ROOT, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL), **kwargs)  # type: ignore


def _scene(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(text)
    return path


def test_sim_negative_drones_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = run(capsys, "sim", "--drones", "-3")
    assert rc == exitcodes.BAD_INPUT
    one_line(err, "--drones: expected 1..", "got -3")


@needs_proc
def test_compile_into_proc_is_one_line_before_compiling(capsys: pytest.CaptureFixture[str],
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    def never(*args: object, **kwargs: object) -> None:
        raise AssertionError("compiled although the bundle cannot be written")

    monkeypatch.setattr("compiler.compile_schedule", never)
    rc, _, err = run(capsys, "compile", *THESIS, SCHEDULE, "-o", "/proc/b", "--mode", "linear")
    assert rc == exitcodes.BAD_INPUT
    one_line(err, "mapfly compile: /proc/b: cannot write in /proc")


def test_compile_refuses_to_replace_a_folder_that_is_not_a_bundle(capsys: pytest.CaptureFixture[str],
                                                                  tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    rc, _, err = run(capsys, "compile", *THESIS, SCHEDULE, "-o", str(tmp_path), "--mode", "linear")
    assert rc == exitcodes.BAD_INPUT
    one_line(err, str(tmp_path), "has no manifest.json")
    assert (tmp_path / "notes.txt").read_text() == "mine"


@needs_proc
def test_plot_into_proc_is_one_line(capsys: pytest.CaptureFixture[str], bundle: Path) -> None:
    rc, _, err = run(capsys, "plot", str(bundle), "-o", "/proc/x.png")
    assert rc == exitcodes.BAD_INPUT
    one_line(err, "mapfly plot: /proc/x.png: cannot write in /proc")


def test_eval_into_a_closed_pipe_exits_quietly(run_dir: Path) -> None:
    proc = _mapfly("eval", str(run_dir), "--json", stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None
    proc.stdout.close()  # the reader went away, as `| head` does
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == exitcodes.PIPE_CLOSED, err
    assert err == ""


def test_ctrl_c_during_plan_exits_130_in_one_line(tmp_path: Path) -> None:
    """Ctrl-C 4 s into planning the dense margin scene, which SMT-CBS^R does not prove optimal within a minute:
    every stage gives way in one line with exit 130 — before a plan exists nothing is written; during the search
    the prioritized incumbent is written with its proven lower bound (anytime)."""
    out = tmp_path / "a.schedule"
    proc = _mapfly("plan", "--scene", str(MAPS / "aviary_3d_8_margin.yaml"), "-o", str(out),
                   stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    time.sleep(4.0)  # loading, building diagrams or inside a SAT call (a busy machine may still be loading)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == exitcodes.INTERRUPTED, err
    if out.exists():
        one_line(err, "mapfly plan: solved in", "(interrupted)", "(proven), gap ")
        assert "Makespan bounds" in out.read_text()
    else:
        one_line(err, "mapfly plan: interrupted")


def test_a_long_sat_call_gives_way_to_ctrl_c() -> None:
    """SAT calls are short (bounded conflicts), so Ctrl-C is a KeyboardInterrupt within a second even when the
    formula (11 pigeons, 10 holes) would keep CaDiCaL busy for minutes."""
    from pysat.examples.genhard import PHP
    from pysat.solvers import Solver

    from mapf.smtcbsr import _Deadline

    ticks: list[float] = []

    def tick() -> None:  # Ctrl-C once the solver has reported progress (a loaded machine is slow to get there)
        if not ticks:
            threading.Timer(0.1, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
        ticks.append(time.monotonic())

    with Solver(name="cadical195", bootstrap_with=PHP(10).clauses) as solver:
        with pytest.raises(KeyboardInterrupt):
            _Deadline(None, tick).solve(solver)
        assert time.monotonic() - ticks[0] < 5.0
    assert ticks  # progress was reported between the calls


def test_two_agents_swapping_on_a_path_are_proven_unsolvable(capsys: pytest.CaptureFixture[str],
                                                             tmp_path: Path) -> None:
    scene = _scene(tmp_path, "roadmap:\n  vertices: [[0, 0, 1], [1, 0, 1], [2, 0, 1], [3, 0, 1]]\n"
                   "  edges: [[0, 1], [1, 2], [2, 3]]\nagents:\n  - {name: a, start: 0, goal: 3}\n"
                   "  - {name: b, start: 3, goal: 0}\n")
    t0 = time.monotonic()
    rc, out, _ = run(capsys, "plan", "--scene", str(scene), "-o", str(tmp_path / "p.schedule"), "--json")
    assert time.monotonic() - t0 < 5.0
    assert rc == exitcodes.UNSOLVABLE
    rec = json.loads(out)
    assert rec["status"] == "unsolvable" and "must pass each other on a path" in rec["reason"]


def test_plan_shows_a_heartbeat_when_not_on_a_terminal(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("mapfly.commands.plan.PROGRESS_AFTER", 0.0)
    monkeypatch.setattr("mapfly.commands.plan.HEARTBEAT", 0.0)
    rc, _, err = run(capsys, "plan", "--scene", str(MAPS / "aviary_3d.yaml"), "-o", str(tmp_path / "p.schedule"))
    assert rc == exitcodes.OK
    assert "mapfly plan: still planning after" in err and "bound" in err


@pytest.mark.parametrize(("argv", "named"), [
    (["plan", *THESIS, "-o", "{tmp}/p.schedule", "--timeout", "nan"], "--timeout"),
    (["plan", *THESIS, "-o", "{tmp}/p.schedule", "--algorithm", "fastest"], "--algorithm"),
    (["validate", "--scene", "{tmp}/missing.yaml", SCHEDULE], "missing.yaml"),
])
def test_json_prints_an_error_object_on_bad_input(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                  argv: list[str], named: str) -> None:
    rc, out, err = run(capsys, *(a.format(tmp=tmp_path) for a in argv), "--json")
    assert rc == exitcodes.BAD_INPUT
    one_line(err, named)
    rec = json.loads(out)
    assert rec["ok"] is False and rec["exit_code"] == 2 and named in rec["error"]


@pytest.mark.parametrize(("spacing", "arena"), [("0.0001", "[4, 3, 2.5]"), ("0.3", "[1e6, 3, 2.5]"),
                                                 ("0.3", "[1.0e+6, 1.0e+6, 1.0e+6]")])
def test_a_huge_lattice_is_refused_with_its_size_before_building(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                                 spacing: str, arena: str) -> None:
    scene = _scene(tmp_path, f"arena: {{size: {arena}}}\nroadmap:\n  lattice: {{spacing: {spacing}}}\n"
                   "agents:\n  - {start: 0, goal: 1}\n")
    t0 = time.monotonic()
    rc, _, err = run(capsys, "plan", "--scene", str(scene), "-o", str(tmp_path / "p.schedule"))
    assert time.monotonic() - t0 < 5.0
    assert rc == exitcodes.BAD_INPUT
    one_line(err, f"{scene}:3: lattice: about", "vertices", "choose a larger spacing")


def test_an_astronomic_arena_is_refused_on_its_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    scene = _scene(tmp_path, "arena: {size: [1e300, 3, 2.5]}\nroadmap:\n  lattice: {spacing: 0.3}\n"
                   "agents:\n  - {start: 0, goal: 1}\n")
    rc, _, err = run(capsys, "plan", "--scene", str(scene), "-o", str(tmp_path / "p.schedule"))
    assert rc == exitcodes.BAD_INPUT
    one_line(err, f"{scene}:1: arena size: expected a positive number of at most 1e+06")


def test_a_large_lattice_is_built_with_a_warning_naming_its_size(capsys: pytest.CaptureFixture[str],
                                                                 tmp_path: Path) -> None:
    scene = _scene(tmp_path, "arena: {size: [4, 3, 2.5]}\nroadmap:\n  lattice: {spacing: 0.07, connectivity: 6}\n"
                   "agents:\n  - {start: [0.22, 0.175, 0.165], goal: [0.29, 0.175, 0.165]}\n")
    rc, _, err = run(capsys, "validate", "--scene", str(scene), str(tmp_path / "none.schedule"))
    assert rc == exitcodes.BAD_INPUT  # the schedule is missing: the lattice was built first
    assert "mapfly validate: warning: lattice: about" in err and "vertices" in err


@pytest.mark.parametrize("speed", ["50", "1000", "1e5", "1e30", "0", "-1", "1e-9"])
def test_absurd_agent_speeds_are_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path, speed: str) -> None:
    scene = _scene(tmp_path, f"name: x\nroadmap: {{mapR: {MAPS / 'aviary_4_1b.mapR'}}}\nagents:\n"
                   f"  - {{name: '1', start: 0, goal: 7, speed: {speed}}}\n  - {{name: '2', start: 1, goal: 6}}\n")
    rc, _, err = run(capsys, "plan", "--scene", str(scene), "-o", str(tmp_path / "p.schedule"))
    assert rc == exitcodes.BAD_INPUT
    one_line(err, f"{scene}:4:", "speed")


def test_a_speed_above_vmax_is_planned_with_a_warning(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    scene = _scene(tmp_path, f"name: x\nroadmap: {{mapR: {MAPS / 'aviary_4_1b.mapR'}}}\nlimits: {{vmax: 1e0}}\n"
                   "agents:\n  - {name: '1', start: 0, goal: 7, speed: 2e0}\n  - {name: '2', start: 1, goal: 6}\n")
    rc, _, err = run(capsys, "plan", "--scene", str(scene), "-o", str(tmp_path / "p.schedule"))
    assert rc == exitcodes.OK
    assert f"mapfly plan: warning: {scene}:5: agent 1 speed 2 m/s is above vmax 1 m/s" in err


def test_yaml_exponent_without_a_dot_is_a_number(tmp_path: Path) -> None:
    from formats.scene import load_scene

    scene = _scene(tmp_path, f"roadmap: {{mapR: {MAPS / 'aviary_4_1b.mapR'}}}\nlimits: {{vmax: 2e0, amax: 3E+0}}\n"
                   "agents:\n  - {start: 0, goal: 7, speed: 5e-1}\n")
    problem = load_scene(scene)
    assert problem.limits is not None and (problem.limits.vmax, problem.limits.amax) == (2.0, 3.0)
    assert problem.agents[0].speed == 0.5
    quoted = _scene(tmp_path, f"roadmap: {{mapR: {MAPS / 'aviary_4_1b.mapR'}}}\nlimits: {{vmax: '2e0'}}\n"
                    "agents:\n  - {start: 0, goal: 7}\n")
    with pytest.raises(Exception, match=r":2: limits vmax: expected a positive number"):
        load_scene(quoted)  # a quoted string stays a string


def test_sim_names_the_port_that_is_busy(capsys: pytest.CaptureFixture[str]) -> None:
    import socket

    from sim.server import find_free_base_port

    base = find_free_base_port(3)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", base + 1))
        rc, _, err = run(capsys, "sim", "--drones", "3", "--port", str(base))
    assert rc == exitcodes.BAD_INPUT
    one_line(err, f"cannot bind UDP port {base + 1}", "choose another --port")


def test_sim_places_drones_below_a_bundles_starts_and_names_faults_like_go(
        capsys: pytest.CaptureFixture[str], bundle: Path) -> None:
    from sim.server import find_free_base_port

    proc = _mapfly("sim", "--bundle", str(bundle), "--json", "--port", str(find_free_base_port(2)),
                   "--vbat", "2@3.5", stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert proc.stdout is not None
        rec = json.loads(proc.stdout.readline())
        assert rec["names"] == ["1", "2"] and len(rec["uris"]) == 2
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=20)
    assert proc.returncode == exitcodes.OK
    rc, _, err = run(capsys, "sim", "--bundle", str(bundle), "--vbat", "0@3.5")
    assert rc == exitcodes.BAD_INPUT
    one_line(err, "--vbat '0@3.5': no drone named '0' (drones: 1, 2)")


def test_sim_bundle_positions_are_the_floor_below_the_starts(bundle: Path) -> None:
    import argparse

    from formats.bundle import read_bundle
    from mapfly.commands.sim import _positions

    args = argparse.Namespace(bundle=str(bundle), scene=None, positions=None, drones=None, localisation=None)
    positions, names, localisation = _positions(args)
    starts = [d.start for d in read_bundle(bundle).drones]
    assert names == ["1", "2"]
    assert localisation == read_bundle(bundle).manifest.localisation  # the system the bundle was compiled for
    assert positions.tolist() == [[s[0], s[1], 0.0] for s in starts]


def test_a_start_inside_a_box_names_the_box(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    scene = _scene(tmp_path, "arena: {size: [3, 3, 2]}\nobstacles: [{lo: [1, 1, 0], hi: [2, 2, 2]}]\n"
                   "roadmap:\n  lattice: {spacing: 0.5}\nagents:\n  - {start: [1.5, 1.5, 0.5], goal: 3}\n")
    rc, _, err = run(capsys, "plan", "--scene", str(scene), "-o", str(tmp_path / "p.schedule"))
    assert rc == exitcodes.BAD_INPUT
    one_line(err, f"{scene}:6: agent 1 start: [1.5, 1.5, 0.5] is inside obstacle 1 ([1.0, 1.0, 0.0]..[2.0, 2.0, 2.0])",
             "{near: [x, y, z]}")


def test_near_snaps_a_row_of_drones_to_free_vertices(tmp_path: Path) -> None:
    from formats.scene import load_scene
    from mapf.planning import unsolvable_reason

    rows = "\n".join(f"  - {{start: {{near: [{0.1 * k}, 0.1, 0.5]}}, goal: {{near: [2.9, {2.9 - 0.1 * k}, 1.5]}}}}"
                     for k in range(4))
    scene = _scene(tmp_path, "arena: {size: [3, 3, 2]}\nobstacles: [{lo: [1, 1, 0], hi: [2, 2, 2]}]\n"
                   f"roadmap:\n  lattice: {{spacing: 0.5}}\nagents:\n{rows}\n")
    problem = load_scene(scene)
    starts = [a.start for a in problem.agents]
    assert len(set(starts)) == 4 and len({a.goal for a in problem.agents}) == 4
    assert unsolvable_reason(problem) is None  # no two ends within the separation of their bodies
    assert problem.scene is not None
    assert (problem.scene.clearance(problem.start_positions()) >= 0.15 - 1e-9).all()


def test_go_help_names_the_simulators_default(capsys: pytest.CaptureFixture[str]) -> None:
    from mapfly.cli import main

    with pytest.raises(SystemExit):
        main(["go", "--help"])
    assert "the simulator's calibrated preset)" in " ".join(capsys.readouterr().out.split())


def test_help_quotes_agree_with_their_sources() -> None:
    from analysis.runs import DEFAULT_UNCERTAINTY
    from compiler.pipeline import DEFAULT_TUBE
    from core.model import MAX_MARGIN
    from mapf.validate import DIST_TOL
    from mapfly.commands import _defaults, validate
    from sim.localisation import DEFAULT_LOCALISATION, PRESETS
    from sim.server import DEFAULT_BASE_PORT

    quoted = (_defaults.SIM_LOCALISATIONS, _defaults.SIM_LOCALISATION, _defaults.SIM_BASE_PORT, _defaults.COMPILE_TUBE)
    assert quoted == (tuple(PRESETS), DEFAULT_LOCALISATION, DEFAULT_BASE_PORT, DEFAULT_TUBE)
    assert validate.DIST_TOL == DIST_TOL and _defaults.EVAL_UNCERTAINTY == DEFAULT_UNCERTAINTY
    assert _defaults.MAX_MARGIN == MAX_MARGIN
    from core.errorbudget import DEFAULT_POSITIONING

    assert _defaults.POSITIONING == DEFAULT_POSITIONING


def test_help_imports_no_heavy_package() -> None:
    """`mapfly --help` and every command's --help build the parser without numpy, cflib or matplotlib."""
    code = ("import sys; from mapfly.cli import build_parser; build_parser(); "
            "print(sorted(m for m in ('numpy', 'scipy', 'cflib', 'matplotlib', 'rich', 'yaml') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_eval_text_names_the_closest_pair_the_cut_and_only_printed_columns(capsys: pytest.CaptureFixture[str],
                                                                          run_dir: Path) -> None:
    meta = json.loads((run_dir / "run.json").read_text())
    (run_dir / "run.json").write_text(json.dumps({**meta, "outcome": "failed", "reason": "drone 2: battery low",
                                                  "aborted_at": 9.5}))
    rc, out, _ = run(capsys, "eval", str(run_dir))
    assert rc in (exitcodes.OK, exitcodes.INVALID)
    title = next(line for line in out.splitlines() if line.startswith(str(run_dir)))
    assert "min separation 1.06 (1, 2 at t = " in title
    assert "cut at t = 9.5 s (drone 2: battery low)" in title
    assert "hover" not in out  # no still drone: neither the column nor its legend
    legend = next(line for line in out.splitlines() if line.startswith("metres"))
    assert "acc = peak acceleration" in legend  # one line: piped output is not wrapped at 80 columns
    assert max(len(line) for line in out.splitlines()) > 80


def test_demo_replaces_its_own_earlier_run_but_nothing_else(tmp_path: Path) -> None:
    """`make demo` twice: the second demo replaces the run folder the first left, not a folder it did not write."""
    from core.errors import InputError
    from mapfly.commands.demo import _clear_previous_run

    earlier = tmp_path / "run"
    (earlier / "bundle").mkdir(parents=True)
    (earlier / "run.json").write_text("{}")
    _clear_previous_run(earlier)
    assert not earlier.exists()
    (earlier / "mine").mkdir(parents=True)
    with pytest.raises(InputError, match="not a demo run folder"):
        _clear_previous_run(earlier)
    assert (earlier / "mine").is_dir()


def test_make_clean_keeps_the_virtual_environment() -> None:
    make = shutil.which("make")
    if make is None:
        pytest.skip("no make")
    clean = subprocess.run([make, "-n", "clean"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    distclean = subprocess.run([make, "-n", "distclean"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert ".venv" not in clean and "out" in clean
    assert ".venv" in distclean
