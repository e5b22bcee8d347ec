"""A 3D flight viewer in one HTML file: a bundle's or a run's scene as JSON-able data, and the page that draws it.

`bundle_view` and `run_view` turn a read bundle or run folder into plain data (arena, boxes, pads, each drone's
body and its tracks sampled at SAMPLE_RATE on a uniform grid, the closest approach and the worst clearance);
`view_html` puts that data into the page template (viewer.html, package data: its own Canvas 2D renderer, no
network needed to open it). The marks are `evaluate_flights`' figures: for a run, those of its verdict's source
(the truth when the simulator logged it, else the estimate, as `mapfly eval` judges); for a bundle, those of the
compiled trajectories sampled at the evaluation grid.
"""

from __future__ import annotations

import base64
import json
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from analysis.evaluate import GRID_DT, Approach, FlownTrack, RunMetrics, evaluate_flights
from analysis.runs import DEFAULT_UNCERTAINTY, Run, default_reference, load_run, missions
from analysis.verdict import judge
from compiler.pads import bundle_pads
from core.errors import InputError
from core.model import Scene
from formats.bundle import Bundle, read_bundle

#: Samples per second of every drawn track (the page interpolates linearly in between).
SAMPLE_RATE = 25.0
#: The template's placeholder for the scene data (a JSON object inside a <script type="application/json">).
PLACEHOLDER = "/*MAPFLY_SCENE*/{}"
#: Resolution (m) of the drawn tracks' positions (`sampled`).
QUANTUM = 1e-3
#: Decimals kept of the other positions (mm) and times (ms) in the page.
_DECIMALS = 3


def _round(a: np.ndarray) -> list[Any]:
    return list(np.round(np.asarray(a, dtype=float), _DECIMALS).tolist())


def sampled(t: np.ndarray, position: np.ndarray, rate: float = SAMPLE_RATE) -> dict[str, Any]:
    """A track resampled on a uniform grid from its first to its last time, {"t0", "dt", "n", "origin", "step",
    "xyz16"}: position = origin + step × the little-endian uint16 triples base64-encoded in xyz16 (1 mm steps up
    to a 65 m span, coarser beyond: the page is half the size of decimal text and decodes faster)."""
    ts = np.asarray(t, dtype=float)
    p = np.asarray(position, dtype=float).reshape(-1, 3)
    n = max(2, int(np.ceil((ts[-1] - ts[0]) * rate)) + 1)
    grid = np.linspace(ts[0], ts[-1], n)
    xyz = np.stack([np.interp(grid, ts, p[:, a]) for a in range(3)], axis=1)
    origin = xyz.min(axis=0)
    step = max(QUANTUM, float(np.ptp(xyz, axis=0).max()) / np.iinfo(np.uint16).max)
    q = np.rint((xyz - origin) / step).astype("<u2")
    return {"t0": round(float(ts[0]), _DECIMALS), "dt": float(grid[1] - grid[0]), "n": n,
            "origin": origin.tolist(), "step": step, "xyz16": base64.b64encode(q.tobytes()).decode("ascii")}


def unpacked(track: dict[str, Any]) -> np.ndarray:
    """The positions (n, 3) of a `sampled` track, as the page decodes them."""
    q = np.frombuffer(base64.b64decode(track["xyz16"]), dtype="<u2").reshape(-1, 3)
    return np.asarray(track["origin"]) + track["step"] * q


def _scene(scene: Scene | None) -> dict[str, Any]:
    if scene is None:
        return {"arena": None, "boxes": [], "scene_pads": []}
    return {"arena": {"lo": _round(scene.arena.lo), "hi": _round(scene.arena.hi)},
            "boxes": [{"lo": _round(b.lo), "hi": _round(b.hi)} for b in scene.obstacles],
            "scene_pads": [{"at": _round(p.position), "drone": p.drone} for p in scene.pads]}


def _planned(bundle: Bundle) -> list[dict[str, Any]]:
    """Per drone: name, body, ends and its compiled trajectory sampled over [0, duration]."""
    n = max(2, int(np.ceil(bundle.duration * SAMPLE_RATE)) + 1)
    t = np.linspace(0.0, bundle.duration, n)
    return [{"name": d.name, "radii": _round(d.body_radii), "obstacle_radius": float(d.obstacle_radius),
             "start": _round(d.start), "goal": _round(d.goal), "plan": sampled(t, d.trajectory.eval(t, 0)[:, :3]),
             "estimate": None, "truth": None} for d in bundle.drones]


