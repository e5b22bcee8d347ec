"""Pictures of run folders and bundles: `plot_run`, `plot_bundle`, `animate` (what `mapfly plot` and the demo call)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.evaluate import FlownTrack
from analysis.metrics import deviations
from analysis.plots import Mark, Track, animate_tracks, flight_figure, save_figure
from analysis.runs import Reference, default_reference, load_run, missions
from core.errors import InputError
from core.model import Scene
from formats.bundle import Bundle, read_bundle

#: Samples per second when drawing planned motion.
DRAW_RATE = 50.0


def _planned_tracks(bundle: Bundle, flights: dict[str, FlownTrack], reference: Reference) -> list[Track]:
    """One Track per bundle drone: schedule polyline, the reference sampled over [0, duration], flight if logged."""
    t = np.linspace(0.0, float(bundle.duration), max(2, int(bundle.duration * DRAW_RATE) + 1))
    out = []
    for m, d in zip(missions(bundle, reference), bundle.drones, strict=True):
        f = flights.get(m.name)
        err = None
        if f is not None:
            w = (f.t >= 0) & (f.t <= t[-1])
            err = deviations(f.position[w], m.intent.position(f.t[w]))
        speed = np.linalg.norm(d.trajectory.eval(t, 1)[:, :3], axis=1) if reference == "trajectory" else None
        out.append(Track(m.name, m.path, t, m.intent.position(t), f, err, speed))
    return out


def is_run(folder: str | Path) -> bool:
    """A run folder has run.json; a bundle has manifest.json."""
    return (Path(folder) / "run.json").is_file()


def run_tracks(run_dir: str | Path, reference: Reference | None = None) -> tuple[Scene | None, list[Track], str]:
    """Scene, tracks and a title for a run folder."""
    scene, tracks, title, _ = run_picture(run_dir, reference)
    return scene, tracks, title


def run_picture(run_dir: str | Path, reference: Reference | None = None
                ) -> tuple[Scene | None, list[Track], str, list[Mark]]:
    """Scene, tracks of the logged estimate, a title with the verdict (`mapfly eval`'s) and marks at the
    closest approaches of the judged source (the truth when the simulator logged it)."""
    from analysis.verdict import judge_run

    run = load_run(run_dir)
    ref = reference or default_reference(run.bundle)
    tracks = _planned_tracks(run.bundle, {f.name: f for f in run.flights}, ref)
    judged = judge_run(run_dir, ref)
    m, source = (judged.truth, "truth") if judged.truth is not None else (judged.estimate, "estimate")
    flights = {f.name: f for f in (run.truth if judged.truth is not None else run.flights)}
    marks = []
    if m.closest_pair is not None and np.isfinite(m.min_separation):
        a = m.closest_pair
        pts = [flights[n].at(np.array([a.time]))[0] for n in a.what.split(" and ")]
        marks.append(Mark(f"closest pair ({source}): {a.what}, {a.distance:.2f} m at {a.time:.1f} s "
                          f"(separation {m.min_separation:.2f})", np.array(pts), "red"))
    if m.closest_obstacle is not None:
        a = m.closest_obstacle
        drone = a.what.split(" and ")[0]
        marks.append(Mark(f"closest to an obstacle ({source}): {a.what.split(' and ', 1)[1]}, clearance "
                          f"{a.distance:.2f} m at {a.time:.1f} s", flights[drone].at(np.array([a.time])), "purple"))
    mode = run.bundle.mode
    truth = "" if judged.truth is None else f" (truth {judged.truth.tracking.avg:.3f} m)"
    verdict = f"{'SAFE' if judged.verdict.safe else 'UNSAFE'} judged on the {judged.verdict.judged}"
    title = (f"{folder_label('run', run_dir)} ({mode}): mean error {judged.estimate.tracking.avg:.3f} m vs "
             f"{ref}{truth}, {verdict}, outcome {run.meta.get('outcome', '?')}")
    return run.bundle.scene, tracks, title, marks


def folder_label(kind: str, folder: str | Path) -> str:
    """How a title names a run or bundle folder: "run fast", or "thesis/run" for a folder named for its kind
    (the demo's out/thesis/run), never "run run"."""
    path = Path(folder).resolve()
    return f"{path.parent.name}/{path.name}" if path.name.startswith(kind) else f"{kind} {path.name}"


def bundle_tracks(bundle_dir: str | Path) -> tuple[Scene | None, list[Track], str]:
    """Scene, tracks (compiled trajectories over the schedule's path) and a title for a bundle folder."""
    bundle = read_bundle(bundle_dir)
    tracks = _planned_tracks(bundle, {}, "trajectory")
    mode = bundle.mode
    title = (f"{folder_label('bundle', bundle_dir)} ({mode}): {len(tracks)} drones, "
             f"{bundle.duration:.1f} s flight")
    return bundle.scene, tracks, title


def plot_run(run_dir: str | Path, out_png: str | Path, reference: Reference | None = None) -> Path:
    """PNG of a run: 3D and top views with planned and flown paths, and tracking error over time."""
    scene, tracks, title, marks = run_picture(run_dir, reference)
    return save_figure(flight_figure(scene, tracks, title, marks), out_png)


def plot_bundle(bundle_dir: str | Path, out_png: str | Path) -> Path:
    """PNG of a bundle: 3D and top views of each drone's trajectory and scheduled path, and planned speed."""
    scene, tracks, title = bundle_tracks(bundle_dir)
    return save_figure(flight_figure(scene, tracks, title), out_png)


def animate(folder: str | Path, out_gif: str | Path, fps: int = 10, max_frames: int = 120) -> Path:
    """GIF of a run (flown positions) or a bundle (planned positions) over the flight."""
    path = Path(folder)
    if not path.is_dir():
        raise InputError("expected a run folder or a bundle folder", str(path))
    scene, tracks, title = run_tracks(path) if is_run(path) else bundle_tracks(path)
    return animate_tracks(scene, tracks, out_gif, title.split(":")[0], fps=fps, max_frames=max_frames)
