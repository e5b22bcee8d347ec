"""Benchmark (not a test): a Monte-Carlo campaign that proves the margin, fanned out on Dask.

For every shipped 3D scene with motion capture and Lighthouse, and the two foam-board scenes with each Loco mode:
plan (prioritized), compile once per scene at the compiler's default margin (no `--margin`: what `mapfly compile`
gives the scene), then fly seeded flights in the fast-forward simulator on `mapfly go --sim`'s timeline
(`uploader.fastflight.timeline`: pads, take-off, move to start, synchronised start, trajectory, landing). Drawn per
seed (`draw`): the simulator's noise streams, each drone's thrust noise (0.5–1.5 × the nominal 0.8 %), the strength
of its downwash jet (0.7–1.3 ×) and its start delay (uniform in [0, S], S uniform in [0, --skew-ms]; the default
is the skew a broadcast start leaves, `uploader.broadcast.skew_bound`: 2 ms; one start packet per link measured up
to 25 ms, `uploader.options.UNICAST_SKEW`). Each flight is judged in truth, from motors on to motors off,
per phase (take-off, move to start, trajectory, landing — the move to the landing spots counts as landing):
an *envelope violation* is a pair closer than its bodies' envelope (normalised separation < 1) or an obstacle
sphere inside a box or wall (clearance < 0), the margin removed; a *margin intrusion* is a pair inside its
envelope grown by the margin or a clearance below the margin (both within the compiler's verification
tolerances; the floor under a drone's own pad and landing spot does not count, as `mapfly eval` judges it). The
violation rate's 95 % upper confidence bound is Clopper–Pearson's (one-sided; 0 in 300 → 1.0 %). Error
distributions per phase: truth to the drone's set-point (tracking, with the estimate's error in it) and the
estimate to the truth.

Flights are flown in fixed batches of BATCH consecutive seeds, one simulated swarm of BATCH independent copies
(`sim.batch`: no downwash between copies), so the counts do not depend on how many workers fly them. Dask
`distributed`: a local cluster of `--workers` processes by default, or `--scheduler ADDRESS` for a lab's cluster
(its workers need this mapfly and benchmarks/ on their Python path, as local workers inherit it; the scenes are
read here and travel with the tasks).
Results: benchmarks/results/margin_mc.md and margin_mc.png (`--quick`: margin_mc_quick.*).
Usage:
    .venv/bin/python benchmarks/margin_mc.py [--quick] [--flights N] [--workers 2 | --scheduler ADDRESS]
                                             [--scenes S.yaml …] [--skew-ms 25]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from analysis.evaluate import clearance_flown
from compiler import compile_schedule
from compiler.pads import bundle_pads
from compiler.verify import POS_TOL as CLEARANCE_TOL
from compiler.verify import SEP_TOL
from core.files import atomic_write_text
from core.model import Problem
from formats.bundle import Bundle
from formats.scene import load_scene
from mapf.planning import plan
from mapf.validate import separation_radii
from sim.batch import Batch
from sim.commands import StartTrajectory
from sim.fastforward import fly
from sim.localisation import box_anchors
from sim.params import CRAZYFLIE_21
from uploader.broadcast import skew_bound
from uploader.fastflight import Timeline, timeline
from uploader.flight import LANDING, MOVE_TO_START, TO_LANDING_SPOTS, FlightOptions

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
FOAM = ("maps/foam_board_horizontal.yaml", "maps/foam_board_vertical.yaml")
SYSTEMS_3D = ("mocap", "lighthouse")
LOCO = ("lps-twr", "lps-tdoa")
PHASES = ("take-off", "move to start", "trajectory", "landing")
BATCH = 10  # flights per simulated swarm (one Dask task)
FLIGHTS, QUICK_FLIGHTS = 300, 10
SKEW_MS = 1e3 * skew_bound(FlightOptions().broadcast_repeats, FlightOptions().broadcast_spacing)  # as `go` starts
BINS = np.linspace(0.0, 0.5, 1001)  # m, error histogram edges (0.5 mm); larger errors count in the last bin
CONFIDENCE = 0.95


@dataclasses.dataclass(frozen=True)
class Config:
    """One scene flown with one localisation system."""

    scene: str
    system: str


@dataclasses.dataclass(frozen=True)
class Prepared:
    """A scene's compiled bundle and `go --sim`'s timeline for it: pads, landing spots, commands."""

    scene: str
    bundle: Bundle
    margin: float  # m, the margin the bundle was compiled with
    pads: np.ndarray  # (n, 3)
    landings: np.ndarray  # (n, 3)
    plan: Timeline


@dataclasses.dataclass(frozen=True)
class Draw:
    """What one seed changes: per drone its start delay (s), thrust noise (relative σ) and downwash strength."""

    skew: np.ndarray
    thrust_noise: np.ndarray
    downwash: np.ndarray


@dataclasses.dataclass(frozen=True)
class Flights:
    """Flights judged in truth: per flight (f,) and phase (4,) the smallest separation (normalised, bodies), the
    smallest with the envelope grown by the margin, the smallest clearance (m); error histograms (4, bins) summed
    over the flights' drones and samples with motors on (tracking: truth to set-point; estimate: to truth) and
    their largest values (4,), m; `seconds` the wall time their simulation and judgement took."""

    seeds: np.ndarray
    separation: np.ndarray
    separation_margin: np.ndarray
    clearance: np.ndarray
    tracking: np.ndarray
    estimate: np.ndarray
    tracking_max: np.ndarray
    estimate_max: np.ndarray
    seconds: float = 0.0

    @staticmethod
    def join(parts: Sequence[Flights]) -> Flights:
        """The flights of several batches in seed order."""
        order = np.argsort(np.concatenate([p.seeds for p in parts]), kind="stable")

        def stack(name: str) -> np.ndarray:
            return np.concatenate([getattr(p, name) for p in parts])[order]

        return Flights(stack("seeds"), stack("separation"), stack("separation_margin"), stack("clearance"),
                       np.sum([p.tracking for p in parts], axis=0), np.sum([p.estimate for p in parts], axis=0),
                       np.max([p.tracking_max for p in parts], axis=0),
                       np.max([p.estimate_max for p in parts], axis=0), sum(p.seconds for p in parts))

    def violations(self) -> np.ndarray:
        """(f, 4) bool: the bodies' envelope crossed in that flight's phase (the margin removed)."""
        return (self.separation < 1.0 - SEP_TOL) | (self.clearance < -CLEARANCE_TOL)

    def intrusions(self, margin: float) -> np.ndarray:
        """(f, 4) bool: the margin entered in that flight's phase."""
        return (self.separation_margin < 1.0 - SEP_TOL) | (self.clearance < margin - CLEARANCE_TOL)


