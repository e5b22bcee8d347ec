"""How fast does the compiler smooth and verify swarms, and what does it buy? 3D lattice missions of 2…100 drones.

Each mission: a 3D lattice (6-connected, 0.6 m in x, y and 1.0 m in z, so stacked drones clear the downwash
ellipsoid) in an arena with a central pillar; drones go from random distinct vertices to random distinct vertices,
planned by the prioritized planner (mapf.planning, the scalable mode). For every mission the schedule is compiled
three ways — linear baseline, smooth (default: the plan's pace) and smooth --fastest — and the compile
time, flight duration (beside the makespan, the uniform stretch and toppra's joint time-optimum), peak |a|, pieces
and bytes are printed and written to benchmarks/results/compile_scaling.{json,md}.
The fastest flight's toppra optimum is along its own flown paths under the verifier's limits (|a| ≤ amax per drone,
held at both ends of every toppra stage); until issue 10f it was the schedule-timed path with |a| bounded per axis.

A second table, same run: every shipped 3D or 2D scene of maps/ planned with SMT-CBS^R (its own margin) and
compiled by default and with --fastest: makespan, flights and their ratios, toppra's optimum, margins in metres.

Run: .venv/bin/python benchmarks/compile_scaling.py [--sizes 2 8 20 50 100 200] [--quick] [--seed 0] [--solvers]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

import numpy as np

from compiler import InfeasibleError, compile_schedule
from core.model import CRAZYFLIE_BODY, CRAZYFLIE_OBSTACLE_RADIUS, Agent, Box, Problem, Scene
from core.rounding import rounded
from mapf.lattice import lattice_roadmap
from mapf.planning import plan

ROOT = Path(__file__).resolve().parents[1]
SPACING = (0.6, 0.6, 1.0)


def mission(n: int, seed: int) -> Problem:
    """A lattice with about 8 vertices per drone (3 layers), a pillar in the middle, random starts and goals."""
    side = int(np.ceil(np.sqrt(8 * n / 3))) + 1
    hi = np.array([side * SPACING[0], side * SPACING[1], 3.0])
    mid = hi / 2
    pillar = Box([mid[0] - 0.35, mid[1] - 0.35, 0.0], [mid[0] + 0.35, mid[1] + 0.35, 3.0])
    scene = Scene(Box([0, 0, 0], hi), (pillar,) if side >= 4 else (), name=f"lattice_{n}")
    rm = lattice_roadmap(scene, SPACING, connectivity=6, obstacle_radius=CRAZYFLIE_OBSTACLE_RADIUS)
    rng = np.random.default_rng(seed)
    starts = rng.choice(rm.n_vertices, n, replace=False)
    goals = rng.choice(rm.n_vertices, n, replace=False)
    agents = tuple(
        Agent(str(i + 1), int(s), int(g), 0.5, CRAZYFLIE_BODY, CRAZYFLIE_OBSTACLE_RADIUS)
        for i, (s, g) in enumerate(zip(starts, goals, strict=True))
    )
    return Problem(rm, agents, scene)


def run(sizes: list[int], seed: int) -> list[dict]:
    rows = []
    for n in sizes:
        pb = mission(n, seed)
        t0 = time.perf_counter()
        res = plan(pb, algorithm="prioritized", timeout=120)
        t_plan = time.perf_counter() - t0
        if res.schedule is None:
            print(f"{n:4d} drones: planner {res.status} after {t_plan:.1f} s", file=sys.stderr)
            rows.append({"drones": n, "plan_status": res.status})
            continue
        sch = res.schedule
        row: dict = {"drones": n, "vertices": pb.roadmap.n_vertices, "plan_seconds": round(t_plan, 3),
                     "makespan": round(sch.makespan, 3), "actions_max": max(len(p) for p in sch.plans)}
        for label, kw in (("linear", {"mode": "linear"}), ("smooth", {}), ("fastest", {"fastest": True})):
            try:
                r = compile_schedule(sch, **kw)
            except InfeasibleError as exc:
                row[label] = {"error": str(exc)}
                continue
            v = r.verification
            row[label] = {
                "seconds": round(r.seconds, 3),
                "duration": round(r.duration, 3),
                "uniform_duration": None if r.uniform_duration is None else round(r.uniform_duration, 3),
                "optimal_duration": None if r.optimal_duration is None else round(r.optimal_duration, 3),
                "max_accel": round(v.max_accel, 3),
                "max_speed": round(v.max_speed, 3),
                "min_separation": round(v.min_separation, 4),
                "pieces_max": max(d.n_pieces for d in r.drones),
                "bytes_max": max(len(d.data) for d in r.drones),
                "compressed": sum(d.format == "compressed" for d in r.drones),
                "solve_seconds": round(sum(t for k, t in r.timings.items() if k.endswith("_solve")), 3),
                "verify_seconds": round(r.timings.get("verify", 0.0), 3),
                "contingency_seconds": round(r.timings.get("contingency", 0.0), 3),
            }
        rows.append(row)
        print(_line(row), file=sys.stderr)
    return rows


SCENES = ("aviary_4_1a", "aviary_4_1b", "aviary_4_1c", "foam_board_horizontal", "foam_board_vertical",
          "aviary_3d", "aviary_3d_8", "hall_3d", "aviary_3d_margin", "aviary_3d_8_margin")
#: Scenes SMT-CBS^R does not solve in 120 s with their margin: planned as the demo and benchmarks/tracking.py do.
PRIORITIZED = ("aviary_3d_margin", "aviary_3d_8_margin")


def scene_rows() -> list[dict]:
    """Every shipped scene planned (SMT-CBS^R, 120 s; prioritized for PRIORITIZED) and compiled both ways."""
    from formats.scene import load_scene

    rows = []
    for name in SCENES:
        pb = load_scene(ROOT / "maps" / f"{name}.yaml")
        res = plan(pb, algorithm="prioritized" if name in PRIORITIZED else "smtcbsr", timeout=120)
        row: dict = {"scene": name, "drones": pb.n_agents, "margin": pb.margin, "plan_status": res.status,
                     "plan_seconds": round(res.seconds, 2)}
        if res.schedule is None:
            rows.append(row)
            print(f"{name}: planner {res.status}", file=sys.stderr)
            continue
        row["makespan"] = round(res.schedule.makespan, 3)
        for label, kw in (("smooth", {}), ("fastest", {"fastest": True})):
            try:
                r = compile_schedule(res.schedule, **kw)
            except InfeasibleError as exc:
                row[label] = {"error": str(exc)}
                continue
            v = r.verification
            row[label] = {"seconds": round(r.seconds, 2), "duration": round(r.duration, 3),
                          "contingency_seconds": round(r.timings.get("contingency", 0.0), 2),
                          "ratio": round(r.duration / res.schedule.makespan, 3),
                          "optimal_duration": None if r.optimal_duration is None else round(r.optimal_duration, 3),
                          "min_separation": round(v.min_separation, 3),
                          "separation_m": None if v.separation_m is None else round(v.separation_m, 4),
                          "min_clearance": None if v.min_clearance is None else rounded(v.min_clearance, 4),
                          "max_velocity_jump": round(v.max_jump, 6), "max_accel_jump": round(v.max_accel_jump, 5)}
        rows.append(row)
        print(f"{name}: {row}", file=sys.stderr)
    return rows


def scenes_markdown(rows: list[dict]) -> str:
    head = ("| scene | drones | margin m | makespan s | default flight s (× makespan) | fastest s (× toppra optimum) | "
            "compile s default / fastest | fastest ÷ default compile (without the contingency) | separation (gap m) | "
            "clearance m | joint jumps mm/s, m/s² |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        if "makespan" not in r:
            lines.append(f"| {r['scene']} | {r['drones']} | {r['margin']} | planner: {r['plan_status']} |" + " |" * 7)
            continue
        sm, fa = r["smooth"], r["fastest"]
        if "error" in sm or "error" in fa:
            lines.append(f"| {r['scene']} | {r['drones']} | {r['margin']} | {r['makespan']} | "
                         f"{sm.get('error', sm.get('duration'))} | {fa.get('error', fa.get('duration'))} | | | | | |")
            continue
        opt = fa["optimal_duration"]
        lines.append(
            f"| {r['scene']} | {r['drones']} | {r['margin']} | {r['makespan']} | {sm['duration']} ({sm['ratio']}) | "
            f"{fa['duration']} ({fa['duration'] / opt:.2f}) | {sm['seconds']} / {fa['seconds']} | {_ratios(sm, fa)} | "
            f"{sm['min_separation']} ({sm['separation_m']}) | {sm['min_clearance']} | "
            f"{sm['max_velocity_jump'] * 1000:.2f}, {sm['max_accel_jump']:.4f} |" if opt else
            f"| {r['scene']} | {r['drones']} | {r['margin']} | {r['makespan']} | {sm['duration']} | {fa['duration']} |"
            " | | | | | |")
    return head + "\n".join(lines) + "\n"


def solver_comparison(n: int, seed: int, count: int = 12) -> dict:
    """Median seconds per drone QP of the n-drone mission: Clarabel native (what the compiler uses) vs cvxpy."""
    import cvxpy as cp

    from compiler import qp as qpmod

    captured: list = []
    original = qpmod.Pool.solve_many

    def capture(self: qpmod.Pool, qps: list) -> list:
        captured.extend(qps)
        return [qpmod.solve(q) for q in qps]

    qpmod.Pool.solve_many = capture  # type: ignore[method-assign]
    try:
        compile_schedule(plan(mission(n, seed), algorithm="prioritized", timeout=120).schedule)
    finally:
        qpmod.Pool.solve_many = original  # type: ignore[method-assign]
    sample = [q for q in captured if qpmod.solve(q).ok][:count]
    native, via_cvxpy = [], []
    for q in sample:
        t0 = time.perf_counter()
        qpmod.solve(q)
        native.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        x = cp.Variable(q.n_vars)
        eq = q.l == q.u
        cons = [q.A[eq] @ x == q.u[eq]]
        up = ~eq & np.isfinite(q.u)
        lo = ~eq & np.isfinite(q.l)
        cons += [q.A[up] @ x <= q.u[up], q.A[lo] @ x >= q.l[lo]]
        prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(x, cp.psd_wrap(q.P)) + q.q @ x), cons)
        prob.solve(solver=cp.CLARABEL)
        via_cvxpy.append(time.perf_counter() - t0)
    return {
        "drones": n,
        "qps": len(sample),
        "variables_median": int(np.median([q.n_vars for q in sample])),
        "rows_median": int(np.median([q.A.shape[0] for q in sample])),
        "clarabel_native_ms": round(1000 * float(np.median(native)), 2),
        "cvxpy_clarabel_ms": round(1000 * float(np.median(via_cvxpy)), 2),
    }


def _ratios(sm: dict, fa: dict) -> str:
    """`--fastest`'s compile seconds over the default's: whole, and without the abort contingency's planning."""
    whole = fa["seconds"] / sm["seconds"]
    own = (fa["seconds"] - fa["contingency_seconds"]) / max(sm["seconds"] - sm["contingency_seconds"], 1e-9)
    return f"{whole:.1f} ({own:.1f})"


