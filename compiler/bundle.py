"""Bundle I/O (the compiler → uploader/analysis contract in ARCHITECTURE.md): a folder written atomically.

BUNDLE/manifest.json, <drone>.csv (Crazyswarm CSV of the flown pieces), <drone>.bin (bytes for trajectory memory at
offset 0). `read_bundle` checks everything it reads and raises InputError naming the file on any defect. The
manifest carries a sha256 of each drone's .bin and digests of its own content (`seal`), so a bundle changed after
it was compiled can be told (`compiler.recheck`).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from compiler import csvio
from compiler.pipeline import CompileResult, DroneResult
from compiler.trajectory import MEMORY_BYTES, Trajectory
from mapf.errors import InputError, MapflyError
from mapf.model import Box, Pad, Scene

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
_SAFE = re.compile(r"^[A-Za-z0-9_.-]+$")


@dataclass(frozen=True, eq=False)
class Bundle:
    """A read bundle: its folder, manifest, drones, shared duration, time warp knots, hash and scene (or None)."""

    path: Path
    manifest: dict
    drones: tuple[DroneResult, ...]  # as compiled: the same record the compiler wrote
    duration: float
    time_warp: np.ndarray
    sha256: str
    scene: Scene | None


def _file_stem(name: str, index: int) -> str:
    return name if _SAFE.match(name) and name not in (".", "..") and name != "manifest" else f"drone{index}"


def _num(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def manifest_of(result: CompileResult) -> dict:
    """The manifest.json content of a compile result."""
    v = result.verification
    scene = result.scene
    drones = []
    for i, d in enumerate(result.drones):
        stem = _file_stem(d.name, i)
        drones.append(
            {
                "name": d.name,
                "uri": d.uri,
                "body_radii": [float(r) for r in d.body_radii],
                "obstacle_radius": float(d.obstacle_radius),
                "start": [float(x) for x in d.start],
                "goal": [float(x) for x in d.goal],
                "format": d.format,
                "pieces": d.n_pieces,
                "bytes": len(d.data),
                "sha256": hashlib.sha256(d.data).hexdigest(),
                "csv": f"{stem}.csv",
                "bin": f"{stem}.bin",
                "schedule": [[float(x) for x in row] for row in d.schedule],
            }
        )
    notes = []
    if result.mode == "linear":
        notes.append("linear baseline: unsmoothed, velocity steps at every corner (accelerations unbounded)")
    if result.tube is not None:
        notes.append(f"free space unknown: every piece kept within {result.tube} m of its scheduled segment")
    return {
        "format_version": FORMAT_VERSION,
        "mode": result.mode,
        "schedule_sha256": result.schedule_sha256,
        "makespan": float(result.makespan),
        "duration": float(result.duration),
        "limits": {"vmax": result.limits.vmax, "amax": result.limits.amax},
        "arena": None if scene is None else {"lo": scene.arena.lo.tolist(), "hi": scene.arena.hi.tolist()},
        "obstacles": [] if scene is None else [{"lo": b.lo.tolist(), "hi": b.hi.tolist()} for b in scene.obstacles],
        **({"pads": [{"at": p.position.tolist(), "drone": p.drone} for p in scene.pads]}
           if scene is not None and scene.pads else {}),
        "tube": result.tube,
        "margins": {
            "margin": float(v.margin),
            "min_separation": _num(v.min_separation),
            "separation_margin_m": _num(v.separation_m),
            "min_clearance": _num(v.min_clearance),
            "max_velocity_jump": _num(v.max_jump),
            "max_accel_jump": _num(v.max_accel_jump),
            "max_speed": _num(v.max_speed),
            "max_accel": _num(v.max_accel),
        },
        "time_warp": [[float(s), float(t)] for s, t in result.time_warp],
        "timing": {
            "uniform_duration": _num(result.uniform_duration),
            "optimal_duration": _num(result.optimal_duration),
            "iterations": result.iterations,
        },
        "notes": notes,
        "drones": drones,
    }


def write_bundle(result: CompileResult, path: str | Path) -> Path:
    """Write the bundle folder atomically: into BUNDLE.tmp-*, then renamed over `path` (replacing an old one)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    manifest = seal(manifest_of(result))
    tmp = Path(tempfile.mkdtemp(prefix=f"{target.name}.tmp-", dir=target.parent))
    try:
        for entry, d in zip(manifest["drones"], result.drones, strict=True):
            (tmp / entry["csv"]).write_text(csvio.format_rows(d.trajectory.to_csv_rows()))
            (tmp / entry["bin"]).write_bytes(d.data)
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
        old = None
        if target.exists():
            if not (target / MANIFEST).is_file():
                raise InputError("exists and is not a bundle; refusing to replace it", str(target))
            old = target.with_name(f"{target.name}.old-{os.getpid()}")
            os.replace(target, old)
        os.replace(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target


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
    if man["mode"] not in ("smooth", "linear"):
        raise InputError(f"mode {man['mode']!r}, expected 'smooth' or 'linear'", where)
    warp = _array(man["time_warp"], (None, 2), where, "time_warp")
    if len(warp) < 2 or np.any(np.diff(warp, axis=0) <= 0):
        raise InputError("time_warp: expected at least two strictly increasing knots", where)
    scene = _scene(man, where)
    files: dict[str, bytes] = {}
    drones = []
    if not isinstance(man["drones"], list) or not man["drones"]:
        raise InputError("drones: expected a non-empty list", where)
    for k, d in enumerate(man["drones"]):
        dw = f"{where} (drone #{k})"
        if not isinstance(d, dict):
            raise InputError("expected an object per drone", dw)
        _need(d, dw, "name", "uri", "body_radii", "obstacle_radius", "start", "goal", "format", "pieces", "bytes",
              "csv", "bin", "schedule")
        for key in ("csv", "bin"):
            if not isinstance(d[key], str) or not _SAFE.match(d[key]):
                raise InputError(f"{key}: expected a plain file name, got {d[key]!r}", dw)
        bpath = root / d["bin"]
        try:
            data = bpath.read_bytes()
            files[d["bin"]] = data
            files[d["csv"]] = (root / d["csv"]).read_bytes()
        except OSError as exc:
            raise InputError(f"cannot read: {exc.strerror}", exc.filename) from None
        if len(data) != d["bytes"] or len(data) > MEMORY_BYTES:
            raise InputError(f"{len(data)} bytes, manifest says {d['bytes']} (memory holds {MEMORY_BYTES})", str(bpath))
        try:
            if d["format"] == "poly4d":
                pieces = _scalar(d["pieces"], dw, "pieces", int)
                if len(data) != pieces * 132:
                    raise InputError(f"{len(data)} bytes for {d['pieces']} poly4d pieces", str(bpath))
                traj = Trajectory.from_poly4d_bytes(data, pieces)
            elif d["format"] == "compressed":
                traj = Trajectory.from_compressed_bytes(data)
            else:
                raise InputError(f"format {d['format']!r}, expected 'poly4d' or 'compressed'", dw)
        except MapflyError as exc:
            if isinstance(exc, InputError) and exc.file is not None:
                raise
            raise InputError(str(exc), str(bpath)) from None
        drones.append(
            DroneResult(
                name=str(d["name"]),
                uri=d["uri"] if isinstance(d["uri"], str) else None,
                body_radii=_array(d["body_radii"], (3,), dw, "body_radii"),
                obstacle_radius=_scalar(d["obstacle_radius"], dw, "obstacle_radius"),
                start=_array(d["start"], (3,), dw, "start"),
                goal=_array(d["goal"], (3,), dw, "goal"),
                format=d["format"],
                n_pieces=_scalar(d["pieces"], dw, "pieces", int),
                data=data,
                trajectory=traj,
                schedule=_array(d["schedule"], (None, 8), dw, "schedule"),
            )
        )
    return Bundle(
        path=root,
        manifest=man,
        drones=tuple(drones),
        duration=_scalar(man["duration"], where, "duration"),
        time_warp=warp,
        sha256=bundle_sha256(raw, files),
        scene=scene,
    )


def _need(obj: dict, where: str, *keys: str) -> None:
    missing = [k for k in keys if k not in obj]
    if missing:
        raise InputError(f"missing {', '.join(missing)}", where)


def _scalar(value: object, where: str, what: str, kind: type = float) -> float:
    """A finite number (`kind` int: a whole one >= 0) from the manifest, else InputError naming the field."""
    ok = isinstance(value, int | float) and not isinstance(value, bool) and np.isfinite(value)
    if not ok or (kind is int and (value != int(value) or value < 0)):
        raise InputError(f"{what}: expected a {'whole number >= 0' if kind is int else 'finite number'}, got "
                         f"{value!r}", where)
    return kind(value)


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
