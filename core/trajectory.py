"""One drone's trajectory: degree-7 pieces in x, y, z, yaw with the firmware's poly4d semantics (raw seconds).

Packing follows crazyflie-firmware: poly4d = 33 float32 per piece (x c0..c7, y, z, yaw, duration); compressed
(pptraj_compressed.c) = start (x, y, z mm, yaw 0.1° as int16), then segments [types u8, duration ms u16, int16
control points], 2 type bits per axis (x bits 0-1 … yaw bits 6-7): 0 constant, 1 linear, 2 cubic, 3 degree-7
Bézier, the first control point omitted (it is the previous end); a zero-duration segment ends the data.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import StrEnum
from math import factorial

import numpy as np

from core import bezier
from core.errors import InputError, ModelError

POLY4D_FLOATS = 33
POLY4D_BYTES = 4 * POLY4D_FLOATS
MEMORY_BYTES = 4096
MAX_POLY4D_PIECES = MEMORY_BYTES // POLY4D_BYTES  # 31
_START = struct.Struct("<hhhh")
_HEADER = struct.Struct("<BH")
MM = 1000.0
DECIDEG = 1800.0 / np.pi  # stored yaw unit: 0.1 degree
_COUNTS = (0, 1, 3, 7)
_SIZE = bezier.SIZE
# _FALL[d, k] = k! / (k - d)! for k >= d: factor of t^(k-d) in the d-th derivative of t^k.
_FALL = np.array([[factorial(k) / factorial(k - d) if k >= d else 0.0 for k in range(_SIZE)] for d in range(5)])


class TrajectoryFormat(StrEnum):
    """How a trajectory is stored in the drone's memory (the firmware's two layouts)."""

    POLY4D = "poly4d"
    COMPRESSED = "compressed"


class Mode(StrEnum):
    """How a schedule became trajectories: smoothed (QP + time warp) or the schedule's own straight segments."""

    SMOOTH = "smooth"
    LINEAR = "linear"


def _powers(tau: np.ndarray) -> np.ndarray:
    """(n, 8): tau^0 … tau^7 of local times tau (n,)."""
    return np.cumprod(np.concatenate([np.ones((len(tau), 1)), np.repeat(tau[:, None], _SIZE - 1, axis=1)], axis=1),
                      axis=1)


def _derivative_rows(powers: np.ndarray, order: int) -> np.ndarray:
    """(n, 8): the power basis' `order`-th derivative from `_powers` rows (coefficient rows dot it give the value)."""
    rows = np.zeros_like(powers)
    rows[:, order:] = _FALL[order, order:] * powers[:, : _SIZE - order]
    return rows


