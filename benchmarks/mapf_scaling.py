"""Planner scaling: SMT-CBS^R against boOX on empty-16-16, and both planners on 3D lattices with Crazyflie ellipsoids.

(a) MovingAI empty-16-16 as boOX sees it (8-neighbour roadmap, scenario 1, first k agents; maps/empty-16-16/):
    our makespan and wall seconds beside boOX `smtcbsR*` (its figures from the reference data README, same kind
    of 2-core machine, 60 s limit).
(b) 3D: the aviary (1.8 × 1.8 × 2 m, lattice 0.3 m) and a 10 × 10 × 3 m hall with four boxes (lattice 0.6 m),
    26-connectivity, k drones with Crazyflie downwash ellipsoids at random distinct starts and goals (seeded,
    pairwise clear), planned by SMT-CBS^R (small k) and by prioritized SIPP (all k).
Every schedule is validated exactly before it counts. Writes benchmarks/results/mapf_scaling.{md,json}.

    python benchmarks/mapf_scaling.py [--quick] [--timeout 60]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from core.bodies import separation_radii
from core.files import atomic_write_text
from core.model import Agent, Problem
from formats.boox import load_problem
from formats.scene import load_scene
from mapf.planning import plan

ROOT = Path(__file__).resolve().parents[1]
MAPS = ROOT / "maps"
RESULTS = ROOT / "benchmarks" / "results"

#: boOX smtcbsR* on empty-16-16 scenario 1 (makespan, wall s); from the project's reference data README.
BOOX = {5: (15.899, 0.008), 10: (15.899, 0.013), 15: (15.899, 0.12), 20: (15.899, 0.09), 25: (15.899, 0.24),
        30: (15.899, 3.4), 35: (15.899, 28.4)}


def random_agents(base: Problem, k: int, seed: int) -> Problem:
    """k agents like the scene's first one (speed, body), at random distinct vertices, starts and goals clear."""
    rng = np.random.default_rng(seed)
    proto = base.agents[0]
    pos = base.roadmap.positions
    c = separation_radii(proto.body.radii, proto.body.radii)

    def pick() -> list[int]:
        chosen: list[int] = []
        for v in rng.permutation(len(pos)).tolist():
            if all(np.linalg.norm((pos[v] - pos[u]) / c) >= 1.05 for u in chosen):
                chosen.append(v)
                if len(chosen) == k:
                    return chosen
        raise SystemExit(f"{base.scene.name if base.scene else 'roadmap'}: cannot place {k} clear drones")

    starts, goals = pick(), pick()
    agents = tuple(Agent(str(i + 1), s, g, proto.speed, proto.body, proto.obstacle_radius)
                   for i, (s, g) in enumerate(zip(starts, goals, strict=True)))
    return Problem(base.roadmap, agents, base.scene, base.limits)


def run_case(pb: Problem, algorithm: str, timeout: float) -> dict[str, object]:
    res = plan(pb, algorithm, timeout=timeout)
    return {"algorithm": algorithm, "status": res.status, "makespan": res.makespan, "sum_of_costs": res.sum_of_costs,
            "seconds": round(res.seconds, 3), "optimal": res.optimal}


def _fmt(x: object, digits: int = 3) -> str:
    return "—" if x is None else f"{x:.{digits}f}" if isinstance(x, float) else str(x)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer instances (a couple of minutes)")
    ap.add_argument("--timeout", type=float, default=60.0, help="per instance, s (boOX had 60)")
    ap.add_argument("--out", type=Path, default=RESULTS, help="folder for mapf_scaling.md / .json")
    args = ap.parse_args(argv)

    rows_a: list[dict[str, object]] = []
    ks = (5, 10, 20, 30) if args.quick else (5, 10, 15, 20, 25, 30, 35)
    mapr = MAPS / "empty-16-16" / "map_empty-16-16-random_n3.mapR"
    for k in ks:
        pb = load_problem(mapr, MAPS / "empty-16-16" / f"scen1_k{k}.kruR")
        for algorithm in ("smtcbsr", "prioritized"):
            row = {"k": k, **run_case(pb, algorithm, args.timeout)}
            row["boox_makespan"], row["boox_seconds"] = BOOX[k]
            rows_a.append(row)
            print(f"empty-16-16 k={k:3d} {algorithm:11s} {row['status']:8s} makespan {_fmt(row['makespan'])} "
                  f"(boOX {BOOX[k][0]:.3f})  {row['seconds']:.2f} s (boOX {BOOX[k][1]} s)", flush=True)

    rows_b: list[dict[str, object]] = []
    cases = [("aviary_3d", (8,), (8, 16)), ("hall_3d", (8, 20), (8, 20, 50, 100))] if args.quick else [
        ("aviary_3d", (8, 12), (8, 12, 16)), ("hall_3d", (8, 20), (8, 20, 50, 100, 150))]
    for scene, ks_opt, ks_all in cases:
        base = load_scene(MAPS / f"{scene}.yaml")
        for k in ks_all:
            pb = random_agents(base, k, seed=k)
            for algorithm in ("smtcbsr", "prioritized"):
                if algorithm == "smtcbsr" and k not in ks_opt:
                    continue
                row = {"scene": scene, "vertices": pb.roadmap.n_vertices, "edges": len(pb.roadmap.edges), "k": k,
                       **run_case(pb, algorithm, args.timeout)}
                rows_b.append(row)
                print(f"{scene:10s} k={k:3d} {algorithm:11s} {row['status']:8s} makespan {_fmt(row['makespan'])} "
                      f"{row['seconds']:.2f} s", flush=True)

    md = ["# mapf_scaling", "",
          f"`python benchmarks/mapf_scaling.py{' --quick' if args.quick else ''}` — timeout {args.timeout:g} s "
          "per instance, wall time of `mapf.planning.plan` (validation included); 2 shared cores.", "",
          "## (a) empty-16-16, scenario 1 (boOX's roadmap, r = 0.354, speed 1)", "",
          "| k | algorithm | status | makespan | boOX makespan | seconds | boOX seconds | sum of costs |",
          "|---|---|---|---|---|---|---|---|"]
    md += [f"| {r['k']} | {r['algorithm']} | {r['status']} | {_fmt(r['makespan'])} | {r['boox_makespan']:.3f} | "
           f"{r['seconds']:.2f} | {r['boox_seconds']} | {_fmt(r['sum_of_costs'])} |" for r in rows_a]
    md += ["", "## (b) 3D lattices, Crazyflie ellipsoids (0.12, 0.12, 0.30 m), random starts and goals", "",
           "| scene | vertices | edges | k | algorithm | status | makespan | sum of costs | seconds |",
           "|---|---|---|---|---|---|---|---|---|"]
    md += [f"| {r['scene']} | {r['vertices']} | {r['edges']} | {r['k']} | {r['algorithm']} | {r['status']} | "
           f"{_fmt(r['makespan'])} | {_fmt(r['sum_of_costs'])} | {r['seconds']:.2f} |" for r in rows_b]
    args.out.mkdir(parents=True, exist_ok=True)
    for name, text in (("mapf_scaling.md", "\n".join(md) + "\n"),
                       ("mapf_scaling.json", json.dumps({"empty_16_16": rows_a, "lattice_3d": rows_b,
                                                         "quick": args.quick, "timeout": args.timeout}, indent=1))):
        atomic_write_text(args.out / name, text)
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