def _line(row: dict) -> str:
    out = [f"{row['drones']:4d} drones  makespan {row['makespan']:7.2f} s"]
    for label in ("linear", "smooth", "fastest"):
        r = row.get(label, {})
        if "error" in r:
            out.append(f"{label}: ERROR {r['error'][:80]}")
        elif r:
            out.append(f"{label}: {r['seconds']:6.2f} s compile, flight {r['duration']:7.2f} s, "
                       f"|a| {r['max_accel']:7.2f}")
    return " | ".join(out)


def markdown(rows: list[dict]) -> str:
    head = (
        "| drones | makespan s | linear: compile s / peak a | smooth: compile s / flight s / peak a / pieces / "
        "bytes | fastest: compile s / flight s / toppra optimum s / ratio | fastest ÷ default compile (without the "
        "contingency) | uniform stretch s |\n"
        "|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        if "solvers" in r:
            x = r["solvers"]
            lines.append(f"\nSolvers, {x['drones']}-drone mission, median of {x['qps']} drone QPs "
                         f"({x['variables_median']} variables, {x['rows_median']} rows): Clarabel native "
                         f"{x['clarabel_native_ms']} ms, cvxpy + Clarabel {x['cvxpy_clarabel_ms']} ms.")
            continue
        if "linear" not in r:
            lines.append(f"| {r['drones']} | planner: {r.get('plan_status')} | | | | | |")
            continue
        lin, sm, fa = r["linear"], r["smooth"], r["fastest"]

        def cell(x: dict, keys: tuple[str, ...]) -> str:
            return "error: " + x["error"][:60] if "error" in x else " / ".join(str(x[k]) for k in keys)

        ratio = ""
        if "error" not in fa and fa.get("optimal_duration"):
            ratio = f"{fa['duration'] / fa['optimal_duration']:.2f}"
        lines.append(
            f"| {r['drones']} | {r['makespan']} | {cell(lin, ('seconds', 'max_accel'))} | "
            f"{cell(sm, ('seconds', 'duration', 'max_accel', 'pieces_max', 'bytes_max'))} | "
            f"{cell(fa, ('seconds', 'duration', 'optimal_duration'))} / {ratio} | "
            f"{'' if 'error' in sm or 'error' in fa else _ratios(sm, fa)} | "
            f"{'' if 'error' in sm else sm['uniform_duration']} |"
        )
    return head + "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[2, 8, 20, 50, 100, 200])
    ap.add_argument("--quick", action="store_true", help="2, 8 and 20 drones only")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--solvers", action="store_true", help="also time one mission's QPs: Clarabel native vs cvxpy")
    ap.add_argument("--no-scenes", action="store_true", help="skip the table of shipped scenes")
    args = ap.parse_args()
    if args.solvers and importlib.util.find_spec("cvxpy") is None:  # checked before the long run, not after it
        ap.error("--solvers times cvxpy, which is not installed: pip install -e '.[bench]'")
    sizes = [2, 8, 20] if args.quick else args.sizes
    rows = run(sizes, args.seed)
    scenes = [] if args.no_scenes or args.quick else scene_rows()
    if args.solvers:
        cmp = solver_comparison(20, args.seed)
        print(f"solvers (20-drone mission, median per drone QP): {cmp}", file=sys.stderr)
        rows.append({"solvers": cmp})
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "compile_scaling.json").write_text(json.dumps({"missions": rows, "scenes": scenes}, indent=1) + "\n")
    text = "# compile_scaling (2-core machine, shared)\n\n" + markdown(rows)
    if scenes:
        text += "\n## Shipped scenes (same run)\n\n" + scenes_markdown(scenes)
    (out / "compile_scaling.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
