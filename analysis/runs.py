"""Reading run folders (ARCHITECTURE.md: run.json, per-drone CSV logs, bundle/) and turning bundles into missions."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from analysis.evaluate import FlownTrack, Mission, RunMetrics, evaluate_flights
from analysis.reference import ScheduleIntent, TimeWarp, TrajectoryIntent
from core.errors import InputError
from core.trajectory import Mode
from formats.bundle import Bundle, read_bundle
from uploader.runlog import LOG_HEADER, TRUTH_DIR
from uploader.stages import FlightStage

#: How far (m) a logged estimate may be from the truth by default, when a run has no truth to judge: about
#: twice the Loco estimate's mean error in the simulator's calibrated hover (sim.localisation).
DEFAULT_UNCERTAINTY = 0.05

Reference = Literal["schedule", "trajectory"]


def read_log(path: Path, name: str | None = None) -> FlownTrack:
    """One drone's log CSV (header t,x,y,z,vx,vy,vz); a malformed line is an InputError naming file and line."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(f"cannot read flight log ({exc.strerror})", str(path)) from exc
    lines = text.splitlines()
    header = tuple(c.strip() for c in lines[0].split(",")) if lines else ()
    if header != tuple(LOG_HEADER.split(",")):
        raise InputError(f"expected the header {LOG_HEADER}", str(path), 1)
    rows = [ln for ln in lines[1:] if ln.strip()]
    try:
        data = np.array([ln.split(",") for ln in rows], dtype=float).reshape(-1, 7)
    except ValueError:
        data = np.zeros((0, 7))
        for number, ln in enumerate(lines[1:], start=2):
            cells = ln.split(",")
            try:
                ok = len(cells) == 7 and np.all(np.isfinite(np.array(cells, dtype=float)))
            except ValueError:
                ok = False
            if ln.strip() and not ok:
                raise InputError("expected 7 numbers t,x,y,z,vx,vy,vz", str(path), number) from None
    bad = np.flatnonzero(~np.all(np.isfinite(data), axis=1))
    if len(bad):
        raise InputError("expected finite numbers", str(path), _line_of(lines, int(bad[0])))
    back = np.flatnonzero(np.diff(data[:, 0]) <= 0)
    if len(back):
        raise InputError("expected increasing times", str(path), _line_of(lines, int(back[0]) + 1))
    if len(data) < 2:
        raise InputError("expected at least 2 samples", str(path))
    return FlownTrack(name or path.stem, data[:, 0], data[:, 1:4], data[:, 4:7])


def _line_of(lines: list[str], row: int) -> int:
    """File line number (1-based) of data row `row` (0-based, blank lines skipped)."""
    seen = -1
    for number, ln in enumerate(lines[1:], start=2):
        seen += bool(ln.strip())
        if seen == row:
            return number
    return len(lines)


def missions(bundle: Any, reference: Reference) -> tuple[Mission, ...]:
    """Per drone of a Bundle (or a CompileResult: same drone fields) what it was meant to fly: its schedule through
    the time warp, or its trajectory."""
    warp = TimeWarp(np.asarray(bundle.time_warp, dtype=float))
    out = []
    for d in bundle.drones:
        sched = ScheduleIntent(np.asarray(d.schedule, dtype=float), warp)
        intent = sched if reference == "schedule" else TrajectoryIntent(d.trajectory)
        out.append(Mission(d.name, intent, sched.path, np.asarray(d.goal, float), np.asarray(d.body_radii, float),
                           float(d.obstacle_radius)))
    return tuple(out)


def default_reference(bundle: Bundle) -> Reference:
    """A smooth bundle is judged against its trajectory, a linear one against the schedule's motion."""
    return "trajectory" if bundle.mode is Mode.SMOOTH else "schedule"