def power_basis(tau: np.ndarray, order: int) -> np.ndarray:
    """(n, 8): the `order`-th derivative (0..4) of the power basis t^0 … t^7 at local times tau (n,)."""
    return _derivative_rows(_powers(np.asarray(tau, dtype=float)), order)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Piecewise polynomial: coeffs (k, 4, 8) ascending powers of seconds since each piece's start, durations (k,)."""

    coeffs: np.ndarray
    durations: np.ndarray

    def __post_init__(self) -> None:
        c = np.array(self.coeffs, dtype=float)
        d = np.array(self.durations, dtype=float).reshape(-1)
        if c.ndim != 3 or c.shape[1:] != (4, _SIZE) or len(c) != len(d) or len(d) == 0:
            raise ModelError(f"trajectory: expected coeffs (k, 4, 8) and durations (k,), k >= 1, got {c.shape}")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(d)) and np.all(d > 0)):
            raise ModelError("trajectory: expected finite coefficients and positive durations")
        c.setflags(write=False)
        d.setflags(write=False)
        object.__setattr__(self, "coeffs", c)
        object.__setattr__(self, "durations", d)

    @property
    def n_pieces(self) -> int:
        return len(self.durations)

    @property
    def duration(self) -> float:
        """Total flight time (s)."""
        return float(self.durations.sum())

    @property
    def starts(self) -> np.ndarray:
        """Start time of each piece and the end time, (k + 1,)."""
        return np.concatenate([[0.0], np.cumsum(self.durations)])

    @property
    def start(self) -> np.ndarray:
        """Position (3,) at t = 0."""
        return self.coeffs[0, :3, 0].copy()

    @property
    def end(self) -> np.ndarray:
        """Position (3,) at the end (held afterwards)."""
        return self.eval(np.array([self.duration]))[0, :3]

    def eval(self, t: float | np.ndarray, order: int = 0) -> np.ndarray:
        """Value of the `order`-th derivative (0..4) at times t: (len(t), 4) for x, y, z, yaw.

        Before 0 and after the end the trajectory holds its first / last point with zero derivatives; at exactly
        the end time the last piece is evaluated at its full duration."""
        return self.eval_orders(t, (order,))[0]

    def eval_orders(self, t: float | np.ndarray, orders: tuple[int, ...], axes: int = 4) -> list[np.ndarray]:
        """`eval` for several derivative orders at once, (len(t), axes) each (the first `axes` of x, y, z, yaw)."""
        if not all(0 <= order <= 4 for order in orders):
            raise InputError(f"order: expected derivative orders 0..4, got {orders}")
        ts = np.atleast_1d(np.asarray(t, dtype=float))
        starts = self.starts
        k = np.clip(np.searchsorted(starts, ts, side="right") - 1, 0, self.n_pieces - 1)
        tau = np.clip(ts - starts[k], 0.0, self.durations[k])
        powers = _powers(tau)
        coeffs = self.coeffs[k, :axes]
        outside = (ts < 0) | (ts > starts[-1])
        out = []
        for order in orders:
            value = np.einsum("nak,nk->na", coeffs, _derivative_rows(powers, order))
            if order > 0:
                value[outside] = 0.0
            out.append(value)
        return out

    # Bézier form -------------------------------------------------------------------------------------------
    @classmethod
    def from_bezier(cls, ctrl: np.ndarray, durations: np.ndarray) -> Trajectory:
        """From Bernstein control points (k, 4, 8) per piece (each piece on [0, duration])."""
        d = np.asarray(durations, dtype=float).reshape(-1)
        return cls(bezier.to_power(np.asarray(ctrl, dtype=float), d), d)

    def to_bezier(self) -> np.ndarray:
        """Bernstein control points (k, 4, 8)."""
        return bezier.from_power(self.coeffs, self.durations)

    # poly4d ------------------------------------------------------------------------------------------------
    def poly4d_bytes(self) -> bytes:
        """The firmware poly4d layout: per piece 32 float32 coefficients then the float32 duration."""
        rows = np.concatenate([self.coeffs.reshape(self.n_pieces, 32), self.durations[:, None]], axis=1)
        return rows.astype("<f4").tobytes()

    @classmethod
    def from_poly4d_bytes(cls, data: bytes, n_pieces: int) -> Trajectory:
        """Parse `n_pieces` poly4d pieces from the start of `data` (float32 values, as the firmware sees them)."""
        need = n_pieces * POLY4D_BYTES
        if n_pieces < 1 or len(data) < need:
            raise ModelError(f"poly4d: expected {need} bytes for {n_pieces} pieces, got {len(data)}")
        raw = np.frombuffer(bytes(data[:need]), dtype="<f4").astype(float).reshape(n_pieces, POLY4D_FLOATS)
        return cls(raw[:, :32].reshape(n_pieces, 4, _SIZE), raw[:, 32])

    # compressed --------------------------------------------------------------------------------------------
    def compressed_bytes(self) -> bytes:
        """The firmware compressed format (ends with a zero-duration segment). Durations must be whole ms.

        Per axis the smallest exact type is chosen: constant when all quantised control points equal the previous
        end, linear when the piece is a straight constant-velocity move, else degree-7 Bézier."""
        ms = np.rint(self.durations * 1000.0)
        if np.any(np.abs(ms - self.durations * 1000.0) > 1e-6) or np.any(ms > 65535):
            raise ModelError("compressed: piece durations must be whole milliseconds of at most 65.535 s")
        ctrl = self.to_bezier()
        scale = np.array([MM, MM, MM, DECIDEG])
        q = np.rint(ctrl * scale[None, :, None])
        if np.any(np.abs(q) > 32767):
            raise ModelError("compressed: a coordinate exceeds the int16 range (±32.767 m or ±327.67°)")
        q = q.astype(np.int64)
        out = bytearray(_START.pack(*(int(v) for v in q[0, :, 0])))
        prev = q[0, :, 0].copy()
        linear = bezier.elevate_linear(ctrl[:, :, 0], ctrl[:, :, -1])
        is_linear = np.all(np.abs(linear - ctrl) <= 1e-9 * (1.0 + np.abs(ctrl)), axis=2)
        for k in range(self.n_pieces):
            types = 0
            payload: list[int] = []
            for a in range(4):
                pts = q[k, a]
                if np.all(pts == prev[a]):
                    kind = 0
                elif is_linear[k, a]:
                    kind, payload = 1, [*payload, int(pts[-1])]
                else:
                    kind, payload = 3, payload + [int(v) for v in pts[1:]]
                types |= kind << (2 * a)
                prev[a] = pts[-1]
            out += _HEADER.pack(types, int(ms[k]))
            out += struct.pack(f"<{len(payload)}h", *payload)
        out += _HEADER.pack(0, 0)
        return bytes(out)

    @classmethod
    def from_compressed_bytes(cls, data: bytes) -> Trajectory:
        """Decode the compressed format exactly as the firmware chains it (each piece starts at the previous end)."""
        buf = bytes(data)
        if len(buf) < _START.size:
            raise ModelError("compressed: shorter than its start record")
        scale = np.array([MM, MM, MM, DECIDEG])
        prev = np.array(_START.unpack_from(buf, 0), dtype=float) / scale
        ptr = _START.size
        ctrls, durations = [], []
        while True:
            if ptr + _HEADER.size > len(buf):
                raise ModelError("compressed: data ends without a zero-duration terminator")
            types, dur_ms = _HEADER.unpack_from(buf, ptr)
            ptr += _HEADER.size
            if dur_ms == 0:
                break
            piece = np.empty((4, _SIZE))
            for a in range(4):
                count = _COUNTS[(types >> (2 * a)) & 3]
                if ptr + 2 * count > len(buf):
                    raise ModelError("compressed: a segment runs past the end of the data")
                pts = np.frombuffer(buf, dtype="<i2", count=count, offset=ptr).astype(float) / scale[a]
                ptr += 2 * count
                piece[a] = _elevate(np.concatenate([[prev[a]], pts]))
                prev[a] = piece[a, -1]
            ctrls.append(piece)
            durations.append(dur_ms / 1000.0)
        if not ctrls:
            raise ModelError("compressed: no segments")
        return cls.from_bezier(np.array(ctrls), np.array(durations))


def _elevate(points: np.ndarray) -> np.ndarray:
    """Degree-elevate Bézier control points of degree 0, 1 or 3 to degree 7 (exact)."""
    n = len(points) - 1
    if n == bezier.DEGREE:
        return points
    if n == 0:
        return np.full(_SIZE, points[0])
    # Evaluate the low-degree curve at the power basis and convert: exact for polynomials of degree <= 7.
    mono = np.zeros(_SIZE)
    for j in range(n + 1):
        mono[j] = sum(
            factorial(n) / (factorial(i) * factorial(j - i) * factorial(n - j)) * (-1) ** (j - i) * points[i]
            for i in range(j + 1)
        )
    return bezier.MONOMIAL_TO_BERNSTEIN @ mono
