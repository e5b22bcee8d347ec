"""When `go` dies or two `go` want the same drones: a `go` subprocess flies a simulated swarm over cflib/UDP."""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from analysis.metrics import min_separation
from formats.bundle import read_bundle
from formats.scene import load_scene
from mapfly import exitcodes
from mapfly.cli import main
from sim.server import SimSwarm, find_free_base_port
from uploader import abortsteps, contingency
from uploader.landnow import send_now
from uploader.locks import UriLocks
from uploader.simlink import floor_positions
from uploader.watchdog import Watchdog, WatchPlan, schedule

pytestmark = pytest.mark.realtime

ROOT = Path(__file__).resolve().parents[2]


def _go(bundle: Path, uris: list[str], run_dir: Path) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "mapfly", "go", str(bundle), "--uris", *uris, "--json", "--run-dir", str(run_dir),
           "--below-budget"]  # aviary_margin keeps its scene's 3 cm, below motion capture's budget
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


def _wait_trajectory(proc: subprocess.Popen[str], log: Path, at: float) -> None:
    """Until `log` has a row `at` s into the trajectories."""
    deadline = time.monotonic() + 60
    while not (log.exists() and (rows := log.read_text().splitlines()[1:]) and float(rows[-1].split(",")[0]) > at):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)


def test_a_go_killed_mid_flight_is_landed_by_its_watchdog_which_holds_the_locks_meanwhile(bundles, tmp_path) -> None:
    """SIGKILL `go` 1 s into the trajectories: within a few seconds every simulated drone is down with its motors
    off (in truth, not by any report), the drones stay locked while the watchdog lands them, and are free after."""
    bundle = read_bundle(bundles["thesis4"])
    with SimSwarm(positions=floor_positions(bundle), base_port=find_free_base_port(4), noise=0.0) as swarm:
        uris = list(swarm.uris)
        proc = _go(bundles["thesis4"], uris, tmp_path / "run")
        try:
            _wait_trajectory(proc, tmp_path / "run" / "1.csv", 1.0)
            assert swarm.snapshot().pos[:, 2].min() > 0.5
            proc.kill()
            proc.wait(5)
            killed = time.monotonic()
            held, taken_meanwhile = UriLocks.acquire(uris)
            held.release()
            while time.monotonic() < killed + 10:
                snap = swarm.snapshot()
                if not any(snap.motors_on) and np.all(snap.pos[:, 2] < 0.05):
                    break
                time.sleep(0.05)
            down_after = time.monotonic() - killed
        finally:
            proc.kill()
        assert not any(snap.motors_on) and np.all(snap.pos[:, 2] < 0.05), snap.pos
    assert down_after < 6.0
    assert sorted(taken_meanwhile) == sorted(uris)  # the watchdog held the locks while it landed the drones
    assert "landing" in (tmp_path / "run" / "watchdog.log").read_text()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:  # freed once the watchdog is done
        held, taken = UriLocks.acquire(uris)
        held.release()
        if not taken:
            break
        time.sleep(0.1)
    assert not taken


def test_a_go_killed_where_straight_down_is_unsafe_is_landed_on_the_verified_contingency(aviary_margin,
                                                                                         tmp_path) -> None:
    """SIGKILL `go` 3.9 s into maps/aviary_3d_margin.yaml's trajectories, drone 2 right above drone 1 (issue 21:
    straight down they end 0.1 m apart): in truth, from the kill to motors off, every pair stays apart (1.0 =
    touching), no obstacle sphere enters a box, and every drone ends down with its motors off."""
    scene = load_scene(ROOT / "maps" / "aviary_3d_margin.yaml")
    path = aviary_margin.path
    bundle = read_bundle(path)
    assert bundle.manifest.contingency is not None
    with SimSwarm(positions=floor_positions(bundle), base_port=find_free_base_port(len(bundle.drones)),
                  noise=0.0) as swarm:
        proc = _go(path, list(swarm.uris), tmp_path / "run")
        try:
            _wait_trajectory(proc, tmp_path / "run" / "1.csv", 3.9)
            proc.kill()
            proc.wait(5)
            killed = time.time()
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and (any((snap := swarm.snapshot()).motors_on)
                                                     or np.any(snap.pos[:, 2] > 0.05)):
                time.sleep(0.1)
            truth = swarm.truth()
        finally:
            proc.kill()
    assert not any(snap.motors_on) and np.all(snap.pos[:, 2] < 0.05), snap.pos
    after = truth.unix >= killed
    pos = truth.pos[:, after]
    separation = min_separation(truth.unix[after], pos, np.array([d.body_radii for d in bundle.drones]))
    assert separation.value >= 1.0, separation
    sc = scene.scene
    inside = np.maximum(np.maximum(sc.obstacle_lo - pos[..., None, :], pos[..., None, :] - sc.obstacle_hi), 0.0)
    gap = np.linalg.norm(inside, axis=-1).min() - max(d.obstacle_radius for d in bundle.drones)
    assert gap >= 0.0, gap
    assert "contingency of instant" in (tmp_path / "run" / "watchdog.log").read_text()


