"""The bundle (the compiler → uploader/analysis contract in ARCHITECTURE.md): a folder written atomically.

BUNDLE/manifest.json, <drone>.csv (Crazyswarm CSV of the flown pieces), <drone>.bin (bytes for trajectory memory at
offset 0). `Manifest` is the manifest's schema: `Manifest.to_json` writes it and `read_bundle` reads it back,
checking everything and raising InputError naming the file on any defect. The manifest carries a sha256 of each
drone's .bin and digests of its own content (`seal`), so a bundle changed after it was compiled can be told
(`compiler.recheck`). An optional `contingency` entry names BUNDLE/contingency.json and its sha256: what every
drone does on an abort (`formats.contingency`); bundles without it still read (`Manifest.contingency` None).
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core.errorbudget import DEFAULT_POSITIONING, Budget, Positioning, budget
from core.errors import InputError, MapflyError
from core.files import atomic_folder
from core.model import Box, Limits, Pad, Scene
from core.trajectory import MEMORY_BYTES, POLY4D_BYTES, Mode, Trajectory, TrajectoryFormat
from formats import contingency as _contingency
from formats import crazyswarm_csv
from formats.contingency import Contingency

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
_SAFE = re.compile(r"^[A-Za-z0-9_.-]+$")


@dataclass(frozen=True, eq=False)
class BundleDrone:
    """One drone of a bundle: name, radio, body, ends, the bytes it flies (and the trajectory they decode to, which
    is exactly what it will fly) and its scheduled actions (k, 8) [t0, t1, x0, y0, z0, x1, y1, z1] in schedule
    time."""

    name: str
    uri: str | None
    body_radii: np.ndarray
    obstacle_radius: float
    start: np.ndarray
    goal: np.ndarray
    format: TrajectoryFormat
    data: bytes
    trajectory: Trajectory
    schedule: np.ndarray

    @property
    def n_pieces(self) -> int:
        return self.trajectory.n_pieces


@dataclass(frozen=True)
class Margins:
    """What the verifier measured on the uploaded bytes: the margin asked (m), the closest pair (ellipsoid-normalised,
    and in metres outside its envelope), the clearance beyond the obstacle radius (m), the largest velocity and
    acceleration jumps at piece joints (m/s, m/s²) and the peak speed and acceleration. None: not measured."""

    margin: float
    min_separation: float | None
    separation_margin_m: float | None
    min_clearance: float | None
    max_velocity_jump: float | None
    max_accel_jump: float | None
    max_speed: float | None
    max_accel: float | None


@dataclass(frozen=True)
class Timing:
    """How the flight time was chosen: a uniform stretch's and toppra's time-optimal durations (s), QP rounds."""

    uniform_duration: float | None = None
    optimal_duration: float | None = None
    iterations: int = 0


@dataclass(frozen=True, eq=False)
class Manifest:
    """manifest.json as data: its own schema (ARCHITECTURE.md shows the JSON). All drones share `duration` (s) and
    the monotone time warp, knots (m, 2) [schedule time, flight time]; `scene` None means free space unknown, with
    every piece kept within `tube` m of its scheduled segment."""

    mode: Mode
    schedule_sha256: str
    makespan: float
    duration: float
    limits: Limits
    scene: Scene | None
    tube: float | None
    margins: Margins
    time_warp: np.ndarray
    drones: tuple[BundleDrone, ...]
    timing: Timing = Timing()
    contingency: Contingency | None = None
    localisation: Positioning = DEFAULT_POSITIONING  # the positioning system its margin was budgeted for

    def budget(self, system: Positioning | None = None) -> Budget:
        """The error budget of this flight flown with `system` (default the one it was compiled for): two drones
        head-on at its peak speed, accelerating at its peak (the limits where the verifier measured none, and for
        the linear baseline, whose velocity steps the drone's own acceleration limit smooths)."""
        m = self.margins
        speed = m.max_speed if m.max_speed is not None else self.limits.vmax
        smooth = self.mode is Mode.SMOOTH and m.max_accel is not None
        accel = m.max_accel if smooth and m.max_accel is not None else self.limits.amax
        return budget(system or self.localisation, 2 * speed, accel)

    def contingency_bytes(self) -> bytes | None:
        """contingency.json as written (compact JSON), or None without a contingency."""
        if self.contingency is None:
            return None
        return (json.dumps(self.contingency.to_json(), separators=(",", ":")) + "\n").encode()

    @property
    def notes(self) -> list[str]:
        """Warnings for a reader of the file: what this bundle does not do."""
        notes = []
        if self.mode is Mode.LINEAR:
            notes.append("linear baseline: unsmoothed, velocity steps at every corner (accelerations unbounded)")
        if self.tube is not None:
            notes.append(f"free space unknown: every piece kept within {self.tube} m of its scheduled segment")
        return notes

    def file_names(self) -> list[tuple[str, str]]:
        """Per drone, the (csv, bin) file names in the folder: its name when that is a safe file name."""
        return [(f"{stem}.csv", f"{stem}.bin") for stem in (_file_stem(d.name, i) for i, d in enumerate(self.drones))]

    def to_json(self) -> dict[str, Any]:
        """The manifest.json object, before sealing."""
        scene, m, t = self.scene, self.margins, self.timing
        drones = [
            {
                "name": d.name,
                "uri": d.uri,
                "body_radii": [float(r) for r in d.body_radii],
                "obstacle_radius": float(d.obstacle_radius),
                "start": [float(x) for x in d.start],
                "goal": [float(x) for x in d.goal],
                "format": str(d.format),
                "pieces": d.n_pieces,
                "bytes": len(d.data),
                "sha256": hashlib.sha256(d.data).hexdigest(),
                "csv": csv,
                "bin": bin_,
                "schedule": [[float(x) for x in row] for row in d.schedule],
            }
            for d, (csv, bin_) in zip(self.drones, self.file_names(), strict=True)
        ]
        return {
            "format_version": FORMAT_VERSION,
            "mode": str(self.mode),
            "schedule_sha256": self.schedule_sha256,
            "localisation": str(self.localisation),
            "makespan": float(self.makespan),
            "duration": float(self.duration),
            "limits": {"vmax": self.limits.vmax, "amax": self.limits.amax},
            "arena": None if scene is None else {"lo": scene.arena.lo.tolist(), "hi": scene.arena.hi.tolist()},
            "obstacles": [] if scene is None else [{"lo": b.lo.tolist(), "hi": b.hi.tolist()} for b in scene.obstacles],
            **({"pads": [{"at": p.position.tolist(), "drone": p.drone} for p in scene.pads]}
               if scene is not None and scene.pads else {}),
            "tube": self.tube,
            "margins": {k: _num(v) for k, v in vars(m).items()},
            "time_warp": [[float(s), float(f)] for s, f in self.time_warp],
            "timing": {"uniform_duration": _num(t.uniform_duration), "optimal_duration": _num(t.optimal_duration),
                       "iterations": t.iterations},
            "notes": self.notes,
            "drones": drones,
            **({} if (data := self.contingency_bytes()) is None or self.contingency is None else
               {"contingency": {"file": _contingency.FILE, "sha256": hashlib.sha256(data).hexdigest(),
                                "instants": self.contingency.n_instants}}),
        }


@dataclass(frozen=True, eq=False)
class Bundle:
    """A read bundle: its folder, manifest, the manifest's JSON as read (for digest re-checks) and the hash of
    everything in it."""

    path: Path
    manifest: Manifest
    raw: dict[str, Any]
    sha256: str

    @property
    def drones(self) -> tuple[BundleDrone, ...]:
        return self.manifest.drones

    @property
    def duration(self) -> float:
        return self.manifest.duration

    @property
    def time_warp(self) -> np.ndarray:
        return self.manifest.time_warp

    @property
    def scene(self) -> Scene | None:
        return self.manifest.scene

    @property
    def mode(self) -> Mode:
        return self.manifest.mode


def _file_stem(name: str, index: int) -> str:
    return name if _SAFE.match(name) and name not in (".", "..") and name != "manifest" else f"drone{index}"


def _num(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def write_bundle(manifest: Manifest, path: str | Path) -> Path:
    """Write the bundle folder atomically: into BUNDLE.tmp-*, then renamed over `path` (replacing an old one)."""
    sealed = seal(manifest.to_json())
    with atomic_folder(path, MANIFEST) as tmp:
        for d, (csv, bin_) in zip(manifest.drones, manifest.file_names(), strict=True):
            (tmp / csv).write_text(crazyswarm_csv.format_trajectory(d.trajectory))
            (tmp / bin_).write_bytes(d.data)
        if (data := manifest.contingency_bytes()) is not None:
            (tmp / _contingency.FILE).write_bytes(data)
        (tmp / MANIFEST).write_text(json.dumps(sealed, indent=1) + "\n")
    return Path(path)


#: Not covered by the content digests: which radio flies a drone is the lab's to change (the preflight still
#: checks each drone sits at its start).
UNSEALED = ("uri",)


def content_digests(manifest: dict) -> dict[str, str]:
    """sha256 of each top-level manifest entry but the digests themselves (canonical JSON; drones without their
    UNSEALED fields), and "all" over every entry: what `seal` stores and a re-check compares."""
    body = {k: v for k, v in manifest.items() if k != "content_sha256"}
    if isinstance(body.get("drones"), list):
        body["drones"] = [{k: v for k, v in d.items() if k not in UNSEALED} if isinstance(d, dict) else d
                          for d in body["drones"]]

    def digest(value: object) -> str:
        return hashlib.sha256(json.dumps(value, sort_keys=True, separators=(",", ":")).encode()).hexdigest()

    return {"all": digest(body), **{k: digest(v) for k, v in sorted(body.items())}}


def seal(manifest: dict) -> dict:
    """The manifest with its content digests (`content_sha256`), written last so they cover everything else."""
    return {**manifest, "content_sha256": content_digests(manifest)}


def bundle_sha256(manifest_bytes: bytes, files: dict[str, bytes]) -> str:
    """Hash of the manifest and every file it names (sorted by name): identifies exactly what was flown."""
    h = hashlib.sha256()
    h.update(MANIFEST.encode() + b"\0" + manifest_bytes)
    for name in sorted(files):
        h.update(b"\0" + name.encode() + b"\0" + files[name])
    return h.hexdigest()


def read_bundle(path: str | Path) -> Bundle:
    """Read and check a bundle folder; any defect raises InputError naming the file."""
    root = Path(path)
    if not root.is_dir():
        what = "a file" if root.exists() else "not there"
        raise InputError(f"expected a bundle folder (written by mapfly compile), this is {what}", str(root))
    mpath = root / MANIFEST
    where = str(mpath)
    try:
        raw = mpath.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read the bundle manifest: {exc.strerror}", where) from None
    try:
        man = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not valid JSON: {exc}", where, getattr(exc, "lineno", None)) from None
    if not isinstance(man, dict):
        raise InputError("expected a JSON object", where)
    _need(man, where, "format_version", "mode", "schedule_sha256", "makespan", "duration", "limits", "arena",
          "obstacles", "tube", "margins", "time_warp", "drones")
    if man["format_version"] != FORMAT_VERSION:
        raise InputError(f"format_version {man['format_version']!r}, expected {FORMAT_VERSION}", where)
    mode = _choice(Mode, man["mode"], where, "mode")
    warp = _array(man["time_warp"], (None, 2), where, "time_warp")
    if len(warp) < 2 or np.any(np.diff(warp, axis=0) <= 0):
        raise InputError("time_warp: expected at least two strictly increasing knots", where)
    files: dict[str, bytes] = {}
    if not isinstance(man["drones"], list) or not man["drones"]:
        raise InputError("drones: expected a non-empty list", where)
    drones = tuple(_drone(root, d, f"{where} (drone #{k})", files) for k, d in enumerate(man["drones"]))
    manifest = Manifest(
        mode=mode,
        schedule_sha256=str(man["schedule_sha256"]),
        makespan=_scalar(man["makespan"], where, "makespan"),
        duration=_scalar(man["duration"], where, "duration"),
        limits=_limits(man["limits"], where),
        scene=_scene(man, where),
        tube=_tube(man["tube"], where),
        margins=_margins(man["margins"], where),
        time_warp=warp,
        drones=drones,
        timing=_timing(man.get("timing"), where),
        contingency=_read_contingency(root, man.get("contingency"), len(drones), where, files),
        localisation=_choice(Positioning, man.get("localisation", str(DEFAULT_POSITIONING)), where, "localisation"),
    )
    return Bundle(path=root, manifest=manifest, raw=man, sha256=bundle_sha256(raw, files))


def _drone(root: Path, d: object, where: str, files: dict[str, bytes]) -> BundleDrone:
    """One manifest drone entry and its .bin (decoded) and .csv files (their bytes are added to `files`)."""
    if not isinstance(d, dict):
        raise InputError("expected an object per drone", where)
    _need(d, where, "name", "uri", "body_radii", "obstacle_radius", "start", "goal", "format", "pieces", "bytes",
          "csv", "bin", "schedule")
    for key in ("csv", "bin"):
        if not isinstance(d[key], str) or not _SAFE.match(d[key]):
            raise InputError(f"{key}: expected a plain file name, got {d[key]!r}", where)
    bpath = root / d["bin"]
    try:
        data = bpath.read_bytes()
        files[d["bin"]] = data
        files[d["csv"]] = (root / d["csv"]).read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", exc.filename) from None
    if len(data) != d["bytes"] or len(data) > MEMORY_BYTES:
        raise InputError(f"{len(data)} bytes, manifest says {d['bytes']} (memory holds {MEMORY_BYTES})", str(bpath))
    fmt = _choice(TrajectoryFormat, d["format"], where, "format")
    pieces = _scalar(d["pieces"], where, "pieces", int)
    try:
        if fmt is TrajectoryFormat.POLY4D:
            if len(data) != pieces * POLY4D_BYTES:
                raise InputError(f"{len(data)} bytes for {d['pieces']} poly4d pieces", str(bpath))
            traj = Trajectory.from_poly4d_bytes(data, int(pieces))
        else:
            traj = Trajectory.from_compressed_bytes(data)
    except MapflyError as exc:
        if isinstance(exc, InputError) and exc.file is not None:
            raise
        raise InputError(str(exc), str(bpath)) from None
    if traj.n_pieces != pieces:
        raise InputError(f"{traj.n_pieces} pieces in the bytes, manifest says {pieces}", str(bpath))
    return BundleDrone(
        name=str(d["name"]),
        uri=d["uri"] if isinstance(d["uri"], str) else None,
        body_radii=_array(d["body_radii"], (3,), where, "body_radii"),
        obstacle_radius=_scalar(d["obstacle_radius"], where, "obstacle_radius"),
        start=_array(d["start"], (3,), where, "start"),
        goal=_array(d["goal"], (3,), where, "goal"),
        format=fmt,
        data=data,
        trajectory=traj,
        schedule=_array(d["schedule"], (None, 8), where, "schedule"),
    )


def _read_contingency(root: Path, entry: object, n_drones: int, where: str, files: dict[str, bytes]
                      ) -> Contingency | None:
    """The contingency the manifest names (its file's sha256 checked; the bytes are added to `files`), or None."""
    if entry is None:
        return None
    if not isinstance(entry, dict) or entry.get("file") != _contingency.FILE or \
            not isinstance(entry.get("sha256"), str):
        raise InputError(f"contingency: expected {{\"file\": \"{_contingency.FILE}\", \"sha256\": …}}", where)
    path = root / _contingency.FILE
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", str(path)) from None
    if hashlib.sha256(data).hexdigest() != entry["sha256"]:
        raise InputError("changed since it was compiled (sha256 no longer matches the manifest's)", str(path))
    files[_contingency.FILE] = data
    try:
        obj = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not valid JSON: {exc}", str(path)) from None
    return Contingency.from_json(obj, n_drones, str(path))


def _choice(kind: type[Mode] | type[TrajectoryFormat] | type[Positioning], value: object, where: str, what: str) -> Any:
    if isinstance(value, str) and value in set(kind):
        return kind(value)
    expected = " or ".join(repr(str(k)) for k in kind)
    raise InputError(f"{what} {value!r}, expected {expected}", where)


def _limits(value: object, where: str) -> Limits:
    try:
        return Limits(float(value["vmax"]), float(value["amax"]))  # type: ignore[index]
    except (KeyError, TypeError, ValueError, MapflyError) as exc:
        raise InputError(f"limits: expected {{'vmax': m/s, 'amax': m/s²}} ({exc})", where) from None


def _tube(value: object, where: str) -> float | None:
    if value is None:
        return None
    if not isinstance(value, int | float) or isinstance(value, bool) or not value > 0 or not np.isfinite(value):
        raise InputError(f"tube: expected a radius > 0 in m or null, got {value!r}", where)
    return float(value)


def _optional(value: object, where: str, what: str) -> float | None:
    return None if value is None else _scalar(value, where, what)


def _margins(value: object, where: str) -> Margins:
    if not isinstance(value, dict):
        raise InputError("margins: expected an object", where)
    margin = value.get("margin", 0.0)
    if not isinstance(margin, int | float) or isinstance(margin, bool) or not np.isfinite(margin) or margin < 0:
        raise InputError(f"margins.margin: expected metres >= 0, got {margin!r}", where)
    names = [k for k in Margins.__dataclass_fields__ if k != "margin"]
    return Margins(float(margin), *(_optional(value.get(k), where, f"margins.{k}") for k in names))


def _timing(value: object, where: str) -> Timing:
    if value is None:
        return Timing()
    if not isinstance(value, dict):
        raise InputError("timing: expected an object", where)
    return Timing(_optional(value.get("uniform_duration"), where, "timing.uniform_duration"),
                  _optional(value.get("optimal_duration"), where, "timing.optimal_duration"),
                  int(_scalar(value.get("iterations", 0), where, "timing.iterations", int)))


def _need(obj: dict, where: str, *keys: str) -> None:
    missing = [k for k in keys if k not in obj]
    if missing:
        raise InputError(f"missing {', '.join(missing)}", where)


def _scalar(value: object, where: str, what: str, kind: type = float) -> float:
    """A finite number (`kind` int: a whole one >= 0) from the manifest, else InputError naming the field."""
    if (isinstance(value, int | float) and not isinstance(value, bool) and np.isfinite(value)
            and (kind is not int or (value == int(value) and value >= 0))):
        return kind(value)
    raise InputError(f"{what}: expected a {'whole number >= 0' if kind is int else 'finite number'}, got {value!r}",
                     where)


def _array(value: object, shape: tuple[int | None, ...], where: str, what: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{what}: expected numbers", where) from None
    if arr.size == 0 and len(shape) == 2:
        arr = arr.reshape(0, shape[1] or 0)
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)):
        raise InputError(f"{what}: expected shape {shape}, got {arr.shape}", where)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what}: expected finite numbers", where)
    return arr