def scenes_3d() -> list[str]:
    """Every shipped scene whose roadmap spans heights (maps/*.yaml), as paths relative to the repository."""
    found = []
    for path in sorted((ROOT / "maps").glob("*.yaml")):
        heights = load_scene(path).roadmap.positions[:, 2]
        if np.ptp(heights) > 0:
            found.append(str(path.relative_to(ROOT)))
    return found


def configs(scenes: Sequence[str] | None = None) -> list[Config]:
    """The campaign: 3D scenes with mocap and Lighthouse, the foam boards with each Loco mode (`scenes` filters)."""
    every = [Config(s, system) for s in scenes_3d() for system in SYSTEMS_3D]
    every += [Config(s, system) for s in FOAM for system in LOCO]
    return [c for c in every if scenes is None or c.scene in scenes]


def prepare(scene: str, problem: Problem) -> Prepared:
    """Plan and compile a scene (`problem`, loaded where the files are) at the compiler's default margin; the
    timeline `go --sim` flies."""
    schedule = plan(problem, algorithm="prioritized").schedule
    if schedule is None:
        raise RuntimeError(f"{scene}: no plan")
    compiled = compile_schedule(schedule)
    with tempfile.TemporaryDirectory(prefix="margin-mc-") as tmp:
        bundle = compiled.write(Path(tmp) / "bundle")
    pads = bundle_pads(bundle)
    return Prepared(scene, bundle, compiled.margins.margin, pads.pads, pads.landings,
                    timeline(bundle, FlightOptions(), pads.pads, pads.landings))


def draw(seed: int, n: int, skew_ms: float) -> Draw:
    """The seed's departures for n drones (module docstring), the same whatever batch flies it."""
    rng = np.random.default_rng([20231, seed])
    spread = rng.uniform(0.0, skew_ms * 1e-3)
    nominal = CRAZYFLIE_21.quad.thrust_noise
    return Draw(rng.uniform(0.0, spread, n), nominal * rng.uniform(0.5, 1.5, n), rng.uniform(0.7, 1.3, n))