def test_a_second_go_is_refused_the_drones_a_first_go_is_flying(bundles, tmp_path, capsys) -> None:
    """While one `go` flies, a second one on the same URIs is refused before any link opens (exit 6, naming the
    other's pid); the first flight is unaffected (Ctrl-C then lands it), and its locks are free once it exits."""
    bundle = read_bundle(bundles["thesis4"])
    with SimSwarm(positions=floor_positions(bundle), base_port=find_free_base_port(4), noise=0.0) as swarm:
        uris = list(swarm.uris)
        proc = _go(bundles["thesis4"], uris, tmp_path / "first")
        try:
            _wait_trajectory(proc, tmp_path / "first" / "1.csv", 0.0)
            code = main(["go", str(bundles["thesis4"]), "--uris", *uris, "--json", "--run-dir",
                         str(tmp_path / "second")])
            proc.send_signal(signal.SIGINT)
            out, _ = proc.communicate(timeout=60)
        finally:
            proc.kill()
    second = json.loads(capsys.readouterr().out)
    assert code == exitcodes.PREFLIGHT_FAILED
    assert f"another mapfly go (pid {proc.pid}) is flying this drone" in second["reason"]
    assert proc.returncode == exitcodes.INTERRUPTED
    first = json.loads(out)
    assert [d["outcome"] for d in first["drones"]] == ["interrupted"] * 4 and first["not_confirmed_down"] == []
    held, taken = UriLocks.acquire(uris)
    held.release()
    assert not taken


def test_a_flight_that_hands_over_gets_only_the_drones_not_known_down_landed(tmp_path) -> None:
    """The watchdog process told that drone 1 is down (the flight confirmed it) and then left: it lands drones 2
    and 3, and sends nothing to drone 1 (here still hovering, so a land would show)."""
    with SimSwarm(3, base_port=find_free_base_port(3), noise=0.0) as swarm:
        uris = list(swarm.uris)
        assert all(why is None for why in send_now(uris, lambda hl: hl.takeoff(0.8, 1.0, group_mask=0)).values())
        time.sleep(1.5)
        assert np.all(swarm.snapshot().pos[:, 2] > 0.7)
        watchdog = Watchdog(tmp_path / "watchdog.log")
        pads = tuple((float(p[0]), float(p[1]), 0.0) for p in swarm.snapshot().pos)
        watchdog.arm(WatchPlan(tuple(uris), pads, (0.8,) * 3, 1.0, 1.0, flying=True))
        watchdog.hand_over([uris[0]])
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(swarm.snapshot().motors_on[1:]):
            time.sleep(0.05)
        snap = swarm.snapshot()
    assert np.all(snap.pos[1:, 2] < 0.05) and not any(snap.motors_on[1:])
    assert snap.pos[0, 2] > 0.7 and snap.motors_on[0]


