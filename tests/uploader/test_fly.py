"""End to end against the simulator over cflib/UDP: whole flights, a drone silenced mid-flight, refusals."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from compiler import compile_schedule
from core.bodies import separation_radii
from core.errors import UsageError
from core.trajectory import Trajectory
from formats.bundle import read_bundle
from formats.scene import load_scene
from mapf.planning import plan
from mapfly import exitcodes
from mapfly.cli import main
from sim.faults import Faults
from sim.server import SimSwarm, find_free_base_port
from uploader import Flight, FlightOptions, PreflightError, fly
from uploader.runlog import RunFolder
from uploader.simlink import simulate

pytestmark = pytest.mark.realtime

ROOT = Path(__file__).resolve().parents[2]

#: Fast take-off and landing keep each flight short; the trajectory part is flown as compiled.
QUICK = FlightOptions(takeoff_speed=0.8, land_speed=0.8, settle=0.3, log_rate=50, reach_time=1.0)


def _log(path: Path) -> np.ndarray:
    """A run's CSV log as an array (k, 7); also checks the header and that t increases."""
    lines = path.read_text().splitlines()
    assert lines[0] == "t,x,y,z,vx,vy,vz"
    data = np.array([ln.split(",") for ln in lines[1:]], dtype=float)
    assert np.all(np.diff(data[:, 0]) > 0)
    return data


def _tracking_errors(run_dir: Path, bundle_dir: Path) -> dict[str, float]:
    """Per drone the mean distance (m) between the logged estimate and the bundle trajectory while flying it."""
    bundle = read_bundle(bundle_dir)
    out = {}
    for d in bundle.drones:
        log = _log(run_dir / f"{d.name}.csv")
        during = (log[:, 0] >= 0) & (log[:, 0] <= bundle.duration)
        assert during.sum() > 0.9 * 50 * bundle.duration  # the log kept up with 50 Hz
        planned = d.trajectory.eval(log[during, 0])[:, :3]
        out[d.name] = float(np.linalg.norm(log[during, 1:4] - planned, axis=1).mean())
    return out


def _check_ok_run(run_dir: Path, bundle_dir: Path, n: int) -> dict:
    meta = json.loads((run_dir / "run.json").read_text())
    assert meta["outcome"] == "ok" and meta["reason"] is None
    assert meta["bundle_sha256"] == read_bundle(bundle_dir).sha256
    assert [d["outcome"] for d in meta["drones"]] == ["ok"] * n
    assert (run_dir / "bundle" / "manifest.json").read_bytes() == (bundle_dir / "manifest.json").read_bytes()
    errors = _tracking_errors(run_dir, bundle_dir)
    assert max(errors.values()) < 0.05, errors
    for d in meta["drones"]:
        assert _log(run_dir / d["log"])[-1, 3] < 0.1  # landed
    return meta


def test_cli_flies_the_thesis_scenario_with_4_drones(bundles, tmp_path, capsys) -> None:
    run_dir = tmp_path / "run"
    code = main(["go", str(bundles["thesis4"]), "--sim", "--sim-noise", "0", "--json", "--run-dir", str(run_dir)])
    out = json.loads(capsys.readouterr().out)
    assert code == exitcodes.OK
    assert out["ok"] is True and out["run_dir"] == str(run_dir)
    assert [d["name"] for d in out["drones"]] == ["1", "2", "3", "4"]
    assert all(d["outcome"] == "ok" and d["uri"].startswith("udp://") for d in out["drones"])
    assert 0 <= out["start_skew_ms"] < 10
    meta = _check_ok_run(run_dir, bundles["thesis4"], 4)
    assert meta["skew_source"] == out["skew_source"] == "drone" and meta["start_skew_ms"] == out["start_skew_ms"]
    # one verdict: go's is the one `mapfly eval` gives the run folder (on the truth), and run.json keeps it
    assert out["verdict"]["safe"] and out["verdict"]["judged"] == "truth"
    assert main(["eval", str(run_dir), "--json"]) == exitcodes.OK
    assert json.loads(capsys.readouterr().out)["runs"][0]["verdict"] == out["verdict"] == meta["verdict"]