def _marks(m: RunMetrics, flights: dict[str, FlownTrack], names: list[str], scene: Scene | None,
           source: str) -> dict[str, Any]:
    """The closest pair and the worst obstacle approach of metrics `m` (None where there is none), with the
    positions of the drones involved at that moment, from the judged source's tracks."""
    out: dict[str, Any] = {"closest_pair": None, "worst_clearance": None}
    a: Approach | None = m.closest_pair
    if a is not None and m.separation_pair is not None:
        pair = m.separation_pair
        points = [flights[n].at(np.array([a.time]))[0] for n in pair]
        out["closest_pair"] = {
            "drones": [names.index(n) for n in pair], "time": a.time, "distance": a.distance, "contact": a.contact,
            "separation": m.min_separation, "stage": a.stage, "source": source, "points": [_round(p) for p in points],
            "text": f"{a.what}: {a.distance:.3f} m apart at t = {a.time:.2f} s (separation {m.min_separation:.2f}, "
                    f"1 = touching)"}
    o = m.closest_obstacle
    if o is not None and np.isfinite(m.min_clearance):
        drone = min(m.drones, key=lambda d: d.min_clearance).name
        point = flights[drone].at(np.array([o.time]))[0]
        near = None
        if o.box is not None and scene is not None:
            box = scene.obstacles[o.box]
            near = _round(np.clip(point, box.lo, box.hi))
        out["worst_clearance"] = {
            "drone": names.index(drone), "box": o.box, "time": o.time, "clearance": o.distance, "stage": o.stage,
            "source": source, "point": _round(point), "near": near,
            "text": f"{o.what}: clearance {o.distance:.3f} m at t = {o.time:.2f} s (obstacle sphere to surface)"}
    return out


def bundle_view(bundle: Bundle) -> dict[str, Any]:
    """The viewer's data for a bundle: its compiled trajectories, the pads `mapfly go` would use, and the plan's
    closest approach and worst clearance (`evaluate_flights` on the trajectories at the evaluation grid)."""
    t = np.append(np.arange(0.0, bundle.duration, GRID_DT), bundle.duration)
    flights = {d.name: FlownTrack(d.name, t, d.trajectory.eval(t, 0)[:, :3]) for d in bundle.drones}
    metrics = evaluate_flights(list(flights.values()), missions(bundle, "trajectory"), bundle.scene,
                               bundle.duration)
    names = [d.name for d in bundle.drones]
    pads = bundle_pads(bundle)
    drones = _planned(bundle)
    for d, pad, landing in zip(drones, pads.pads, pads.landings, strict=True):
        d.update(pad=_round(pad), landing=_round(landing))
    return {"kind": "bundle", "title": f"{bundle.path.resolve().name}: bundle of {len(names)} drones ({bundle.mode}), "
            f"{bundle.duration:.2f} s flight", "duration": bundle.duration, "time": [0.0, bundle.duration],
            "timeline": {}, "primary": "plan", **_scene(bundle.scene), "drones": drones,
            "marks": _marks(metrics, flights, names, bundle.scene, "plan"), "verdict": None}


def run_view(run: Run, uncertainty: float = DEFAULT_UNCERTAINTY) -> dict[str, Any]:
    """The viewer's data for a run: the bundle's trajectories, each drone's logged estimate and (simulated) truth,
    its pads and landing spots, and the verdict's closest approach and worst clearance (`mapfly eval`'s, an
    estimate judged allowing `uncertainty` m of error per drone)."""
    reference = default_reference(run.bundle)
    estimate = run.evaluate(reference, uncertainty=uncertainty)
    truth = run.evaluate(reference, truth=True) if run.truth else None
    verdict = judge(estimate, truth)
    judged, source = (truth, "truth") if truth is not None else (estimate, "estimate")
    names = [d.name for d in run.bundle.drones]
    drones = _planned(run.bundle)
    by_name = dict(zip(names, drones, strict=True))
    for key, tracks in (("estimate", run.flights), ("truth", run.truth)):
        for f in tracks:
            if f.name in by_name:
                by_name[f.name][key] = sampled(f.t, f.position)
    for record in run.meta["drones"]:
        if record.get("name") in by_name:
            by_name[record["name"]].update(pad=record.get("pad"), landing=record.get("landing"),
                                           outcome=record.get("outcome"))
    shown = (*run.flights, *run.truth)
    start = min([0.0, *(float(f.t[0]) for f in shown)])
    end = max([run.bundle.duration, *(float(f.t[-1]) for f in shown)])
    flights = {f.name: f for f in (run.truth if truth is not None else run.flights)}
    return {"kind": "run", "title": f"{run.path.resolve().name}: run of {len(names)} drones ({run.bundle.mode}), "
            f"outcome {run.meta.get('outcome', '?')}", "duration": run.bundle.duration,
            "time": [round(start, _DECIMALS), round(end, _DECIMALS)], "timeline": run.timeline, "primary": source,
            **_scene(run.bundle.scene), "drones": drones,
            "marks": _marks(judged, flights, names, run.bundle.scene, source), "verdict": verdict.lines()}


def load_view(folder: str | Path, uncertainty: float = DEFAULT_UNCERTAINTY) -> dict[str, Any]:
    """The viewer's data for a run folder (run.json; `uncertainty` as in `run_view`) or a bundle (manifest.json)."""
    path = Path(folder)
    if (path / "run.json").is_file():
        return run_view(load_run(path), uncertainty)
    if (path / "manifest.json").is_file():
        return bundle_view(read_bundle(path))
    raise InputError("expected a run folder (run.json) or a bundle folder (manifest.json)", str(path))


def view_html(data: dict[str, Any]) -> str:
    """The page: the template with the scene data inlined ("<" escaped, so no name can end the script early)."""
    template = resources.files("analysis").joinpath("viewer.html").read_text(encoding="utf-8")
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")
    return template.replace(PLACEHOLDER, payload, 1)
