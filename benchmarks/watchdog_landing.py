"""Benchmark (not a test): how soon the watchdog has every drone down after `mapfly go` is SIGKILLed.

Compiles maps/aviary_4_1b.yaml's four drones two vertices along its path (the uploader tests' thesis4), starts a
simulated swarm in this process, runs `mapfly go --uris …` as a child process and SIGKILLs it at a few instants
(s since the synchronised start; negative: the move to start), then measures, in the simulator's truth, the time
from the kill until every drone is below 5 cm with its motors off. Usage:
    .venv/bin/python benchmarks/watchdog_landing.py [--at -1 1 4]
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

from compiler import compile_schedule
from core.model import Problem
from formats.bundle import read_bundle
from formats.scene import load_scene
from mapf.planning import plan
from sim.server import SimSwarm, find_free_base_port
from uploader.simlink import floor_positions

ROOT = Path(__file__).resolve().parents[1]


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


def _once(bundle_dir: Path, at: float, work: Path) -> tuple[float, float]:
    """(height of the highest drone at the kill, s from the kill until all are down with motors off)."""
    bundle = read_bundle(bundle_dir)
    run_dir = work / f"run{at:+.1f}"
    with SimSwarm(positions=floor_positions(bundle), base_port=find_free_base_port(4), noise=0.0) as swarm:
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
        killed = time.monotonic()
        while time.monotonic() < killed + 30:
            snap = swarm.snapshot()
            if not any(snap.motors_on) and np.all(snap.pos[:, 2] < 0.05):
                return top, time.monotonic() - killed
            time.sleep(0.02)
    return top, float("inf")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--at", type=float, nargs="+", default=[-1.0, 1.0, 4.0])
    args = parser.parse_args()
    report = Report("watchdog_landing")
    report.line("go SIGKILLed at t (s since the synchronised start): time until every drone is down, motors off "
                "(simulator truth); the watchdog flies the abort manoeuvre (above the pads before the start, then "
                "land at 0.3 m/s)")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["MAPFLY_RUNTIME_DIR"] = tmp
        bundle_dir = _bundle(Path(tmp))
        for at in args.at:
            top, took = _once(bundle_dir, at, Path(tmp))
            report.line(f"t = {at:+5.1f} s  highest drone {top:.2f} m  all down after {took:5.2f} s")
    report.save()


if __name__ == "__main__":
    main()
