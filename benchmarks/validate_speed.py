"""How fast is exact validation? 30 agents × 30 actions on the empty-16-16 roadmap (target: well under 1 s).

Run: .venv/bin/python benchmarks/validate_speed.py [--agents 30] [--actions 30] [--repeat 5]
Prints the schedule size, the number of overlapping action pairs checked, and the best / median wall time.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
from _report import Report

from core.model import Action, Agent, Body, Problem, Schedule
from formats.boox import read_map
from formats.scene import load_scene
from mapf.lattice import lattice_roadmap
from mapf.validate import validate

ROOT = Path(__file__).resolve().parents[1]


def random_schedule(n_agents: int, n_actions: int, radius: float, seed: int = 0) -> Schedule:
    """Random walks (moves and waits) of n_actions each on the 16 × 16 8-neighbour roadmap, spheres of `radius`."""
    rng = np.random.default_rng(seed)
    rm = read_map(ROOT / "maps" / "empty-16-16" / "map_empty-16-16-random_n3.mapR")
    starts = rng.choice(rm.n_vertices, n_agents, replace=False)
    agents, plans = [], []
    for i, v in enumerate(starts.tolist()):
        t, plan, start = 0.0, [], v
        for _ in range(n_actions):
            w = int(rng.choice(sorted(rm.neighbours(v)))) if rng.random() < 0.8 else v
            dt = rm.distance(v, w) if w != v else float(rng.uniform(0.1, 1.0))
            plan.append(Action(v, w, t, t + dt))
            v, t = w, t + dt
        agents.append(Agent(str(i + 1), start, v, 1.0, Body.sphere(radius), radius))
        plans.append(tuple(plan))
    return Schedule(Problem(rm, tuple(agents)), tuple(plans))


def timed(fn, repeat: int) -> list[float]:  # type: ignore[no-untyped-def]
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main() -> None:
    report = Report("validate_speed")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--agents", type=int, default=30)
    ap.add_argument("--actions", type=int, default=30)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    for radius in (0.353553, 0.01):  # boOX's benchmark radius (random walks collide a lot), and nearly points
        schedule = random_schedule(args.agents, args.actions, radius)
        result = validate(schedule)
        times = timed(lambda s=schedule: validate(s), args.repeat)
        report.line(f"validate: {args.agents} agents x {args.actions} actions, r = {radius} m, "
                    f"{len(result.collisions)} collisions, best {min(times) * 1000:.1f} ms, "
                    f"median {statistics.median(times) * 1000:.1f} ms")
    scene = load_scene(ROOT / "maps" / "hall_3d.yaml").scene
    assert scene is not None
    rm = lattice_roadmap(scene, 0.6, 26, 0.15)
    times = timed(lambda: lattice_roadmap(scene, 0.6, 26, 0.15), args.repeat)
    report.line(f"lattice: hall_3d 0.6 m 26-connected, {rm.n_vertices} vertices, {len(rm.edges)} edges, "
                f"best {min(times) * 1000:.1f} ms, median {statistics.median(times) * 1000:.1f} ms")
    report.save()


if __name__ == "__main__":
    main()