def test_the_watch_plan_crosses_the_pipe_whole_and_a_hand_over_keeps_each_drones_own_manoeuvre(aviary_margin) -> None:
    """The plan the watchdog receives as JSON is the plan sent (the contingency table included), and the drones
    left after a hand-over keep their own hold points and spots (the flight's abort flies the same:
    `uploader.contingency.moves` and `uploader.abortsteps.table_moves` give the same go_to)."""
    c = aviary_margin.manifest.contingency
    assert c is not None
    n = c.hold.shape[1]
    sent = WatchPlan(tuple(f"udp://127.0.0.1:{9000 + i}" for i in range(n)), ((0.0, 0.0, 0.0),) * n, (1.0,) * n,
                     1.0, 2.0, True, contingency.table(c), 123.5, (123.501,) * n, 7, 2.0, (123.511,) * n, None)
    got = WatchPlan.from_json(json.loads(json.dumps(asdict(sent))))
    assert got == sent
    k = 21
    assert got.contingency is not None
    assert abortsteps.table_moves(got.contingency, k, 2.0) == contingency.moves(c, k, 2.0)
    kept = got.only([2, 0])
    assert kept.uris == (sent.uris[2], sent.uris[0]) and kept.contingency is not None
    assert abortsteps.table_moves(kept.contingency, k)[0].target == tuple(c.hold[k, 2])


def test_a_go_killed_during_its_own_abort_has_the_rest_of_that_abort_flown(aviary_margin) -> None:
    """Killed while its abort flies instant k (told to the watchdog), the watchdog sends only what is left of k:
    not the instant of the moment it notices (its hold points are on trajectories the drones have left), and not
    the go_to already sent (each would restart a verified polynomial late)."""
    c = aviary_margin.manifest.contingency
    assert c is not None
    n = c.hold.shape[1]
    t0, k = 100.0, int(np.flatnonzero(c.move[:-1] > 0)[0])  # an instant with a move above the spots
    plan = WatchPlan(tuple(str(i) for i in range(n)), ((0.0, 0.0, 0.0),) * n, (1.0,) * n, 1.0, 2.0, True,
                     contingency.table(c), t0, (t0 + 0.002,) * n)
    noticed = t0 + float(c.times[k]) + 0.1  # braking: the moves above the spots still to come
    fresh = schedule(plan, plan.contingency, t0, noticed)  # nothing told: the instant of the moment
    assert fresh.k == k + 1 and len(fresh.due) == len(contingency.moves(c, k + 1))
    rest = schedule(dataclasses.replace(plan, instant=k), plan.contingency, t0, noticed)
    moves_k = contingency.moves(c, k)
    assert rest.k == k and [m for _, m in rest.due] == [m for m in moves_k if m.what != "braking"] != []
    assert rest.land_at == pytest.approx(t0 + 0.002 + contingency.SEND_AFTER + contingency.landing_at(c, k))
    assert rest.land == c.land[k]


def test_a_go_killed_while_landing_has_its_drones_landed_where_they_are(aviary_margin, tmp_path) -> None:
    """Told the flight's landing began (the drones above their spots), the watchdog lands them where they are,
    not the contingency's last instant (which would fly them back up to its hold points)."""
    c = aviary_margin.manifest.contingency
    assert c is not None
    with SimSwarm(2, base_port=find_free_base_port(2), noise=0.0) as swarm:
        uris = list(swarm.uris)
        assert all(why is None for why in send_now(uris, lambda hl: hl.takeoff(0.8, 1.0, group_mask=0)).values())
        time.sleep(1.5)
        above = swarm.snapshot().pos.copy()
        pads = tuple((float(p[0]), float(p[1]), 0.0) for p in above)
        watchdog = Watchdog(tmp_path / "watchdog.log")
        watchdog.arm(WatchPlan(tuple(uris), pads, (0.8,) * 2, 1.0, 1.0, contingency=contingency.table(c.only([0, 1]))))
        watchdog.flying(time.monotonic() - 60.0)  # the trajectories are over
        watchdog.landing(time.monotonic(), 1.0)
        watchdog.hand_over([])
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(swarm.snapshot().motors_on):
            time.sleep(0.05)
        snap = swarm.snapshot()
    assert np.all(snap.pos[:, 2] < 0.05) and not any(snap.motors_on)
    assert np.linalg.norm(snap.pos[:, :2] - above[:, :2], axis=1).max() < 0.05, (snap.pos, above)
