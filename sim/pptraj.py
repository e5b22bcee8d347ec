"""Piecewise polynomial trajectories with the firmware's semantics (pptraj.c, pptraj_compressed.c).

A trajectory is a tuple of `Piece`s: coefficients (4, 8) for x, y, z, yaw in ascending powers of the time since
the piece's start (seconds, no normalisation; yaw in rad) and a duration. The planner turns a trajectory plus
time scale, shift and direction into `Segment`s, polynomials with an absolute time origin, which `evaluate`
turns into set-points for many drones at once.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from math import factorial

import numpy as np

DEGREE = 7
SIZE = DEGREE + 1
AXES = 4  # x, y, z, yaw
POLY4D_FLOATS = AXES * SIZE + 1  # 32 coefficients then the duration
POLY4D_BYTES = 4 * POLY4D_FLOATS  # 132

COMPRESSED_START = struct.Struct("<hhhh")  # x, y, z in mm, yaw in 0.1°
COMPRESSED_HEADER = struct.Struct("<BH")  # 2 bits per axis storage type, duration in ms
DISTANCE_SCALE = 1000.0  # stored distances are mm
ANGLE_SCALE = 1800.0 / np.pi  # stored angles are 0.1°
DURATION_SCALE = 1000.0  # stored durations are ms
CONTROL_POINTS_BY_TYPE = (0, 1, 3, 7)  # constant, linear, cubic Bézier, degree-7 Bézier

_POWERS = np.arange(SIZE)
# _FALLING[d, k] = k! / (k - d)!  (0 where k < d): the factor of t^(k-d) in the d-th derivative of t^k.
_FALLING = np.array([[factorial(k) / factorial(k - d) if k >= d else 0.0 for k in range(SIZE)] for d in range(4)])
_EXPONENTS = np.maximum(_POWERS[None, :] - np.arange(4)[:, None], 0)


class TrajectoryFormatError(ValueError):
    """Trajectory memory that does not hold a valid trajectory (out of bounds, truncated)."""


@dataclass(frozen=True)
class Piece:
    """One poly4d piece: coefficients (4, 8) of x, y, z (m) and yaw (rad), ascending powers of seconds."""

    coeffs: np.ndarray
    duration: float


@dataclass(frozen=True)
class Segment:
    """A polynomial (4, 8) to evaluate at `t - origin` (s), valid for absolute times up to `until` (s)."""

    coeffs: np.ndarray
    origin: float
    until: float


@dataclass(frozen=True)
class Flat:
    """Flat outputs and derivatives of many drones: positions (n, 3) m and derivatives, yaw (n,) rad, yaw rate."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    jerk: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray


def evaluate(coeffs: np.ndarray, tau: np.ndarray) -> Flat:
    """Evaluate polynomials (n, 4, 8) at local times (n,) with derivatives up to jerk, vectorised."""
    tau = np.asarray(tau, dtype=float)
    basis = _FALLING[None, :, :] * tau[:, None, None] ** _EXPONENTS[None, :, :]  # (n, 4 orders, 8)
    values = np.einsum("nak,ndk->nda", coeffs, basis)  # (n, 4 orders, 4 axes)
    return Flat(
        pos=values[:, 0, :3],
        vel=values[:, 1, :3],
        acc=values[:, 2, :3],
        jerk=values[:, 3, :3],
        yaw=values[:, 0, 3],
        yaw_rate=values[:, 1, 3],
    )


def evaluate_one(coeffs: np.ndarray, tau: float) -> Flat:
    """Evaluate a single polynomial (4, 8) at local time `tau` (arrays keep a leading axis of 1)."""
    return evaluate(coeffs[None], np.array([tau]))


def stretch_time(coeffs: np.ndarray, scale: float) -> np.ndarray:
    """p(t) → p(t / scale): a scale > 1 makes the piece take longer (firmware polystretchtime)."""
    return coeffs * (1.0 / scale) ** _POWERS


