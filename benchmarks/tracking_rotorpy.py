"""Tracking cross-check in an independent simulator: rotorpy's Crazyflie and SE(3) controller (not sim/).

The scenarios of benchmarks/tracking.py are planned and compiled as there. Every drone then flies alone, with
exact state feedback (no estimator, no noise, no downwash: the controller and dynamics only), at equal timing:
  linear  the schedule's constant-velocity motion through the smooth bundle's time warp (position and velocity
          set-points, no acceleration: what the firmware's linear go_to gives)
  smooth  the trajectory decoded from the bytes the compiler uploads (position to snap, yaw)
from a hover at the trajectory's start, on rotorpy's own integrator (`Multirotor.step`) at 500 Hz. The error is
the mean distance from the flown position to that reference over the flight, so smooth / linear says what the
smoothing buys in a second simulator, like with like. Writes benchmarks/results/tracking_rotorpy.txt.

    python benchmarks/tracking_rotorpy.py [--quick]     (needs the bench extra: pip install -e '.[bench]')
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import tracking  # noqa: E402
from _report import Report  # noqa: E402

from analysis.reference import ScheduleIntent, TimeWarp  # noqa: E402
from compiler.pipeline import CompileResult  # noqa: E402
from core.model import Schedule  # noqa: E402

DT = 0.002  # s: rotorpy's step, the Crazyflie's 500 Hz control loop
QUICK = ("horizontal, board", "vertical, board", "aviary 3D")


def references(result: CompileResult, dt: float) -> tuple[np.ndarray, dict[str, list[np.ndarray]]]:
    """Flight times and, per method, each drone's set-points (k, 5, 3): position to snap, from the compile (the
    smooth one decoded from the uploaded bytes: `BundleDrone.trajectory`)."""
    warp = TimeWarp(np.asarray(result.time_warp, dtype=float))
    t = np.arange(0.0, result.duration + dt / 2, dt)
    out: dict[str, list[np.ndarray]] = {"linear": [], "smooth": []}
    for d in result.drones:
        out["smooth"].append(np.stack([d.trajectory.eval(t, k)[:, :3] for k in range(5)], axis=1))
        intent = ScheduleIntent(np.asarray(d.schedule, dtype=float), warp)
        pos = intent.position(t)
        vel = (intent.position(t + 1e-5) - pos) / 1e-5  # constant between knots: the one-sided slope is exact
        lin = np.zeros((len(t), 5, 3))
        lin[:, 0], lin[:, 1] = pos, vel
        out["linear"].append(lin)
    return t, out


def fly_one(setpoints: np.ndarray, dt: float) -> float:
    """Fly one drone through rotorpy along set-points (k, 5, 3) from a hover at the first; mean error, m."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    hover = np.sqrt(quad_params["mass"] * 9.81 / (4 * quad_params["k_eta"]))
    state = {"x": setpoints[0, 0].copy(), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3),
             "wind": np.zeros(3), "rotor_speeds": np.full(4, hover)}
    vehicle, control = Multirotor(quad_params, state), SE3Control(quad_params)
    error = np.empty(len(setpoints))
    for k, sp in enumerate(setpoints):
        error[k] = np.linalg.norm(state["x"] - sp[0])
        flat = {"x": sp[0], "x_dot": sp[1], "x_ddot": sp[2], "x_dddot": sp[3], "x_ddddot": sp[4],
                "yaw": 0.0, "yaw_dot": 0.0, "yaw_ddot": 0.0}
        state = vehicle.step(state, control.update(k * dt, state, flat), dt)
    return float(error.mean())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help=f"only {', '.join(QUICK)}")
    args = parser.parse_args(argv)
    report = Report("tracking_rotorpy")
    report.line("rotorpy Crazyflie + SE3Control, exact state, no noise, 500 Hz; equal timing (the smooth bundle's "
                "time warp); mean error m over the flight")
    report.line(f"{'scenario':<22} {'drones':>6} {'flight s':>8} {'linear':>7} {'smooth':>7} {'smooth/linear':>13}")
    started = time.perf_counter()
    boarded: dict[str, Schedule] = {}
    with ProcessPoolExecutor(2) as pool:
        for s in tracking.SCENARIOS:
            if args.quick and s.name not in QUICK:
                continue
            pb = tracking.load(s)
            if not s.board and s.scene in boarded:
                schedule = Schedule(pb, boarded[s.scene].plans)
            else:
                schedule = boarded[s.scene] = tracking.plan(pb, s.algorithm)
            smooth = tracking.compile_modes(schedule)["smooth"]
            if isinstance(smooth, str):
                report.line(f"{s.name:<22} {smooth}")
                continue
            t, refs = references(smooth, DT)
            mean = {m: float(np.mean(list(pool.map(fly_one, refs[m], [DT] * len(refs[m]))))) for m in refs}
            report.line(f"{s.name:<22} {len(refs['smooth']):>6} {t[-1]:>8.1f} {mean['linear']:>7.4f} "
                        f"{mean['smooth']:>7.4f} {mean['smooth'] / mean['linear']:>13.2f}")
    report.line(f"run time {time.perf_counter() - started:.0f} s (load average {os.getloadavg()[0]:.1f})")
    report.save()
    return 0


if __name__ == "__main__":
    sys.exit(main())
