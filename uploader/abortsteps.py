"""The abort contingency's timing as plain data: which instant an abort flies and its go_to commands, in time order.

One pure module shared by `uploader.contingency` (the flight's abort) and `uploader.watchdog` (the process that
lands the drones when the flight process died), so both fly the same verified manoeuvre. It imports nothing but
the standard library: the watchdog process must start fast (no numpy, no mapfly).
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass

#: s from the abort to the earliest instant flown: time to send every drone its go_to.
LEAD = 0.03
#: s after the instant on a drone's own clock (its reported start instant) its brake is sent: never early, and
#: well inside the lateness `compiler.contingency` verifies (JITTER).
SEND_AFTER = 0.01

Point = tuple[float, float, float]


@dataclass(frozen=True)
class Move:
    """A go_to for drone `drone` (bundle index) at `at` s since the synchronised start: to `target` in `duration` s;
    `what` it is, for the operator."""

    at: float
    drone: int
    target: Point
    duration: float
    what: str


@dataclass(frozen=True)
class AbortTable:
    """`formats.contingency.Contingency` as plain tuples (what the watchdog receives as JSON): per instant k its
    time, brake, move and land durations (s) and per drone its hold point and landing spot (m); settle and jitter
    (s)."""

    times: tuple[float, ...]
    brake: tuple[float, ...]
    move: tuple[float, ...]
    land: tuple[float, ...]
    hold: tuple[tuple[Point, ...], ...]
    spot: tuple[tuple[Point, ...], ...]
    settle: float
    jitter: float

    @classmethod
    def from_json(cls, raw: dict) -> AbortTable:
        """The table from its `dataclasses.asdict` JSON object (lists for tuples)."""
        def points(rows: list) -> tuple[tuple[Point, ...], ...]:
            return tuple(tuple((float(p[0]), float(p[1]), float(p[2])) for p in row) for row in rows)

        def numbers(key: str) -> tuple[float, ...]:
            return tuple(float(v) for v in raw[key])

        return cls(numbers("times"), numbers("brake"), numbers("move"), numbers("land"), points(raw["hold"]),
                   points(raw["spot"]), float(raw["settle"]), float(raw["jitter"]))

    def only(self, drones: Sequence[int]) -> AbortTable:
        """The table of some drones (indices, in their new order): their manoeuvres are their own."""
        return AbortTable(self.times, self.brake, self.move, self.land,
                          tuple(tuple(row[i] for i in drones) for row in self.hold),
                          tuple(tuple(row[i] for i in drones) for row in self.spot), self.settle, self.jitter)


def instant(times: Sequence[float], tau: float, lost: bool) -> int:
    """The instant flown for an abort at trajectory time `tau` (s): the first at or after tau + LEAD (else the
    last), or the last (the trajectories' end) when a drone is lost."""
    last = len(times) - 1
    return last if lost else min(bisect.bisect_left(times, tau + LEAD - 1e-9), last)


def clocks(started: Sequence[float | None], t0: float, at: float, now: float) -> list[float]:
    """Each drone's trajectory clock for sending an instant at `at` s: its confirmed start instant (else the
    synchronised start `t0`, s on time.monotonic) plus SEND_AFTER, all shifted later so the instant is not in the
    past at `now` (only the last instant can be, after the trajectories' end: the drones rest at their goals, so
    its manoeuvre flown later is the same)."""
    base = [(s if s is not None else t0) + SEND_AFTER for s in started]
    late = now - (min(base) + at)
    return [b + late for b in base] if late > 0 else base


def moves(at: float, brake: float, move: float, settle: float, hold: Sequence[Sequence[float]],
          spot: Sequence[Sequence[float]], hover: float = 0.0) -> list[Move]:
    """An instant's go_to commands in time order (the instant at `at` s, its `brake` and `move` durations, per drone
    its `hold` point and landing `spot`): the brakes at `at`, then (`hover` s later than planned) the moves at the
    hold heights to above the spots."""
    out = [Move(at, i, _point(h), brake, "braking") for i, h in enumerate(hold)]
    if move > 0:
        later = at + brake + settle + hover
        out += [Move(later, i, (float(s[0]), float(s[1]), float(h[2])), move, "moving above its landing spot")
                for i, (h, s) in enumerate(zip(hold, spot, strict=True))]
    return out


def landing_at(at: float, brake: float, move: float, settle: float, hover: float = 0.0) -> float:
    """When (s since the synchronised start) the drones of an instant at `at` rest above their spots, ready to
    land (held `hover` s longer at the hold points)."""
    return at + brake + settle + hover + (move + settle if move > 0 else 0.0)


def table_moves(table: AbortTable, k: int, hover: float = 0.0) -> list[Move]:
    """Instant k's go_to commands of `table` (held `hover` s at the hold points)."""
    return moves(table.times[k], table.brake[k], table.move[k], table.settle, table.hold[k], table.spot[k], hover)


def table_landing_at(table: AbortTable, k: int, hover: float = 0.0) -> float:
    """When instant k's drones of `table` are ready to land (s since the synchronised start)."""
    return landing_at(table.times[k], table.brake[k], table.move[k], table.settle, hover)


def _point(p: Sequence[float]) -> Point:
    return float(p[0]), float(p[1]), float(p[2])