def reflect(coeffs: np.ndarray) -> np.ndarray:
    """p(t) → p(-t) (firmware polyreflect), used to fly pieces backwards."""
    return coeffs * np.where(_POWERS % 2 == 1, -1.0, 1.0)


def shifted(coeffs: np.ndarray, offset: np.ndarray, yaw: float = 0.0) -> np.ndarray:
    """Add a constant offset to x, y, z (m) and yaw (rad)."""
    out = coeffs.copy()
    out[:3, 0] += offset
    out[3, 0] += yaw
    return out


def rotated_z(coeffs: np.ndarray, angle: float) -> np.ndarray:
    """Rotate the x, y polynomials by `angle` rad about z and add it to yaw (firmware traj_eval_transform)."""
    c, s = np.cos(angle), np.sin(angle)
    out = coeffs.copy()
    out[0] = c * coeffs[0] - s * coeffs[1]
    out[1] = s * coeffs[0] + c * coeffs[1]
    out[3, 0] += angle
    return out


def constant(pos: np.ndarray, yaw: float) -> np.ndarray:
    """Polynomial (4, 8) that holds a position and yaw with zero derivatives."""
    out = np.zeros((AXES, SIZE))
    out[:3, 0] = pos
    out[3, 0] = yaw
    return out


def bezier_to_poly(points: np.ndarray, duration: float) -> np.ndarray:
    """Power-basis coefficients (8,) in seconds of a Bézier curve with 1–8 control points over `duration`."""
    points = np.asarray(points, dtype=float)
    out = np.zeros(SIZE)
    if len(points) == 1:
        out[0] = points[0]
        return out
    if len(points) == 2:
        out[0], out[1] = points[0], (points[1] - points[0]) / duration
        return out
    n = len(points) - 1
    for j in range(n + 1):
        total = sum((-1) ** (j - i) * points[i] / (factorial(i) * factorial(j - i)) for i in range(j + 1))
        out[j] = total * factorial(n) / factorial(n - j)
    return out * (1.0 / duration) ** _POWERS


def pack_poly4d(pieces: Sequence[Piece]) -> bytes:
    """Trajectory-memory bytes of poly4d pieces: 33 little-endian float32 each (cflib Poly4D.pack layout)."""
    rows = [np.append(np.asarray(p.coeffs, dtype=float).reshape(AXES * SIZE), p.duration) for p in pieces]
    return np.asarray(rows, dtype="<f4").tobytes()


def parse_poly4d(memory: bytes | bytearray, offset: int, n_pieces: int) -> tuple[Piece, ...]:
    """Read `n_pieces` poly4d pieces (132 bytes each) starting at byte `offset` of trajectory memory."""
    end = offset + n_pieces * POLY4D_BYTES
    if n_pieces < 1 or offset < 0 or end > len(memory):
        raise TrajectoryFormatError(f"{n_pieces} poly4d pieces at offset {offset} exceed {len(memory)} bytes")
    raw = np.frombuffer(bytes(memory[offset:end]), dtype="<f4").astype(float).reshape(n_pieces, POLY4D_FLOATS)
    return tuple(Piece(coeffs=row[:-1].reshape(AXES, SIZE), duration=float(row[-1])) for row in raw)


