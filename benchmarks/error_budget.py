"""Benchmark (not a test): the position error of each positioning system in each phase of a flight, measured on
the fast-forward simulator, checked against the published figures; the source of core.errorbudget's table.

Each scene is planned and compiled (smooth) at its own margin, then flown with `uploader.fastflight.timeline`
(Flight's own sequence: take-off, move to start, trajectory, move to the landing spots, landing), preceded by
PAD_S s on the pad, for every system and seed. Per phase it pools every drone's samples and reports:
  error  |true − estimated position|: what the drone believes against where it is (the positioning error)
  track  |true position − set-point|: the error as flown (positioning plus the controller's tracking)
and on the trajectory the controller's lag coefficient: the high percentile of |estimate − set-point| beyond
its noise floor (the median where |a| < LAG_FLOOR_ACC), per m/s² of commanded acceleration |a|, over samples
with |a| ≥ LAG_MIN_ACC (s²: metres of lag per m/s²).
Prints mean / p99 / max in cm, the published figures beside them, and writes benchmarks/results/error_budget.txt.

    .venv/bin/python benchmarks/error_budget.py [--seeds 3] [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np
from _report import Report
from rich.progress import Progress

import mapfly
from compiler.pads import bundle_pads
from core.errorbudget import PHASES, SYSTEMS
from formats.bundle import Bundle
from sim.fastforward import fly as fly_fast_forward
from sim.localisation import box_anchors
from uploader.fastflight import timeline
from uploader.flight import DOWN, FlightOptions

ROOT = Path(__file__).resolve().parents[1]

PAD_S = 4.0  #: s on the pad before the take-off; the last PAD_WINDOW s of it are the "pad" phase (estimate settled)
PAD_WINDOW = 2.0
LAG_MIN_ACC = 0.5  #: m/s²: the lag coefficient is measured where the commanded acceleration is at least this
LAG_FLOOR_ACC = 0.1  #: m/s²: below it |estimate − set-point| is the controller's noise floor, not lag
PERCENTILE = 99.0
SCENES = ("foam_board_horizontal", "foam_board_vertical", "aviary_3d_margin")

#: Published figures (../shared/spec/localisation.md) each system's measured means are set beside.
PUBLISHED = {
    "mocap": "Crazyswarm (Vicon, 100 Hz): hover mean error 0.58 cm; figure-8 at 0.76 m/s mean error < 2 cm",
    "lighthouse": "no published flight figure gathered",
    "lps-twr": "the seed's Loco flights (thesis §5.1): hover AVG 3.1–4.1 cm of the estimate around its centre",
    "lps-tdoa": "UWB TDoA: commonly reported at the 10 cm level",
}


#: Published figures checked against the measured means, cm: (system, phase, figure, "error" or "track", lo, hi).
CHECKS = (
    ("mocap", "trajectory", "track", 0.0, 2.0, "Crazyswarm figure-8 mean error < 2 cm"),
    ("mocap", "move to start", "track", 0.29, 1.16, "Crazyswarm hover 0.58 cm (within a factor of two)"),
    ("lps-twr", "pad", "error", 3.1 / 2, 4.1 * 2, "the seed's Loco hover AVG 3.1–4.1 cm (within a factor of two)"),
    ("lps-tdoa", "trajectory", "error", 5.0, 20.0, "UWB TDoA at the 10 cm level (5–20 cm)"),
)


def _bundle(scene: str, folder: Path) -> Bundle:
    """The scene planned (prioritized: seconds, not minutes) and compiled, as the bundle read back."""
    problem = mapfly.load(ROOT / "maps" / f"{scene}.yaml")
    planned = mapfly.plan(problem, algorithm="prioritized")
    if planned.schedule is None:
        raise SystemExit(f"{scene}: no plan ({planned.reason})")
    mapfly.compile(planned.schedule).write(folder / scene)
    return mapfly.load_bundle(folder / scene)


def _phase_masks(t: np.ndarray, stages: dict[str, float], t0: float) -> dict[str, np.ndarray]:
    """Sample masks (k,) of each budget phase, t in s since motors could spin (the pad time included)."""
    rel = t - (PAD_S + t0)  # s since the synchronised start
    take_off, move, traj = stages["take-off"], stages["move to start"], stages["trajectory"]
    land = min(v for k, v in stages.items() if k in ("move to the landing spots", "landing"))
    return {
        "pad": (t >= PAD_S - PAD_WINDOW) & (t < PAD_S),
        "take-off": (rel >= take_off) & (rel < move),
        "move to start": (rel >= move) & (rel < traj),
        "trajectory": (rel >= traj) & (rel < land),
        "landing": (rel >= land) & (rel < stages[DOWN]),
    }


def fly(bundle: Bundle, system: str, seed: int) -> dict[str, dict[str, np.ndarray]]:
    """Per phase the pooled samples of error, track and (trajectory) lag ratio of one seeded flight."""
    options = FlightOptions()
    pads = bundle_pads(bundle)
    plan = timeline(bundle, options, pads.pads, pads.landings)
    commands = [[dataclasses.replace(c, t=c.t + PAD_S) for c in own] for own in plan.commands]
    extra = {} if bundle.scene is None else {"anchors": box_anchors(bundle.scene.arena.lo, bundle.scene.arena.hi)}
    s = fly_fast_forward(commands, pads.pads, localisation=system, seed=seed, duration=PAD_S + plan.end,
                         **extra)  # type: ignore[arg-type]
    masks = _phase_masks(s.t, plan.stages, plan.t0)
    error = np.linalg.norm(s.pos - s.est_pos, axis=-1)  # (n, k)
    track = np.linalg.norm(s.pos - s.sp_pos, axis=-1)
    lag = np.linalg.norm(s.est_pos - s.sp_pos, axis=-1)
    acc = np.linalg.norm(s.sp_acc, axis=-1)
    out = {}
    for phase, m in masks.items():
        out[phase] = {"error": error[:, m].ravel(), "track": track[:, m].ravel()}
        if phase == "trajectory":
            out[phase]["lag"], out[phase]["acc"] = lag[:, m].ravel(), acc[:, m].ravel()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="one seed, the two foam-board scenes")
    args = parser.parse_args()
    seeds = 1 if args.quick else args.seeds
    scenes = SCENES[:2] if args.quick else SCENES
    report = Report("error_budget")
    report.line(f"scenes {', '.join(scenes)}; {seeds} seeds each; {PAD_S:g} s on the pad (last {PAD_WINDOW:g} s "
                f"measured); cm: mean / p{PERCENTILE:g} / max of every drone's 100 Hz samples pooled")
    tmp = tempfile.TemporaryDirectory()
    bundles = {s: _bundle(s, Path(tmp.name)) for s in scenes}
    means: dict[tuple[str, str, str], float] = {}
    with Progress(transient=True) as progress:
        task = progress.add_task("flying", total=len(SYSTEMS) * len(scenes) * seeds)
        for system in SYSTEMS:
            pooled: dict[str, dict[str, list[np.ndarray]]] = {p: {} for p in PHASES}
            for bundle in bundles.values():
                for seed in range(seeds):
                    for phase, figs in fly(bundle, system, seed).items():
                        for key, v in figs.items():
                            pooled[phase].setdefault(key, []).append(v)
                    progress.advance(task)
            report.line(f"{system}  (published: {PUBLISHED[system]})")
            for phase in PHASES:
                cells = []
                for key in ("error", "track"):
                    v = np.concatenate(pooled[phase][key]) * 100
                    means[(system, phase, key)] = float(v.mean())
                    cells.append(f"{key} {v.mean():6.2f} / {np.percentile(v, PERCENTILE):6.2f} / {v.max():6.2f}")
                report.line(f"  {phase:<14} " + "   ".join(cells))
            lag, acc = (np.concatenate(pooled["trajectory"][k]) for k in ("lag", "acc"))
            floor = float(np.median(lag[acc < LAG_FLOOR_ACC]))
            big = acc >= LAG_MIN_ACC
            ratio = np.maximum(lag[big] - floor, 0.0) / acc[big]
            report.line(f"  controller lag on the trajectory: |estimate − set-point| beyond its median "
                        f"{floor * 100:.2f} cm "
                        f"at |a| < {LAG_FLOOR_ACC:g}, per m/s² where |a| ≥ {LAG_MIN_ACC:g} ({big.sum()} samples, "
                        f"|a| up to {acc.max():.2f}): median {np.median(ratio):.4f}, "
                        f"p{PERCENTILE:g} {np.percentile(ratio, PERCENTILE):.4f} m per m/s²")
    for system, phase, key, lo, hi, what in CHECKS:
        mean = means[(system, phase, key)]
        verdict = "consistent" if lo <= mean <= hi else "NOT consistent"
        report.line(f"check {system} {phase} mean {key} {mean:.2f} cm against {what}: {verdict}")
    report.save()


if __name__ == "__main__":
    main()
