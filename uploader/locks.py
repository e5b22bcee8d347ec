"""Exclusive access to drones: a flight holds an fcntl lock per URI (a file in the runtime folder) from connect to
disconnect, and a second flight asking for a held URI is refused, naming the process that holds it.

The kernel frees a lock when every process holding it has exited, however it exited (a crash, SIGKILL): nothing
stale is left. A watchdog that inherits the lock files (`uploader.watchdog`) keeps the drones locked until it has
landed them. `mapfly land` and `mapfly stop` take no lock: they must reach drones another process is flying."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import os
import re
import tempfile
from collections.abc import Sequence
from pathlib import Path

#: Environment variable naming the folder of the lock files (default: $XDG_RUNTIME_DIR/mapfly, else
#: <tmp>/mapfly-<uid>); the test suite gives each test its own.
RUNTIME_ENV = "MAPFLY_RUNTIME_DIR"
_UNSAFE = re.compile(r"[^A-Za-z0-9.-]+")


def runtime_dir() -> Path:
    """The folder of the lock files (made on first use, private to the user)."""
    given = os.environ.get(RUNTIME_ENV)
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    folder = Path(given) if given else Path(xdg) / "mapfly" if xdg else Path(tempfile.gettempdir()) / \
        f"mapfly-{os.getuid()}"
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    return folder


def lock_path(uri: str, folder: Path | None = None) -> Path:
    """The lock file of a URI: its characters made safe for a file name, and a digest so distinct URIs differ."""
    digest = hashlib.sha256(uri.encode()).hexdigest()[:12]
    return (folder or runtime_dir()) / f"{_UNSAFE.sub('_', uri)[:80]}-{digest}.lock"


class UriLocks:
    """Locks held on drone URIs; `fds` are the open lock files (a child given them holds the locks too)."""

    def __init__(self, fds: dict[str, int]) -> None:
        self.fds = dict(fds)

    @classmethod
    def acquire(cls, uris: Sequence[str], folder: Path | None = None) -> tuple[UriLocks, dict[str, str]]:
        """Lock every URI that is free, without waiting; returns the locks taken and, per URI another process
        holds, why it is refused (naming that process)."""
        fds: dict[str, int] = {}
        taken: dict[str, str] = {}
        for uri in dict.fromkeys(uris):
            path = lock_path(uri, folder)
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EACCES):
                    os.close(fd)
                    raise
                holder = os.read(fd, 64).decode(errors="replace").strip() or "unknown"
                os.close(fd)
                taken[uri] = (f"another mapfly go (pid {holder}) is flying this drone (lock {path}); wait for it to "
                              "land, or land it with `mapfly land`")
                continue
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            fds[uri] = fd
        return cls(fds), taken

    def release(self) -> None:
        """Close the lock files (idempotent); the locks are free once no child holds them either."""
        for fd in self.fds.values():
            with contextlib.suppress(OSError):
                os.close(fd)
        self.fds = {}