def parse_compressed(memory: bytes | bytearray, offset: int) -> tuple[Piece, ...]:
    """Decode a compressed trajectory at `offset` into poly4d pieces, ending at the first zero-duration piece.

    Each piece starts where the previous one ended (its first control point is omitted in storage), exactly as
    piecewise_compressed_update_current_poly4d chains them.
    """
    buf = bytes(memory)
    if offset < 0 or offset + COMPRESSED_START.size > len(buf):
        raise TrajectoryFormatError(f"compressed trajectory at offset {offset} is out of memory")
    start = COMPRESSED_START.unpack_from(buf, offset)
    previous = np.array([start[0] / DISTANCE_SCALE, start[1] / DISTANCE_SCALE, start[2] / DISTANCE_SCALE,
                         start[3] / ANGLE_SCALE])
    ptr = offset + COMPRESSED_START.size
    pieces: list[Piece] = []
    while True:
        if ptr + COMPRESSED_HEADER.size > len(buf):
            raise TrajectoryFormatError("compressed trajectory runs past the end of memory")
        kinds, duration_ms = COMPRESSED_HEADER.unpack_from(buf, ptr)
        ptr += COMPRESSED_HEADER.size
        if duration_ms == 0:
            break
        duration = duration_ms / DURATION_SCALE
        coeffs = np.zeros((AXES, SIZE))
        for axis in range(AXES):
            count = CONTROL_POINTS_BY_TYPE[(kinds >> (2 * axis)) & 0x03]
            if ptr + 2 * count > len(buf):
                raise TrajectoryFormatError("compressed trajectory runs past the end of memory")
            stored = np.frombuffer(buf, dtype="<i2", count=count, offset=ptr).astype(float)
            ptr += 2 * count
            scale = ANGLE_SCALE if axis == 3 else DISTANCE_SCALE
            points = np.concatenate([[previous[axis]], stored / scale])
            coeffs[axis] = bezier_to_poly(points, duration)
            previous[axis] = points[-1]
        pieces.append(Piece(coeffs=coeffs, duration=duration))
    if not pieces:
        raise TrajectoryFormatError(f"compressed trajectory at offset {offset} has no pieces")
    return tuple(pieces)


@dataclass(frozen=True)
class Trajectory:
    """A started trajectory: pieces flown from `t_begin` (s) with the firmware's time scale, shift and direction.

    Forward, piece i covers (T_i-1, T_i] of scaled time and its output is rotated by `shift_yaw` and shifted by
    `shift` (piecewise_eval); reversed, pieces run last to first, each reflected in time, with `shift` added to
    positions only (piecewise_eval_reversed). After the end the final point is held with zero derivatives.
    """

    pieces: tuple[Piece, ...]
    t_begin: float
    timescale: float = 1.0
    shift: np.ndarray = field(default_factory=lambda: np.zeros(3))
    shift_yaw: float = 0.0
    reversed: bool = False

    @property
    def duration(self) -> float:
        """Flight time of the whole trajectory (s), time scale included."""
        return sum(p.duration for p in self.pieces) * self.timescale

    def is_finished(self, t: float) -> bool:
        """True once `t` is at or past the end (firmware piecewise_is_finished)."""
        return t - self.t_begin >= self.duration

    def segment(self, t: float) -> Segment:
        """The polynomial that gives the set-point at absolute time `t`."""
        order = range(len(self.pieces) - 1, -1, -1) if self.reversed else range(len(self.pieces))
        local = t - self.t_begin
        start = 0.0
        for index in order:
            piece = self.pieces[index]
            length = piece.duration * self.timescale
            if local <= length:
                return self._piece_segment(piece, self.t_begin + start, length)
            local -= length
            start += length
        return Segment(coeffs=self._hold(), origin=self.t_begin + self.duration, until=np.inf)

    def _piece_segment(self, piece: Piece, piece_start: float, length: float) -> Segment:
        coeffs = stretch_time(piece.coeffs, self.timescale)
        until = piece_start + length
        if self.reversed:
            return Segment(coeffs=reflect(shifted(coeffs, self.shift)), origin=until, until=until)
        return Segment(coeffs=shifted(rotated_z(coeffs, self.shift_yaw), self.shift), origin=piece_start, until=until)

    def _hold(self) -> np.ndarray:
        if self.reversed:
            first = evaluate_one(self.pieces[0].coeffs, 0.0)
            return constant(first.pos[0] + self.shift, float(first.yaw[0]))
        last = self.pieces[-1]
        end = evaluate_one(shifted(rotated_z(last.coeffs, self.shift_yaw), self.shift), last.duration)
        return constant(end.pos[0], float(end.yaw[0]))