@pytest.mark.parametrize("name", ["thesis8", "aviary8", "aviary4"])
def test_fly_follows_the_bundle_and_starts_in_sync(name, bundles, tmp_path) -> None:
    """Noise-free flights track the bundle to < 5 cm and start within 10 ms. The 4-drone 3D mission also has its
    first drone placed 0.3 m off its start and flies it there (--goto-start)."""
    bundle = read_bundle(bundles[name])
    assert {d.format for d in bundle.drones} == {"compressed" if name == "thesis8" else "poly4d"}
    faults, options = Faults(), QUICK
    if name == "aviary4":
        faults, options = Faults(start_offset={0: (-0.3, 0.0, 0.0)}), dataclasses.replace(QUICK, goto_start=True)
    with simulate(bundle, noise=0.0, faults=faults) as sim:
        result = fly(bundles[name], sim.uris, dataclasses.replace(options, below_budget=name != "thesis8"),
                     run_dir=tmp_path / "run")  # aviary8 and aviary4 keep no margin
    assert result.ok, result.reason
    assert result.skew_source == "drone" and result.start_skew_ms is not None and result.start_skew_ms < 10.0
    _check_ok_run(tmp_path / "run", bundles[name], len(bundle.drones))


def test_a_simulator_running_late_neither_jumps_the_drones_clocks_nor_aborts(bundles, tmp_path) -> None:
    """The simulator held up 0.35 s by the first tick after the trajectories start, then every second (a loaded
    machine; it used to skip its clock ahead after 0.25 s): the drones' data arrive late but stamped at their own
    instants, so their starts are confirmed by their clocks (past the 0.2 s deadline in wall time) and the flight
    is judged against the plan at those instants; it flies to the end, the true states one tick apart, the logs
    unbroken."""
    bundle = read_bundle(bundles["thesis4"])
    with simulate(bundle, noise=0.0) as sim:
        swarm, tick, held = sim.swarm.swarm, sim.swarm.swarm.tick, [-1]

        def late_tick() -> None:
            if held[0] < 0 and any(p.trajectory_started >= 0 for p in swarm.planners):
                held[0] = swarm.ticks  # the first tick after the start arrived
                time.sleep(0.35)
            elif held[0] >= 0 and swarm.ticks > held[0] + 30 and swarm.ticks % 100 == 0:
                time.sleep(0.35)
            tick()

        swarm.tick = late_tick  # type: ignore[method-assign]
        # a second's settle: the sequence's own waits absorb what lag this machine adds to the test's
        result = fly(bundles["thesis4"], sim.uris, dataclasses.replace(QUICK, settle=1.0), run_dir=tmp_path / "run")
        lag, truth = sim.swarm.lag(), sim.swarm.truth()
    assert result.ok, result.reason
    assert np.allclose(np.diff(truth.unix), swarm.period, atol=1e-6)  # the simulated clock never skipped
    assert held[0] >= 0 and lag.worst > 0.3 and lag.behind > 1.0  # it did run late, repeatedly
    assert result.start_skew_ms is not None and result.start_skew_ms < 10.0
    for d in bundle.drones:  # (the sequence's waits for late data may start the trajectories late: no 5 cm check)
        log = _log(tmp_path / "run" / f"{d.name}.csv")
        assert np.max(np.diff(log[:, 0])) < 0.03 and log[-1, 3] < 0.1  # 50 Hz by the drone's clock; landed


def test_a_drone_silenced_mid_flight_lands_the_others(bundles, tmp_path, capsys) -> None:
    """Drone 2 goes silent 2-3 s into its trajectory (and flies on): the others land, every log is intact; drone
    2 is not confirmed down (exit 8), with where and when it was last seen."""
    bundle = read_bundle(bundles["thesis4"])
    run_dir = tmp_path / "run"
    silence: dict[int, float] = {}  # drone 2 goes silent 2 s after its trajectory starts, however long the preflight
    with simulate(bundle, noise=0.0, faults=Faults(silence=silence)) as sim:
        planner = sim.swarm.swarm.planners[1]

        def silence_after_start() -> None:
            while planner.trajectory_started < 0 and not sim.swarm.wait(0.01):
                pass
            silence[1] = planner.trajectory_started + 2.0

        watcher = threading.Thread(target=silence_after_start, daemon=True)
        watcher.start()
        code = main(["go", str(bundles["thesis4"]), "--uris", *sim.uris, "--json", "--run-dir", str(run_dir),
                     "--reach-time", "1"])
    out = json.loads(capsys.readouterr().out)
    assert code == exitcodes.NOT_DOWN
    assert out["ok"] is False and out["not_confirmed_down"] == ["2"]
    assert "drone 2" in out["reason"] and "dropped out" in out["reason"]
    outcomes = {d["name"]: d["outcome"] for d in out["drones"]}
    assert outcomes == {"1": "landed early", "2": "not confirmed down", "3": "landed early", "4": "landed early"}
    assert out["drones"][1]["ending"].startswith("not confirmed down (last seen at z = ")
    assert all(out["drones"][i]["ending"].startswith("landed (z = ") for i in (0, 2, 3))
    meta = json.loads((run_dir / "run.json").read_text())
    assert meta["outcome"] == "failed" and meta["stage"] == "flight"
    assert 0 < meta["aborted_at"] < bundle.duration  # eval judges the flight up to here
    logs = {d["name"]: _log(run_dir / d["log"]) for d in meta["drones"]}
    silent_end = logs["2"][-1, 0]
    assert 0 < silent_end < bundle.duration  # it flew part of its trajectory, then its log stops
    for name in ("1", "3", "4"):
        log = logs[name]
        assert log[-1, 0] > silent_end + 1.0 and log[-1, 3] < 0.1  # logged on through the landing, down


