"""The run folder (ARCHITECTURE.md): run.json written atomically, a copy of the bundle, one state CSV per drone.

CSV rows are `t,x,y,z,vx,vy,vz`: t in seconds since the synchronised start on the PC clock, from the drone's log
timestamp mapped to the PC clock (`uploader.timing.DroneClock`); flushed at least every FLUSH_S so a crash of the
program loses less than a second of log. A log that can no longer be written (a full disk) is one warning
naming the file and stops there (`StateLog.problem`: the flight goes on and its outcome says the log is
incomplete); the run folder keeps RESERVE bytes aside so the final run.json is written even then."""

from __future__ import annotations

import datetime as dt
import errno
import json
import logging
import os
import re
import shutil
import time
from pathlib import Path
from threading import Lock
from typing import IO, Any

import numpy as np

from core.errors import InputError
from core.files import atomic_path

LOG_HEADER = "t,x,y,z,vx,vy,vz"
#: Sub-folder of a simulated run with the true states (ARCHITECTURE.md).
TRUTH_DIR = "truth"
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")
#: Longest time a received row stays in the program's buffer before it is flushed to the file.
FLUSH_S = 0.25
#: Bytes a run folder sets aside at creation (file `.reserve`), freed to write the final run.json on a full disk.
RESERVE = 64 * 1024
_RESERVE_NAME = ".reserve"

logger = logging.getLogger(__name__)


#: The link in runs/ to the newest default run folder.
LATEST = "latest"


def default_run_dir(root: str | Path = "runs") -> Path:
    """runs/<UTC timestamp>/, with a -2, -3… suffix if that folder exists already."""
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    base = Path(root) / stamp
    path, k = base, 1
    while path.exists():
        k += 1
        path = base.with_name(f"{stamp}-{k}")
    return path


def _point_latest(run: Path) -> None:
    """runs/latest → the run folder just made (replaced atomically), so that `mapfly eval runs/latest` needs no
    timestamp typed; where links cannot be made, the run goes on without it."""
    latest = run.parent / LATEST
    tmp = run.parent / f".{LATEST}.tmp-{os.getpid()}"
    try:
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(run.name, target_is_directory=True)
        tmp.replace(latest)
    except OSError as exc:
        logger.debug("no %s link: %s", latest, exc)


def write_json_atomic(path: Path, record: dict[str, Any]) -> None:
    """Write JSON to a temporary file beside `path`, then rename it over `path`."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(record, indent=2) + "\n")


class StateLog:
    """One drone's CSV log, appended from cflib's receive thread; rows with a time not after the last are dropped."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._lock = Lock()
        self.problem: str | None = None  # why the log stopped being written: it is incomplete
        self._file: IO[str] | None = None
        self._last_t = -np.inf
        self._last_flush = time.monotonic()
        self.rows = 0
        try:
            self._file = path.open("w", buffering=1 << 16)
            self._file.write(LOG_HEADER + "\n")
            self._file.flush()
        except OSError as exc:
            self._fail(exc)

    def write(self, t: float, state: np.ndarray) -> None:
        """Append a row for time t (s since the synchronised start) and state [x, y, z, vx, vy, vz]."""
        with self._lock:
            if self._file is None or self._file.closed or self.problem is not None or not t > self._last_t \
                    or not np.all(np.isfinite(state)):
                return
            self._last_t = t
            try:
                self._file.write(f"{t:.4f}," + ",".join(f"{v:.4f}" for v in state[:6]) + "\n")
                self.rows += 1
                now = time.monotonic()
                if now - self._last_flush >= FLUSH_S:
                    self._file.flush()
                    self._last_flush = now
            except OSError as exc:
                self._fail(exc)

    def close(self) -> None:
        """Flush and close (idempotent)."""
        with self._lock:
            if self._file is not None and not self._file.closed:
                try:
                    self._file.close()
                except OSError as exc:
                    self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        """The log cannot be written any more: one warning naming the file; the rows after it are dropped."""
        if self.problem is None:
            self.problem = f"log incomplete: {self.path}: {exc.strerror or exc}"
            logger.warning("%s; the flight goes on without it", self.problem)


class RunFolder:
    """A run folder being written: `bundle/` copied at creation, logs opened per drone, run.json rewritten."""

    def __init__(self, path: Path) -> None:
        self.path = path

    @classmethod
    def create(cls, path: str | Path | None, bundle_dir: str | Path) -> RunFolder:
        """Make the folder (default: runs/<UTC timestamp>/) and copy the bundle into it; refuse a non-empty one."""
        root = Path(path) if path is not None else default_run_dir()
        if root.exists() and not root.is_dir():
            raise InputError("exists and is not a folder; choose another --run-dir", str(root))
        if root.exists() and any(root.iterdir()):
            raise InputError("run folder exists and is not empty; choose another --run-dir", str(root))
        try:
            root.mkdir(parents=True, exist_ok=True)
            shutil.copytree(bundle_dir, root / "bundle")
            (root / _RESERVE_NAME).write_bytes(bytes(RESERVE))
        except OSError as exc:
            raise InputError(f"cannot create the run folder: {exc.strerror}", str(root)) from None
        if path is None:
            _point_latest(root)
        return cls(root)

    def open_log(self, name: str) -> StateLog:
        """A fresh CSV log for drone `name`: <name>.csv, characters other than letters, digits, . _ - as _."""
        return StateLog(self.path / self.log_name(name))

    def log_name(self, name: str) -> str:
        """Drone `name`'s log file name: <name>.csv, characters other than letters, digits, . _ - as _."""
        return f"{_UNSAFE.sub('_', name)}.csv"

    def write_states(self, relative: str | Path, t: np.ndarray, pos: np.ndarray, vel: np.ndarray) -> None:
        """A whole log at once (a simulation's, known after the flight), in the streamed logs' format, atomically:
        times t (k,) s since the synchronised start, positions and velocities (k, 3)."""
        rows = np.column_stack([t, pos, vel])
        body = "\n".join(",".join(f"{v:.6f}" for v in row) for row in rows)
        with atomic_path(self.path / relative) as tmp:
            tmp.write_text(f"{LOG_HEADER}\n{body}\n")

    def write_run(self, record: dict[str, Any], final: bool = True) -> None:
        """(Re)write run.json atomically; `final` (the run's last word) first frees the reserve, and a full disk
        frees it too, so the last run.json gets written even when the logs filled the disk."""
        reserve = self.path / _RESERVE_NAME
        if final:
            reserve.unlink(missing_ok=True)
        try:
            write_json_atomic(self.path / "run.json", record)
        except OSError as exc:
            if exc.errno != errno.ENOSPC or not reserve.exists():
                raise
            reserve.unlink()
            write_json_atomic(self.path / "run.json", record)
