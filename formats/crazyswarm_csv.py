"""Crazyswarm trajectory CSV: header `duration,x^0..x^7,y^0..,z^0..,yaw^0..`, one row per piece (raw seconds)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.errors import InputError
from core.files import read_text
from core.trajectory import Trajectory

AXES = ("x", "y", "z", "yaw")
HEADER = ["duration"] + [f"{a}^{j}" for a in AXES for j in range(8)]


def format_rows(rows: np.ndarray) -> str:
    """CSV text for rows (k, 33) = [duration, 32 coefficients], full float precision."""
    lines = [",".join(HEADER)]
    lines += [",".join(repr(float(v)) for v in row) for row in np.asarray(rows, dtype=float)]
    return "\n".join(lines) + "\n"


def parse_rows(text: str, file: str) -> np.ndarray:
    """Rows (k, 33) from CSV text; a bad header or row raises InputError naming the file and line."""
    lines = text.splitlines()
    if not lines or [h.strip() for h in lines[0].split(",")] != HEADER:
        raise InputError(f"expected the Crazyswarm header {','.join(HEADER[:3])},…,yaw^7", file, 1)
    rows = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        try:
            values = [float(v) for v in line.split(",")]
        except ValueError:
            raise InputError("expected 33 comma-separated numbers", file, n) from None
        if len(values) != len(HEADER) or not np.all(np.isfinite(values)):
            raise InputError(f"expected 33 finite numbers, got {len(values)} fields", file, n)
        if values[0] <= 0:
            raise InputError(f"expected a positive piece duration, got {values[0]}", file, n)
        rows.append(values)
    if not rows:
        raise InputError("expected at least one piece", file, len(lines))
    return np.array(rows)


def format_trajectory(trajectory: Trajectory) -> str:
    """The CSV text of a trajectory: its pieces' durations and power-basis coefficients, as Crazyswarm writes."""
    k = trajectory.n_pieces
    return format_rows(np.concatenate([trajectory.durations[:, None], trajectory.coeffs.reshape(k, 32)], axis=1))


def read_trajectory(path: str | Path) -> Trajectory:
    """Read a Crazyswarm trajectory CSV; bad content raises InputError with file and line."""
    rows = parse_rows(read_text(path), str(path))
    return Trajectory(rows[:, 1:].reshape(len(rows), 4, 8), rows[:, 0])