def test_far_from_start_and_low_battery_are_refused_before_take_off(bundles, tmp_path, capsys) -> None:
    bundle = read_bundle(bundles["thesis4"])
    faults = Faults(start_offset={2: (0.6, 0.0, 0.0)}, vbat={3: 3.5})
    with simulate(bundle, noise=0.0, faults=faults) as sim:
        code = main(["go", str(bundles["thesis4"]), "--uris", *sim.uris, "--run-dir", str(tmp_path / "run")])
        assert not any(sim.swarm.snapshot().motors_on)
        assert not any(any(m) for m in sim.swarm.swarm.memories)  # nothing uploaded either
    captured = capsys.readouterr()
    assert code == exitcodes.PREFLIGHT_FAILED
    assert "drone 3" in captured.out and "from its start" in captured.out
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["stage"] == "preflight" and [d["outcome"] for d in meta["drones"]] == ["refused"] * 4
    assert meta["reason"] == ("refused before take-off: drone 3: 0.60 m from its start (1.00, 1.60, 0.00) vs "
                              "(0.40, 1.60, ·), tolerance 0.25 m; place it there or pass --goto-start; "
                              "drone 4: battery 3.50 V below 3.80 V")
    assert [d["reason"].startswith("passed its own checks") for d in meta["drones"]] == [True, True, False, False]


def test_unreachable_uri_is_refused_with_one_line(bundles, tmp_path, capsys) -> None:
    bundle = read_bundle(bundles["thesis4"])
    with simulate(bundle, noise=0.0) as sim:
        dead = f"udp://127.0.0.1:{sim.swarm.base_port + 10}"
        uris = [*sim.uris[:3], dead]
        code = main(["go", str(bundles["thesis4"]), "--uris", *uris, "--json", "--run-dir", str(tmp_path / "r")])
    out = json.loads(capsys.readouterr().out)
    assert code == exitcodes.PREFLIGHT_FAILED
    assert out["reason"].count("\n") == 0 and "drone 4" in out["reason"] and dead in out["reason"]
    assert [d["outcome"] for d in out["drones"]] == ["refused"] * 4


def test_oversize_trajectory_is_refused_before_upload(bundles) -> None:
    """A trajectory larger than the drone's 4096-byte memory never reaches it (the compiler refuses to write such
    a bundle, so it is built here from a real one)."""
    bundle = read_bundle(bundles["thesis4"])
    d0 = bundle.drones[0]
    long = Trajectory(np.repeat(d0.trajectory.coeffs[:1], 32, axis=0), np.full(32, 0.5))
    big = dataclasses.replace(d0, data=long.poly4d_bytes(), trajectory=long)
    manifest = dataclasses.replace(bundle.manifest, drones=(big, *bundle.drones[1:]))
    oversize = dataclasses.replace(bundle, manifest=manifest)
    with simulate(bundle, noise=0.0) as sim, Flight(oversize, sim.uris, QUICK) as flight:
        flight.connect()
        with pytest.raises(PreflightError, match="drone 1: trajectory of 4224 bytes does not fit") as info:
            flight.preflight()
        assert set(info.value.reasons) == {"1"}
        assert not any(sim.swarm.swarm.memories[0])  # nothing was written