def _scene(man: dict, where: str) -> Scene | None:
    if man["arena"] is None:
        return None
    try:
        arena = Box(man["arena"]["lo"], man["arena"]["hi"])
        boxes = tuple(Box(b["lo"], b["hi"]) for b in man["obstacles"])
    except (KeyError, TypeError) as exc:
        raise InputError(f"arena/obstacles: expected {{'lo': [x, y, z], 'hi': [x, y, z]}} ({exc})", where) from None
    except MapflyError as exc:
        raise InputError(f"arena/obstacles: {exc}", where) from None
    return Scene(arena, boxes, "", _pads(man.get("pads", []), where))


def _pads(pads: object, where: str) -> tuple[Pad, ...]:
    """The scene's pads: [{"at": [x, y, z], "drone": name or null}, …] (older bundles name none)."""
    if not isinstance(pads, list) or not all(isinstance(p, dict) and set(p) == {"at", "drone"} and
                                             (p["drone"] is None or isinstance(p["drone"], str)) for p in pads):
        raise InputError('pads: expected [{"at": [x, y, z], "drone": name or null}, ...]', where)
    try:
        return tuple(Pad(p["at"], p["drone"]) for p in pads)
    except MapflyError as exc:
        raise InputError(f"pads: {exc}", where) from None
