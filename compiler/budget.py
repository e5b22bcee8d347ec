"""Memory budget: fit each drone's trajectory into its 4096-byte trajectory memory.

Exact merges first (consecutive holds at one point become one piece); poly4d when ≤ 31 pieces remain, else the
compressed format (degree-7 Bézier in int16 mm, ms durations). The chosen bytes are parsed back so the verifier
checks exactly what is uploaded. A plan that still does not fit is an InfeasibleError saying by how much.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from compiler.errors import InfeasibleError
from core.errors import ModelError
from core.trajectory import MAX_POLY4D_PIECES, MEMORY_BYTES, POLY4D_BYTES, Trajectory, TrajectoryFormat

#: Longest compressed segment (u16 milliseconds).
MAX_SEGMENT_S = 65.535


@dataclass(frozen=True, eq=False)
class Packed:
    """Upload-ready bytes of one drone, their format, piece count and the trajectory they decode to."""

    format: TrajectoryFormat
    data: bytes
    n_pieces: int
    trajectory: Trajectory


def merge_holds(traj: Trajectory) -> Trajectory:
    """Join consecutive pieces that hold the same point (all derivatives zero) into one; exact."""
    c, d = traj.coeffs, traj.durations
    still = np.all(np.abs(c[:, :, 1:]) <= 1e-12, axis=(1, 2))
    keep_c, keep_d = [c[0]], [d[0]]
    for k in range(1, traj.n_pieces):
        if still[k] and still[k - 1] and np.allclose(c[k, :, 0], keep_c[-1][:, 0], rtol=0, atol=1e-12):
            keep_d[-1] += d[k]
        else:
            keep_c.append(c[k])
            keep_d.append(d[k])
    return Trajectory(np.array(keep_c), np.array(keep_d))


def _split_long_holds(traj: Trajectory) -> Trajectory:
    """Split pieces longer than a compressed segment can say (only holds can be that long here)."""
    cs, ds = [], []
    for c, d in zip(traj.coeffs, traj.durations, strict=True):
        parts = int(np.ceil(d / MAX_SEGMENT_S - 1e-12))
        if parts > 1 and np.all(np.abs(c[:, 1:]) <= 1e-12):
            ms = round(d * 1000)
            cuts = np.linspace(0, ms, parts + 1).round().astype(int)
            for a, b in itertools.pairwise(cuts):
                cs.append(c)
                ds.append((b - a) / 1000)
        else:
            cs.append(c)
            ds.append(d)
    return Trajectory(np.array(cs), np.array(ds))


def pack(traj: Trajectory, name: str) -> Packed:
    """Choose the format for one drone and return the bytes and what they decode to."""
    merged = merge_holds(traj)
    if merged.n_pieces <= MAX_POLY4D_PIECES:
        data = merged.poly4d_bytes()
        decoded = Trajectory.from_poly4d_bytes(data, merged.n_pieces)
        return Packed(TrajectoryFormat.POLY4D, data, merged.n_pieces, decoded)
    merged = _split_long_holds(merged)
    if np.any(merged.durations > MAX_SEGMENT_S):
        longest = merged.durations.max()
        raise InfeasibleError(f"a moving piece lasts {longest:.3f} s, more than a compressed segment (65.535 s)", name)
    try:
        data = merged.compressed_bytes()
    except ModelError as exc:
        raise InfeasibleError(f"cannot be stored compressed: {exc.reason}", name) from None
    if len(data) > MEMORY_BYTES:
        raise InfeasibleError(
            f"trajectory needs {len(data)} bytes in the compressed format ({merged.n_pieces} segments); "
            f"the memory holds {MEMORY_BYTES}: over by {len(data) - MEMORY_BYTES} bytes (poly4d would need "
            f"{merged.n_pieces * POLY4D_BYTES} bytes for {merged.n_pieces} pieces, at most {MAX_POLY4D_PIECES})",
            name,
        )
    return Packed(TrajectoryFormat.COMPRESSED, data, merged.n_pieces, Trajectory.from_compressed_bytes(data))