def test_oversize_bundle_on_the_command_line_is_one_line(bundles, tmp_path, capsys) -> None:
    folder = tmp_path / "big"
    folder.mkdir()
    for f in bundles["thesis4"].iterdir():
        (folder / f.name).write_bytes(f.read_bytes())
    manifest = json.loads((folder / "manifest.json").read_text())
    first = manifest["drones"][0]
    (folder / first["bin"]).write_bytes(bytes(132 * 32))
    first["bytes"], first["pieces"] = 132 * 32, 32
    (folder / "manifest.json").write_text(json.dumps(manifest))
    code = main(["go", str(folder), "--sim", "--run-dir", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert code == exitcodes.BAD_INPUT
    assert len(err.splitlines()) == 1 and "4224 bytes" in err
    assert not (tmp_path / "run").exists()


def test_crazyflies_yaml_maps_by_name_in_a_dry_run(bundles, tmp_path, capsys) -> None:
    """Robots listed in reverse order in crazyflies.yaml: each drone's trajectory still lands on its own robot."""
    bundle = read_bundle(bundles["thesis4"])
    with simulate(bundle, noise=0.0) as sim:
        robots = "".join(f"  cf{d.name}:\n    enabled: true\n    uri: {uri}\n"
                         for d, uri in reversed(list(zip(bundle.drones, sim.uris, strict=True))))
        (tmp_path / "crazyflies.yaml").write_text("robots:\n" + robots)
        code = main(["go", str(bundles["thesis4"]), "--crazyflies", str(tmp_path / "crazyflies.yaml"), "--dry-run",
                     "--json", "--run-dir", str(tmp_path / "run")])
        for i, d in enumerate(bundle.drones):
            assert bytes(sim.swarm.swarm.memories[i][: len(d.data)]) == d.data
    out = json.loads(capsys.readouterr().out)
    assert code == exitcodes.OK and out["ok"] and out["start_skew_ms"] is None
    assert [d["uri"] for d in out["drones"]] == list(sim.uris)


def test_dry_run_uploads_and_verifies_without_taking_off(bundles, tmp_path) -> None:
    bundle = read_bundle(bundles["aviary4"])
    with simulate(bundle, noise=0.02) as sim:
        result = fly(bundles["aviary4"], sim.uris, dataclasses.replace(QUICK, dry_run=True, below_budget=True),
                     run_dir=tmp_path / "r")
        assert not any(sim.swarm.snapshot().motors_on)
        for i, d in enumerate(bundle.drones):
            assert bytes(sim.swarm.swarm.memories[i][: len(d.data)]) == d.data
    assert result.ok and result.stage == "done"
    assert [d.outcome for d in result.drones] == ["dry-run"] * 4
    assert result.start_skew_ms is None


def test_hover_on_fault_holds_the_others_then_lands_them(bundles, tmp_path) -> None:
    bundle = read_bundle(bundles["thesis4"])
    options = dataclasses.replace(QUICK, on_fault="hover", hover_time=1.5)
    with simulate(bundle, noise=0.0, faults=Faults(silence={1: 7.5})) as sim:
        result = fly(bundles["thesis4"], sim.uris, options, run_dir=tmp_path / "run")
    assert not result.ok and result.stage == "flight"
    assert [d.outcome for d in result.drones] == ["landed early", "not confirmed down", "landed early",
                                                  "landed early"]
    silent_end = _log(tmp_path / "run" / "2.csv")[-1, 0]
    for name in ("1", "3", "4"):
        log = _log(tmp_path / "run" / f"{name}.csv")
        held = (log[:, 0] > silent_end + 0.7) & (log[:, 0] < silent_end + 0.5 + 1.5)
        assert held.sum() > 30 and np.all(log[held, 3] > 0.9)  # held at flight height (1 m) ...
        assert log[-1, 3] < 0.1  # ... then landed


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_a_signal_in_flight_lands_every_drone(sig, bundles, tmp_path) -> None:
    """SIGTERM, SIGHUP (the terminal closed), and SIGINT to a `go` started as a shell's background job (SIGINT
    ignored, as `cmd &` leaves it): each takes the abort path, every drone lands, exit 130."""
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "mapfly", "go", str(bundles["thesis4"]), "--sim", "--sim-noise", "0", "--json",
           "--run-dir", str(run_dir)]

    def background_job() -> None:  # what a non-interactive shell does for `cmd &`
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    # its own process group, as a shell's job: a closed terminal sends SIGHUP to the whole job (the simulator's
    # process too, which must fly on while `go` lands the drones)
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            preexec_fn=background_job if sig == signal.SIGINT else None, process_group=0)
    try:
        deadline = time.monotonic() + 30
        while not (run_dir / "1.csv").exists():  # the logs open at take-off
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        time.sleep(2.0)  # 2 s into the take-off (its climb kept within the bundle's 0.5 m/s: 4.4 s to 1 m)
        if sig == signal.SIGHUP:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        out, _ = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == exitcodes.INTERRUPTED
    assert json.loads(out)["ok"] is False
    meta = json.loads((run_dir / "run.json").read_text())
    assert meta["stage"] == "interrupted" and [d["outcome"] for d in meta["drones"]] == ["interrupted"] * 4
    assert all(d["ending"].startswith("landed (z = ") for d in meta["drones"]) and meta["not_confirmed_down"] == []
    for d in meta["drones"]:
        log = _log(run_dir / d["log"])
        assert log[:, 3].max() > 0.3 and log[-1, 3] < 0.1  # it was up, and it came down


