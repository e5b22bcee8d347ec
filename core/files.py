"""Files a user names: read as text or written atomically, with one clear InputError naming the file on failure.

Every output of the project goes through here (schedules, scenes, bundles, run logs, figures), so a crash or a full
disk never leaves a half-written file and a bad path is refused before any work is done.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from core.errors import InputError


def _check_writable_parent(path: str | os.PathLike[str]) -> None:
    """InputError unless something can be created beside `path`: its nearest existing ancestor is a folder in which
    a probe file can really be made (permissions, read-only or pseudo file systems such as /proc)."""
    parent = Path(path).absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(f"cannot write: {parent} is not a folder", str(path))
    try:
        fd, probe = tempfile.mkstemp(prefix=".mapfly-probe-", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"cannot write in {parent}: {exc.strerror or exc}", str(path)) from None


def check_output_file(path: str | os.PathLike[str]) -> None:
    """InputError unless a file can be written at `path`: not a folder, under a writable folder (made if missing)."""
    if Path(path).is_dir():
        raise InputError("is a folder, expected a file name to write", str(path))
    _check_writable_parent(path)


def check_output_folder(path: str | os.PathLike[str], marker: str) -> None:
    """InputError unless a folder can be (re)written at `path`: missing, or a folder holding `marker` (a previous
    output, which is replaced), under a writable folder."""
    target = Path(path)
    if target.exists() and not target.is_dir():
        raise InputError("exists and is not a folder", str(path))
    if target.is_dir() and any(target.iterdir()) and not (target / marker).is_file():
        raise InputError(f"exists and has no {marker}; refusing to replace it", str(path))
    _check_writable_parent(path)


@contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str = ".tmp") -> Iterator[Path]:
    """A temporary file name beside `path` to write to; renamed over `path` when the block ends normally, removed
    otherwise, so `path` is always either the old file or the whole new one."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix, dir=target.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, target.stat().st_mode & 0o7777 if target.exists() else 0o644)  # mkstemp makes it 0600
        os.replace(tmp, target)
    finally:
        Path(tmp).unlink(missing_ok=True)


@contextmanager
def atomic_folder(path: str | os.PathLike[str], marker: str) -> Iterator[Path]:
    """A temporary folder beside `path` to fill; it replaces `path` (an older output holding `marker`, or nothing)
    when the block ends normally and is removed otherwise."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f"{target.name}.tmp-", dir=target.parent))
    try:
        yield tmp
        old = None
        if target.exists():
            if not (target / marker).is_file():
                raise InputError(f"exists and has no {marker}; refusing to replace it", str(target))
            old = target.with_name(f"{target.name}.old-{os.getpid()}")
            os.replace(target, old)
        os.replace(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write a user's output file atomically (see `atomic_path`); a path that cannot be written is an InputError."""
    check_output_file(path)
    try:
        with atomic_path(path) as tmp:
            tmp.write_text(text, encoding="utf-8", newline="\n")
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror}", str(path)) from None


def read_text(path: str | os.PathLike[str]) -> str:
    """A user's text file, or InputError naming it (missing, unreadable, not UTF-8)."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("no such file", str(path)) from None
    except IsADirectoryError:
        raise InputError("is a folder, expected a file", str(path)) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start}), expected a text file", str(path)) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", str(path)) from None
