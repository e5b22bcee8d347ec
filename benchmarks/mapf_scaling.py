"""Planner scaling: SMT-CBS^R against boOX on empty-16-16, and both planners on 3D lattices with Crazyflie ellipsoids.

(a) MovingAI empty-16-16 as boOX sees it (8-neighbour roadmap, scenario 1, first k agents; maps/empty-16-16/):
    our makespan and wall seconds beside boOX `smtcbsR*` (its figures from the reference data README, same kind
    of 2-core machine, 60 s limit).
(b) 3D: the aviary (1.8 × 1.8 × 2 m, lattice 0.3 m) and a 10 × 10 × 3 m hall with four boxes (lattice 0.6 m),
    26-connectivity, k drones with Crazyflie downwash ellipsoids at random distinct starts and goals (seeded,
    pairwise clear), planned by SMT-CBS^R (small k) and by prioritized SIPP (all k).
(c) The shipped scenes as they are (3 cm margin where the scene keeps one) and the 10-drone team mission:
    SMT-CBS^R as an anytime planner (prioritized plan first, then proven lower bounds) with both bounds and the
    gap at the timeout, beside prioritized's makespan.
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


#: Section (c): shipped scenes planned as a user would.
SCENES = ("aviary_3d", "aviary_3d_8", "aviary_3d_margin", "aviary_3d_8_margin", "hall_3d", "team_formation_10")


def run_case(pb: Problem, algorithm: str, timeout: float) -> dict[str, object]:
    res = plan(pb, algorithm, timeout=timeout)
    return {"algorithm": algorithm, "status": res.status, "makespan": res.makespan, "sum_of_costs": res.sum_of_costs,
            "seconds": round(res.seconds, 3), "optimal": res.optimal, "lower_bound": res.lower_bound,
            "gap": res.gap}


def _fmt(x: object, digits: int = 3) -> str:
    return "—" if x is None else f"{x:.{digits}f}" if isinstance(x, float) else str(x)


def _pct(x: object) -> str:
    return "—" if x is None else f"{100 * float(x):.1f} %"  # type: ignore[arg-type]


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

    rows_c: list[dict[str, object]] = []
    for scene in SCENES:
        pb = load_scene(MAPS / f"{scene}.yaml")
        smt, pri = run_case(pb, "smtcbsr", args.timeout), run_case(pb, "prioritized", args.timeout)
        row = {"scene": scene, "agents": pb.n_agents, "margin": pb.margin, **smt,
               "prioritized_makespan": pri["makespan"], "prioritized_seconds": pri["seconds"]}
        rows_c.append(row)
        print(f"{scene:18s} smtcbsr {row['status']} makespan {_fmt(row['makespan'])} lower bound "
              f"{_fmt(row['lower_bound'])} optimal {row['optimal']} {row['seconds']:.2f} s; prioritized "
              f"{_fmt(row['prioritized_makespan'])}", flush=True)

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
    md += ["", f"## (c) shipped scenes: SMT-CBS^R anytime (timeout {args.timeout:g} s), both bounds", "",
           "| scene | agents | margin | status | optimal | makespan | lower bound (proven) | gap | seconds | "
           "prioritized makespan | prioritized seconds |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    md += [f"| {r['scene']} | {r['agents']} | {r['margin']:g} | {r['status']} | {r['optimal']} | "
           f"{_fmt(r['makespan'])} | {_fmt(r['lower_bound'])} | "
           f"{_pct(r['gap'])} | {r['seconds']:.2f} | "
           f"{_fmt(r['prioritized_makespan'])} | {r['prioritized_seconds']:.2f} |" for r in rows_c]
    args.out.mkdir(parents=True, exist_ok=True)
    for name, text in (("mapf_scaling.md", "\n".join(md) + "\n"),
                       ("mapf_scaling.json", json.dumps({"empty_16_16": rows_a, "lattice_3d": rows_b, "scenes": rows_c,
                                                         "quick": args.quick, "timeout": args.timeout}, indent=1))):
        atomic_write_text(args.out / name, text)
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