def test_steps_out_of_order_are_refused(bundles) -> None:
    bundle = read_bundle(bundles["thesis4"])
    with Flight(bundle, [f"udp://127.0.0.1:{9 + i}" for i in range(4)], QUICK) as flight:
        with pytest.raises(UsageError, match="before the preflight has passed"):
            flight.upload()
        with pytest.raises(UsageError, match="only after the preflight and a verified upload"):
            flight.takeoff()


def test_a_lost_start_packet_is_caught_and_everybody_lands(bundles, tmp_path) -> None:
    """The simulator drops drone 3's start: it is named within 0.2 s (plus a watch period and the machine's
    lag) and every drone lands instead of it hovering in the others' paths."""
    bundle = read_bundle(bundles["thesis4"])
    with simulate(bundle, noise=0.0, faults=Faults(lose_start=frozenset({2}))) as sim:
        result = fly(bundles["thesis4"], sim.uris, QUICK, run_dir=tmp_path / "run")
        assert not any(sim.swarm.snapshot().motors_on)
    assert not result.ok and result.stage == "flight"
    assert [d.outcome for d in result.drones] == ["landed early", "landed early", "failed", "landed early"]
    assert result.drones[2].reason is not None and result.drones[2].reason.startswith("start lost")
    assert result.aborted_at is not None and 0 < result.aborted_at < 0.35
    for d in result.drones:
        log = _log(tmp_path / "run" / f"{d.name}.csv")
        assert log[:, 3].max() > 0.3 and log[-1, 3] < 0.1


def test_an_exception_inside_the_flight_lands_the_simulated_drones(bundles, tmp_path) -> None:
    """A lab script's bug after take-off, over cflib: both drones come down on a landing profile (never a fall
    with the motors cut in the air) and the links close after."""
    bundle = read_bundle(bundles["thesis4"])
    run = RunFolder.create(tmp_path / "run", bundles["thesis4"])
    with simulate(bundle, noise=0.0) as sim:
        flight = Flight(bundle, sim.uris, QUICK, run=run)
        with pytest.raises(RuntimeError, match="bug"), flight:
            flight.connect()
            flight.preflight()
            flight.upload()
            flight.takeoff()
            raise RuntimeError("a bug after take-off")
        snap = sim.swarm.snapshot()
        assert not any(snap.motors_on) and np.all(snap.pos[:, 2] < 0.05)
    for d in bundle.drones:
        log = _log(tmp_path / "run" / f"{d.name}.csv")
        assert log[:, 3].max() > 0.5 and log[-1, 3] < 0.1
        top = int(np.argmax(log[:, 3]))
        near_floor = top + int(np.argmax(log[top:, 3] < 0.1))
        assert log[near_floor, 6] > -1.0  # slowing at the end of a landing: a drop from 1 m passes 0.1 m at 4 m/s


STACKED = """name: stacked
arena: {lo: [0, 0, 0], hi: [1.8, 1.8, 2.0]}
roadmap:
  lattice: {spacing: 0.3, connectivity: 26}
limits: {vmax: 1.0, amax: 2.0}
defaults: {speed: 0.4, body: crazyflie, obstacle_radius: 0.15, margin: 0.0}
agents:
  - {name: "1", start: [0.45, 0.45, 0.55], goal: [1.35, 0.45, 0.55]}
  - {name: "2", start: [0.45, 0.45, 1.45], goal: [1.35, 1.35, 1.45]}
"""


def _stacked_bundle(tmp_path: Path) -> Path:
    (tmp_path / "stacked.yaml").write_text(STACKED)
    result = plan(load_scene(tmp_path / "stacked.yaml"))
    assert result.schedule is not None
    return compile_schedule(result.schedule, mode="linear").write(tmp_path / "bundle").path


