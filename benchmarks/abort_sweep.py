"""Benchmark (not a test): aborts at 20 instants spread over whole flights, judged on the simulator's truth.

For each scene: plan (prioritized), compile (which plans and verifies the abort contingency), then fly the bundle in
the fast-forward simulator with motion-capture localisation (`uploader.fastflight.fly_bundle(abort_at=…)`:
`Flight.abort`'s commands, as Ctrl-C sends them) aborted at 20 instants spread evenly from motors on to motors off
(take-off, move to start, trajectory, landing), and at `--ascent` more instants spread over the take-off and the move
to start alone (the take-off's contingency, `compiler.phases`). Each run is judged on the simulator's true states from
motors on to motors off (`analysis`: separation normalised, 1 = touching, envelope not grown; clearance of the
obstacle sphere, m): it passes with stage "interrupted" (exit code 130), separation ≥ 1.0, clearance ≥ 0 and every
drone down with its motors off. `--baseline` also flies each instant with the manoeuvre replaced by the old
straight-down landing where each drone is (what an abort did before the contingency). Writes
benchmarks/results/abort_sweep.md.
Usage:
    .venv/bin/python benchmarks/abort_sweep.py [--scenes maps/aviary_3d_margin.yaml …] [--instants 20] [--ascent 8]
        [--baseline] [--out abort_sweep.md]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from _report import RESULTS

from analysis.evaluate import stage_at
from analysis.runs import load_run
from compiler import compile_schedule
from compiler.pads import bundle_pads
from core.files import atomic_write_text
from formats.bundle import Bundle
from formats.scene import load_scene
from mapf.planning import plan
from uploader import contingency
from uploader.fastflight import fly_bundle, timeline
from uploader.flight import FlightOptions, Stage
from uploader.stages import FlightStage

SCENES = ("maps/aviary_3d_margin.yaml", "maps/aviary_3d_8_margin.yaml", "maps/hall_3d.yaml")
ROOT = Path(__file__).resolve().parent.parent


@dataclasses.dataclass(frozen=True)
class Outcome:
    """One aborted flight as judged on the truth."""

    abort_at: float  # s since the synchronised start
    stage: str  # where the flight stood at the abort
    interrupted: bool
    separation: float
    pair: str
    clearance: float
    landed: bool
    seconds: float  # wall time of the fast-forward flight

    @property
    def ok(self) -> bool:
        return self.interrupted and self.separation >= 1.0 and self.clearance >= 0.0 and self.landed


def fly(bundle: Bundle, abort_at: float, run_dir: Path, stages: Mapping[FlightStage, float]) -> Outcome:
    t = time.perf_counter()
    result, states, _ = fly_bundle(bundle, run_dir=run_dir, localisation="mocap", abort_at=abort_at)
    seconds = time.perf_counter() - t
    run = load_run(result.run_dir or run_dir)
    run = dataclasses.replace(run, meta={**run.meta, "aborted_at": max(abort_at, 1e-3)})  # judge it all
    truth = run.evaluate(truth=True)
    landed = bool(np.all(states.pos[:, -1, 2] < 0.1) and not states.motors_on[:, -1].any())
    return Outcome(abort_at, stage_at(abort_at, stages, bundle.duration), result.stage is Stage.INTERRUPTED,
                   truth.min_separation, "–".join(truth.separation_pair or ()), truth.min_clearance, landed, seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", nargs="+", default=list(SCENES))
    parser.add_argument("--instants", type=int, default=20)
    parser.add_argument("--ascent", type=int, default=8, help="more instants over the take-off and move to start")
    parser.add_argument("--out", default="abort_sweep.md", help="file in benchmarks/results/ (written per scene)")
    parser.add_argument("--baseline", action="store_true", help="also fly the old straight-down landing")
    args = parser.parse_args()
    lines = [f"# abort_sweep: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores "
             f"(shared), Python {platform.python_version()}", "",
             "Fast-forward simulator, motion capture, truth from motors on to motors off; pass = interrupted "
             "(rc 130), separation ≥ 1.0, clearance ≥ 0, every drone down with motors off.", ""]
    with tempfile.TemporaryDirectory(prefix="abort-sweep-") as tmp:
        for scene_path in args.scenes:
            problem = load_scene(ROOT / scene_path)
            t = time.perf_counter()
            schedule = plan(problem, algorithm="prioritized").schedule
            assert schedule is not None
            compiled = compile_schedule(schedule)
            bundle = compiled.write(Path(tmp) / Path(scene_path).stem)
            check = compiled.contingency_check
            assert check is not None
            names = [d.name for d in bundle.drones]
            pads = bundle_pads(bundle)
            nominal = timeline(bundle, FlightOptions(), pads.pads, pads.landings)
            head = (f"## {scene_path}: {len(names)} drones, trajectory {bundle.duration:.2f} s, flight "
                    f"{nominal.end:.1f} s from motors on; compile {time.perf_counter() - t:.1f} s "
                    f"(contingency {compiled.timings.get('contingency', 0):.1f} s)")
            print(head, flush=True)
            lines += [head, "", check.describe(names), ""]
            lines += [c.describe(names) for c in compiled.phase_checks] + [""]
            instants = np.sort(np.concatenate([np.linspace(0.25, nominal.end - 1.0, args.instants),
                                               np.linspace(0.1, nominal.t0 - 0.1, args.ascent)])) - nominal.t0
            kinds = [("contingency", contingency.moves, contingency.landing_at)]
            if args.baseline:
                kinds.append(("straight down", lambda c, k: [], lambda c, k: float(c.times[k])))
            for label, moves, landing_at in kinds:
                contingency.moves, contingency.landing_at = moves, landing_at  # type: ignore[assignment]
                rows = [fly(bundle, float(a), Path(tmp) / f"{Path(scene_path).stem}-{label}-{i}", nominal.stages)
                        for i, a in enumerate(instants)]
                passed = sum(r.ok for r in rows)
                summary = (f"{label}: {passed}/{len(rows)} pass; min separation {min(r.separation for r in rows):.3f}, "
                           f"min clearance {min(r.clearance for r in rows):.3f} m, every drone landed in "
                           f"{sum(r.landed for r in rows)}/{len(rows)}, interrupted in "
                           f"{sum(r.interrupted for r in rows)}/{len(rows)}; "
                           f"{np.mean([r.seconds for r in rows]):.1f} s per flight")
                print(summary, flush=True)
                lines += [f"### {label}", "", summary, "",
                          "| abort at (s since start) | stage | separation (pair) | clearance m | landed | pass |",
                          "|---|---|---|---|---|---|"]
                lines += [f"| {r.abort_at:.2f} | {r.stage} | {r.separation:.3f} ({r.pair}) | {r.clearance:.3f} | "
                          f"{'yes' if r.landed else 'NO'} | {'yes' if r.ok else 'NO'} |" for r in rows]
                lines.append("")
            contingency.moves, contingency.landing_at = kinds[0][1], kinds[0][2]  # type: ignore[assignment]
            atomic_write_text(RESULTS / args.out, "\n".join(lines) + "\n")  # each scene as it is done
    print(f"wrote {RESULTS / args.out}")


if __name__ == "__main__":
    main()
