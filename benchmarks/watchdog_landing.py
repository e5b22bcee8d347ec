"""Benchmark (not a test): how soon the watchdog has every drone down after `mapfly go` is SIGKILLed.

Compiles maps/aviary_4_1b.yaml's four drones two vertices along its path (the uploader tests' thesis4), starts a
simulated swarm in this process, runs `mapfly go --uris …` as a child process and SIGKILLs it at a few instants
(s since the synchronised start; negative: the move to start), then measures, in the simulator's truth, the time
from the kill until every drone is below 5 cm with its motors off. Then the same in maps/aviary_3d_margin.yaml
(six drones, one passing above another: straight down is unsafe there) at --margin-at, with the true minimum
separation (1.0 = touching) and the smallest gap of an obstacle sphere to a box (m) from the kill to motors off.
Usage:
    .venv/bin/python benchmarks/watchdog_landing.py [--at -1 1 4] [--margin-at 3.9]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _report import Report

from analysis.metrics import min_separation
from compiler import compile_schedule
from core.model import Problem
from formats.bundle import read_bundle
from formats.scene import load_scene
from mapf.planning import plan
from sim.server import SimSwarm, find_free_base_port
from uploader.simlink import floor_positions

ROOT = Path(__file__).resolve().parents[1]


def _margin_bundle(folder: Path) -> Path:
    result = plan(load_scene(ROOT / "maps" / "aviary_3d_margin.yaml"), algorithm="prioritized")
    assert result.schedule is not None
    return compile_schedule(result.schedule).write(folder / "margin").path


def _bundle(folder: Path) -> Path:
    scene = load_scene(ROOT / "maps" / "aviary_4_1b.yaml")
    ring = [0, 1, 2, 5, 8, 7, 6]
    agents = tuple(dataclasses.replace(scene.agents[0], name=str(i + 1), start=ring[i], goal=ring[i + 2], uri=None)
                   for i in range(4))
    result = plan(Problem(scene.roadmap, agents, scene.scene, scene.limits))
    assert result.schedule is not None
    return compile_schedule(result.schedule, mode="linear").write(folder / "bundle").path


def _last_t(log: Path) -> float:
    rows = log.read_text().splitlines()[1:] if log.exists() else []
    return float(rows[-1].split(",")[0]) if rows else -np.inf


def _once(bundle_dir: Path, at: float, work: Path) -> tuple[float, float, float, float]:
    """(height of the highest drone at the kill, s from the kill until all are down with motors off, true min
    separation and box clearance from the kill on)."""
    bundle = read_bundle(bundle_dir)
    run_dir = work / f"run{bundle_dir.name}{at:+.1f}"
    n = len(bundle.drones)
    with SimSwarm(positions=floor_positions(bundle), base_port=find_free_base_port(n), noise=0.0) as swarm:
        cmd = [sys.executable, "-m", "mapfly", "go", str(bundle_dir), "--uris", *swarm.uris, "--json",
               "--run-dir", str(run_dir)]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 120
        while _last_t(run_dir / "1.csv") <= at:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"go ended before t = {at} s")
            time.sleep(0.02)
        top = float(swarm.snapshot().pos[:, 2].max())
        proc.kill()
        proc.wait()
        killed, killed_unix = time.monotonic(), time.time()
        took = float("inf")
        while time.monotonic() < killed + 30:
            snap = swarm.snapshot()
            if not any(snap.motors_on) and np.all(snap.pos[:, 2] < 0.05):
                took = time.monotonic() - killed
                break
            time.sleep(0.02)
        truth = swarm.truth()
    after = truth.unix >= killed_unix
    pos = truth.pos[:, after]
    separation = min_separation(truth.unix[after], pos, np.array([d.body_radii for d in bundle.drones])).value
    scene = load_scene(ROOT / "maps" / ("aviary_3d_margin.yaml" if bundle_dir.name == "margin" else "aviary_4_1b.yaml"))
    lo, hi = scene.scene.obstacle_lo, scene.scene.obstacle_hi
    inside = np.maximum(np.maximum(lo - pos[..., None, :], pos[..., None, :] - hi), 0.0)
    gap = float(np.linalg.norm(inside, axis=-1).min()) - max(d.obstacle_radius for d in bundle.drones)
    return top, took, separation, gap


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--at", type=float, nargs="+", default=[-1.0, 1.0, 4.0])
    parser.add_argument("--margin-at", type=float, nargs="*", default=[3.9])
    args = parser.parse_args()
    report = Report("watchdog_landing")
    report.line("go SIGKILLed at t (s since the synchronised start): time until every drone is down, motors off, "
                "true min separation (1 = touching) and obstacle-sphere gap to a box (m) from the kill on "
                "(simulator truth); the watchdog flies the abort manoeuvre (above the pads before the start, the "
                "bundle's verified contingency during the trajectories)")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["MAPFLY_RUNTIME_DIR"] = tmp
        runs = [(_bundle(Path(tmp)), at, "thesis4") for at in args.at]
        if args.margin_at:
            margin = _margin_bundle(Path(tmp))
            runs += [(margin, at, "aviary_3d_margin") for at in args.margin_at]
        for bundle_dir, at, name in runs:
            top, took, separation, gap = _once(bundle_dir, at, Path(tmp))
            report.line(f"{name:16s} t = {at:+5.1f} s  highest drone {top:.2f} m  all down after {took:5.2f} s  "
                        f"separation {separation:.2f}  box gap {gap:+.2f} m")
    report.save()


if __name__ == "__main__":
    main()