def phase_of(t: np.ndarray, stages: dict[str, float]) -> np.ndarray:
    """Phase index (0..3, PHASES) of each time t (s since the synchronised start) on a run's timeline."""
    landing = stages.get(TO_LANDING_SPOTS, stages[LANDING])
    return np.searchsorted(np.array([stages[MOVE_TO_START], 0.0, landing]), t, side="right")


def judge(pos: np.ndarray, radii: np.ndarray, margin: float, clearance: np.ndarray, phase: np.ndarray,
          flying: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One flight's per-phase minima (4,) each: separation of the bodies, separation with the envelope grown by
    `margin` (m), clearance (m); `pos` (n, T, 3) true positions, `radii` (n, 3), `clearance` (T,) the flight's
    smallest gap at each sample, `phase` (T,), `flying` (T,) any motor on. A phase with no sample is inf."""
    n = len(pos)
    i, j = np.triu_indices(n, 1)
    c = separation_radii(radii[i], radii[j])[:, None, :]
    apart = pos[j] - pos[i]
    sep = np.linalg.norm(apart / c, axis=2).min(axis=0) if n > 1 else np.full(pos.shape[1], np.inf)
    sep_m = np.linalg.norm(apart / (c + margin), axis=2).min(axis=0) if n > 1 else sep
    out = np.full((3, len(PHASES)), np.inf)
    for k in range(len(PHASES)):
        w = flying & (phase == k)
        if w.any():
            out[:, k] = sep[w].min(), sep_m[w].min(), clearance[w].min()
    return out[0], out[1], out[2]


def _histogram(errors: np.ndarray, phase: np.ndarray, on: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Counts (4, bins) and largest value (4,) of `errors` (n, T) where `on` (n, T), per phase."""
    hist = np.zeros((len(PHASES), len(BINS) - 1), np.int64)
    top = np.zeros(len(PHASES))
    for k in range(len(PHASES)):
        e = errors[on & (phase == k)[None, :]]
        if len(e):
            hist[k] = np.histogram(np.minimum(e, BINS[-1] - 1e-9), BINS)[0]
            top[k] = e.max()
    return hist, top


def fly_batch(prep: Prepared, system: str, seeds: Sequence[int], skew_ms: float) -> Flights:
    """Fly the seeds' flights with localisation `system` as one simulated swarm of independent copies (sim.batch)
    and judge each in truth."""
    began = time.perf_counter()
    bundle, plan_ = prep.bundle, prep.plan
    n, b = len(bundle.drones), len(seeds)
    draws = [draw(s, n, skew_ms) for s in seeds]
    commands = [[dataclasses.replace(c, t=c.t + float(d.skew[i])) if isinstance(c, StartTrajectory) else c
                 for c in own] for d in draws for i, own in enumerate(plan_.commands)]
    batch = Batch(np.repeat(np.arange(b), n), np.concatenate([d.thrust_noise for d in draws]),
                  np.concatenate([d.downwash for d in draws]))
    scene = bundle.scene
    anchors = None if scene is None else box_anchors(scene.arena.lo, scene.arena.hi)
    states = fly(commands, np.tile(prep.pads, (b, 1)), localisation=system, seed=int(seeds[0]),
                 duration=plan_.end, anchors=anchors, batch=batch)
    t = states.t - plan_.t0
    phase = phase_of(t, plan_.stages)
    radii = np.array([d.body_radii for d in bundle.drones], float)
    sphere = np.array([d.obstacle_radius for d in bundle.drones], float)
    landing = t >= plan_.stages[LANDING]
    minima = []
    for k in range(b):
        rows = slice(k * n, (k + 1) * n)
        pos = states.pos[rows]
        gaps = np.full(len(t), np.inf)
        if scene is not None:
            for i in range(n):
                spots = np.stack([prep.pads[i], prep.landings[i]])
                gaps = np.minimum(gaps, clearance_flown(scene, pos[i], float(sphere[i]), spots, landing)[0])
        minima.append(judge(pos, radii, prep.margin, gaps, phase, states.motors_on[rows].any(axis=0)))
    on = states.motors_on
    tracking = _histogram(np.linalg.norm(states.pos - states.sp_pos, axis=2), phase, on)
    estimate = _histogram(np.linalg.norm(states.est_pos - states.pos, axis=2), phase, on)
    sep, sep_m, clr = (np.array([m[q] for m in minima]) for q in range(3))
    return Flights(np.asarray(seeds), sep, sep_m, clr, tracking[0], estimate[0], tracking[1], estimate[1],
                   time.perf_counter() - began)


def upper_bound(k: int, n: int, confidence: float = CONFIDENCE) -> float:
    """Clopper–Pearson one-sided upper confidence bound of a rate seen k times in n trials."""
    from scipy.stats import beta

    return 1.0 if k >= n else float(beta.ppf(confidence, k + 1, n - k))


def quantile(hist: np.ndarray, q: float) -> float:
    """The q-quantile (m) of a histogram over BINS: the upper edge of the bin where the count reaches it."""
    total = int(hist.sum())
    if total == 0:
        return float("nan")
    return float(BINS[1:][np.searchsorted(np.cumsum(hist), q * total)])


def campaign(client: object, chosen: Sequence[Config], flights: int, skew_ms: float,
             progress: Callable[[int, int], None] = lambda done, total: None
             ) -> list[tuple[Config, Prepared, Flights]]:
    """Fly `flights` seeded flights (seeds 0..flights-1, batches of BATCH) per config on a Dask client, each scene
    compiled once; the results per config in the given order, flights in seed order (identical on 1 worker or
    many)."""
    from distributed import as_completed

    submit = client.submit  # type: ignore[attr-defined]
    prepared = {s: submit(prepare, s, load_scene(ROOT / s), pure=False) for s in dict.fromkeys(c.scene for c in chosen)}
    tasks = {}
    for c in chosen:
        for lo in range(0, flights, BATCH):
            seeds = list(range(lo, min(lo + BATCH, flights)))
            tasks[submit(fly_batch, prepared[c.scene], c.system, seeds, skew_ms, pure=False)] = c
    parts: dict[Config, list[Flights]] = {c: [] for c in chosen}
    for done, future in enumerate(as_completed(list(tasks)), 1):
        parts[tasks[future]].append(future.result())
        progress(done, len(tasks))
    return [(c, prepared[c.scene].result(), Flights.join(parts[c])) for c in chosen]


def _table(results: Sequence[tuple[Config, Prepared, Flights]], skew_ms: float, seconds: float, workers: str) -> str:
    """The campaign's markdown report."""
    lines = [f"# margin_mc: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores "
             f"(shared), Python {platform.python_version()}, {workers}, {seconds:.0f} s", "",
             "Fast-forward simulator on `go --sim`'s timeline, each bundle at the compiler's default margin; judged in "
             "truth from motors on to motors off. Violation: bodies' envelope (separation < 1) or obstacle sphere "
             "(clearance < 0) crossed, the margin removed; intrusion: the margin entered. Upper bound: one-sided "
             f"Clopper–Pearson {CONFIDENCE:.0%} of the violation rate. Drawn per seed: noise, thrust noise 0.5–1.5 ×, "
             f"downwash 0.7–1.3 ×, start skew up to {skew_ms:g} ms.", "",
             "| scene | system | drones | margin m | flights | violations | ≤ rate (95 %) | intrusions | "
             "min separation (bodies / margin) | min clearance m | s per flight |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for config, prep, f in results:
        v, m = f.violations().any(axis=1), f.intrusions(prep.margin).any(axis=1)
        lines.append(f"| {config.scene} | {config.system} | {len(prep.bundle.drones)} | {prep.margin:g} | "
                     f"{len(f.seeds)} | {int(v.sum())} | {upper_bound(int(v.sum()), len(v)):.2%} | {int(m.sum())} | "
                     f"{f.separation.min():.3f} / {f.separation_margin.min():.3f} | {f.clearance.min():+.3f} | "
                     f"{f.seconds / len(f.seeds):.2f} |")
    lines += ["", "Per phase: flights with a violation / an intrusion (rate), minima, error percentiles (m; tracking = "
              "truth to set-point, estimate = estimate to truth).", "",
              "| scene | system | phase | violations | intrusions (rate) | min separation | min clearance m | "
              "tracking p50 / p99 / max | estimate p99 |", "|---|---|---|---|---|---|---|---|---|"]
    for config, prep, f in results:
        v, m = f.violations(), f.intrusions(prep.margin)
        for k, name in enumerate(PHASES):
            lines.append(f"| {config.scene} | {config.system} | {name} | {int(v[:, k].sum())} | "
                         f"{int(m[:, k].sum())} ({m[:, k].mean():.1%}) | {f.separation[:, k].min():.3f} | "
                         f"{f.clearance[:, k].min():+.3f} | {quantile(f.tracking[k], 0.5):.4f} / "
                         f"{quantile(f.tracking[k], 0.99):.4f} / {f.tracking_max[k]:.4f} | "
                         f"{quantile(f.estimate[k], 0.99):.4f} |")
    return "\n".join(lines) + "\n"


def _plot(results: Sequence[tuple[Config, Prepared, Flights]], path: Path) -> None:
    """Per phase, the share of samples whose error exceeds x (log scale), one curve per system, scenes pooled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    systems = sorted({c.system for c, _, _ in results}, key=(SYSTEMS_3D + LOCO).index)
    fig, axes = plt.subplots(2, len(PHASES), figsize=(16, 7), sharex="row", sharey=True)
    for row, (name, what) in enumerate((("tracking", "truth to set-point"), ("estimate", "estimate to truth"))):
        for k, phase in enumerate(PHASES):
            ax = axes[row, k]
            for system in systems:
                hist = np.sum([getattr(f, name)[k] for c, _, f in results if c.system == system], axis=0)
                if hist.sum():
                    beyond = 1.0 - np.cumsum(hist) / hist.sum()
                    ax.semilogy(BINS[1:] * 100, np.maximum(beyond, 1e-7), label=system)
            ax.set_title(f"{phase}: {what}", fontsize=10)
            ax.set_xlim(0, 25 if name == "estimate" else 15)
            ax.set_ylim(1e-6, 1)
            ax.grid(True, alpha=0.3)
            if row == 1:
                ax.set_xlabel("error (cm)")
        axes[row, 0].set_ylabel("share of samples beyond")
    axes[0, 0].legend()
    fig.suptitle("margin_mc: position error per phase (every drone, every sample with motors on)")
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    os.replace(tmp, path)


def _reporter() -> Callable[[int, int], None]:
    """Progress on stderr: a line whenever 10 s passed, and at the end."""
    start = last = time.monotonic()

    def report(done: int, total: int) -> None:
        nonlocal last
        now = time.monotonic()
        if now - last >= 10.0 or done == total:
            last = now
            print(f"  {done}/{total} batches of {BATCH} flights, {now - start:.0f} s", file=sys.stderr, flush=True)

    return report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_FLIGHTS} flights per config (< 5 min)")
    parser.add_argument("--flights", type=int, help=f"flights per config (default {FLIGHTS}; --quick {QUICK_FLIGHTS})")
    parser.add_argument("--workers", type=int, default=2, help="local cluster's worker processes (default 2)")
    parser.add_argument("--scheduler", help="a Dask scheduler's address (tcp://host:8786) instead of a local cluster")
    parser.add_argument("--scenes", nargs="+", help="only these scenes (paths as in maps/)")
    parser.add_argument("--skew-ms", type=float, default=SKEW_MS,
                        help=f"largest start skew drawn, ms (default {SKEW_MS:g}: a broadcast start's)")
    args = parser.parse_args()
    flights = args.flights or (QUICK_FLIGHTS if args.quick else FLIGHTS)
    chosen = configs(args.scenes)
    from distributed import Client, LocalCluster

    start = time.perf_counter()
    cluster = None if args.scheduler else LocalCluster(n_workers=args.workers, threads_per_worker=1,
                                                        processes=True, dashboard_address=None)
    where = f"scheduler {args.scheduler}" if args.scheduler else f"{args.workers} local workers"
    print(f"{len(chosen)} configs × {flights} flights on {where}", file=sys.stderr, flush=True)
    with Client(args.scheduler or cluster) as client:
        results = campaign(client, chosen, flights, args.skew_ms, _reporter())
    if cluster is not None:
        cluster.close()
    seconds = time.perf_counter() - start
    name = "margin_mc_quick" if args.quick else "margin_mc"
    text = _table(results, args.skew_ms, seconds, where)
    RESULTS.mkdir(exist_ok=True)
    atomic_write_text(RESULTS / f"{name}.md", text)
    _plot(results, RESULTS / f"{name}.png")
    print(text)
    print(f"wrote {RESULTS / name}.md and .png")


if __name__ == "__main__":
    import margin_mc  # what the workers import (benchmarks/ is on their path): tasks refer to it, not to __main__

    margin_mc.main()