TWO_LAYERS = """name: two_layers
arena: {lo: [0, 0, 0], hi: [1.8, 1.8, 2.0]}
roadmap:
  lattice: {spacing: 0.3, connectivity: 26}
limits: {vmax: 1.0, amax: 2.0}
defaults: {speed: 0.4, body: crazyflie, obstacle_radius: 0.15, margin: 0.03}
agents:
  - {name: "1", start: [0.6, 0.6, 0.55], goal: [1.2, 1.2, 0.55]}
  - {name: "2", start: [0.6, 0.6, 1.45], goal: [1.2, 1.2, 1.45]}
"""


def test_a_two_layer_formation_flies_apart_from_motors_on_to_off(tmp_path) -> None:
    """Starts stacked at one x, y (as maps/hall_3d.yaml has) and goals in two layers, compiled with the 3 cm
    margin, flown through cflib over UDP: the upper drone stands on a pad beside, climbs, moves to its start, and
    at the end moves to above a free spot before both descend. Judged on the truth from motors on to motors off
    (`mapfly eval`'s rule), no pair comes within its envelope grown by the margin."""
    from analysis.verdict import judge_run
    from mapfly.truth import write_truth

    (tmp_path / "two_layers.yaml").write_text(TWO_LAYERS)
    result = plan(load_scene(tmp_path / "two_layers.yaml"))
    assert result.schedule is not None
    bundle = compile_schedule(result.schedule, mode="smooth").write(tmp_path / "bundle")
    folder = bundle.path
    assert bundle.manifest.margins.margin == 0.03
    with simulate(bundle, noise=0.0) as sim:
        pads = sim.swarm.snapshot().pos
        flown = fly(folder, sim.uris, dataclasses.replace(QUICK, below_budget=True), run_dir=tmp_path / "run")
        truth = sim.swarm.truth()
    assert flown.ok, flown.reason
    write_truth(tmp_path / "run", [d.name for d in bundle.drones], truth, flown.started_at)
    assert np.allclose(pads[0], [0.6, 0.6, 0.0]) and not np.allclose(pads[1, :2], [0.6, 0.6])
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    landings = np.array([d["landing"] for d in meta["drones"]])
    assert np.allclose(landings[0], [1.2, 1.2, 0.0]) and not np.allclose(landings[1, :2], [1.2, 1.2])
    assert list(meta["timeline"]) == ["take-off", "move to start", "trajectory", "move to the landing spots",
                                      "landing", "down"]
    judged = judge_run(tmp_path / "run")
    assert judged.verdict.safe and judged.truth is not None, judged.verdict.lines()
    logs = [_log(tmp_path / "run" / "truth" / f"{d.name}.csv") for d in bundle.drones]
    t = np.arange(max(log[0, 0] for log in logs), min(log[-1, 0] for log in logs), 0.01)
    pos = [np.column_stack([np.interp(t, log[:, 0], log[:, k]) for k in (1, 2, 3)]) for log in logs]
    assert t[0] < meta["timeline"]["take-off"] and t[-1] > meta["timeline"]["down"]  # motors on to motors off
    assert pos[1][:, 2].max() > 1.3 and pos[0][-1, 2] < 0.1 and pos[1][-1, 2] < 0.1  # up, then down
    grown = separation_radii(np.array(bundle.drones[0].body_radii), np.array(bundle.drones[1].body_radii)) + 0.03
    assert np.linalg.norm((pos[0] - pos[1]) / grown, axis=1).min() >= 1.0


def test_drones_placed_on_one_spot_are_refused_before_any_motor_spins(tmp_path, capsys) -> None:
    """Both drones stand on one floor spot and --goto-start would take them off from there: exit 6, the pair
    named, nothing uploaded, no motor on."""
    folder = _stacked_bundle(tmp_path)
    with SimSwarm(positions=np.array([[0.45, 0.45, 0.0]] * 2), base_port=find_free_base_port(2), noise=0.0) as sim:
        code = main(["go", str(folder), "--uris", *sim.uris, "--goto-start", "--json", "--run-dir",
                     str(tmp_path / "run"), "--below-budget"])  # margin 0: the pads' check is what is tested
        assert not any(sim.snapshot().motors_on)
        assert not any(any(m) for m in sim.swarm.memories)
    out = json.loads(capsys.readouterr().out)
    assert code == exitcodes.PREFLIGHT_FAILED
    assert "take-off not safe by the estimates: they put drones 1 and 2" in out["reason"]
    assert [d["outcome"] for d in out["drones"]] == ["refused", "refused"]