@dataclass(frozen=True, eq=False)
class Run:
    """A run folder read in: its metadata (run.json), the bundle flown, each logged drone's flight (the
    estimate) and, for a simulated run, each drone's true flight (empty otherwise)."""

    path: Path
    meta: dict[str, Any]
    bundle: Bundle
    flights: tuple[FlownTrack, ...]
    truth: tuple[FlownTrack, ...] = ()

    def evaluate(self, reference: Reference | None = None, *, truth: bool = False,
                 uncertainty: float = 0.0) -> RunMetrics:
        """Metrics of the logged drones (or with `truth`, of their true flights) against the bundle's schedule or
        trajectories (default: by bundle mode); `uncertainty` (m) as in `evaluate_flights`."""
        flights = self.truth if truth else self.flights
        logged = {f.name for f in flights}
        pads = self.pads
        ms = tuple(dataclasses.replace(m, pads=pads.get(m.name, m.pads))
                   for m in missions(self.bundle, reference or default_reference(self.bundle)) if m.name in logged)
        if not ms:
            raise InputError(f"no drone of the bundle has a {'truth' if truth else 'flight'} log", str(self.path))
        return evaluate_flights(flights, ms, self.bundle.scene, self.flown_duration, uncertainty=uncertainty,
                                timeline=self.timeline)

    @property
    def pads(self) -> dict[str, np.ndarray]:
        """Per drone (run.json) where it sat before take-off and its landing spot, (k, 3); drones whose record
        names neither are left out (their first and last logged positions stand in)."""
        where = str(self.path / "run.json")
        out = {}
        for d in self.meta["drones"]:
            spots = [d[key] for key in ("pad", "landing") if d.get(key) is not None]
            try:
                arr = np.array(spots, dtype=float).reshape(-1, 3)
            except (TypeError, ValueError):
                raise InputError(f"drone {d['name']}: pad and landing: expected [x, y, z] or null", where) from None
            if len(arr):
                out[d["name"]] = arr
        return out

    @property
    def timeline(self) -> dict[FlightStage, float]:
        """When each stage of the flight began (run.json "timeline", s since the synchronised start), by stage."""
        line = self.meta.get("timeline") or {}
        where = str(self.path / "run.json")
        if not isinstance(line, dict) or not all(isinstance(v, int | float) for v in line.values()):
            raise InputError("timeline: expected {stage: seconds}", where)
        return {FlightStage.read(str(k), where): float(v) for k, v in line.items()}

    @property
    def lag_note(self) -> str | None:
        """The flag of a simulated run whose simulator ran behind wall time (run.json "sim_lag" lagged), or None."""
        lag = self.meta.get("sim_lag")
        if not isinstance(lag, dict) or not lag.get("lagged"):
            return None
        return (f"flagged: the simulator ran up to {float(lag['worst_s']):.2f} s behind real time "
                f"({float(lag['behind_s']):.1f} s of {float(lag['simulated_s']):.1f} s more than 20 ms behind; a busy "
                "machine): its drones flew on their own clocks, but the host saw their data that late and any "
                "streamed external positions reached them in bursts; fly it again on a quieter machine before "
                "taking these figures as the drones'")

    @property
    def flown_duration(self) -> float:
        """How much of the trajectory was flown: all of it, or up to the moment a failure or Ctrl-C cut it short."""
        cut = self.meta.get("aborted_at")
        if cut is None:
            return self.bundle.duration
        if not isinstance(cut, int | float) or not cut > 0:
            raise InputError(f"aborted_at {cut!r}: the flight was cut before its start, nothing to evaluate",
                             str(self.path / "run.json"))
        return min(float(cut), self.bundle.duration)


def load_run(run_dir: str | Path) -> Run:
    """Read RUN/run.json, RUN/bundle/ and every drone's log; bad content is an InputError naming the file."""
    root = Path(run_dir)
    meta_path = root / "run.json"
    try:
        meta = json.loads(meta_path.read_text())
    except OSError as exc:
        raise InputError(f"not a run folder ({exc.strerror})", str(meta_path)) from exc
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc.msg}", str(meta_path), exc.lineno) from exc
    if not isinstance(meta, dict) or not isinstance(meta.get("drones"), list):
        raise InputError('expected an object with a "drones" list', str(meta_path))
    flights, truth = [], []
    for i, d in enumerate(meta["drones"]):
        if not (isinstance(d, dict) and isinstance(d.get("name"), str)):
            raise InputError(f'drones[{i}]: expected an object with a "name"', str(meta_path))
        log = None
        if d.get("log") is not None:  # run.json names the log: it must be there
            log = root / str(d["log"])
        elif (root / f"{d['name']}.csv").exists():
            log = root / f"{d['name']}.csv"
        if log is not None:
            flights.append(read_log(log, d["name"]))
            if (root / TRUTH_DIR / log.name).exists():
                truth.append(read_log(root / TRUTH_DIR / log.name, d["name"]))
    return Run(root, meta, read_bundle(root / "bundle"), tuple(flights), tuple(truth))


def evaluate_run(run_dir: str | Path, reference: Reference | None = None) -> RunMetrics:
    """Metrics of one run folder's logged estimates (the lead's `demo` and `mapfly eval` call this)."""
    return load_run(run_dir).evaluate(reference)
