"""Clocks: drone log timestamps mapped onto the PC's monotonic clock, and precise waits for a synchronised send."""

from __future__ import annotations

import math
import time
from threading import Lock

#: Log packets carry the drone's uptime in milliseconds as an unsigned 24-bit number (wraps after 4.66 h).
TIMESTAMP_MODULUS = 1 << 24


class DroneClock:
    """Maps a drone's u24 millisecond log timestamps to PC monotonic seconds.

    The offset PC − drone is the smallest (arrival − timestamp) seen so far: the least-delayed packet bounds the
    true offset best, so link latency jitter does not show in the mapped times. Drift of the drone's crystal
    (tens of ppm) is ignored: under 2 ms over a minute's flight. A known `offset` (s; a simulator on this machine
    knows its clock's) is where it starts, and stays (no sample arrives before its instant): data that all arrive
    late, from a simulation behind wall time since its start, would otherwise set the offset late by that lag
    and map every sample later than its instant."""

    def __init__(self, offset: float | None = None) -> None:
        self._lock = Lock()
        self._offset = math.inf if offset is None else offset
        self._last_raw: int | None = None
        self._wraps = 0

    def to_pc(self, timestamp_ms: int, arrival: float) -> float:
        """PC monotonic time (s) of a sample stamped `timestamp_ms` by the drone that arrived at `arrival`."""
        with self._lock:
            if self._last_raw is not None and timestamp_ms < self._last_raw - TIMESTAMP_MODULUS // 2:
                self._wraps += 1
            self._last_raw = timestamp_ms
            drone_s = (timestamp_ms + self._wraps * TIMESTAMP_MODULUS) / 1000.0
            self._offset = min(self._offset, arrival - drone_s)
            return drone_s + self._offset

    def drone_to_pc(self, drone_s: float) -> float:
        """PC monotonic time of a moment the drone reports in its own clock (s), with the offset seen so far."""
        with self._lock:
            return drone_s + self._offset


def sleep_until(deadline: float, spin: float = 0.002) -> float:
    """Sleep until time.monotonic() reaches `deadline`, spinning for the last `spin` s; returns the time reached."""
    while True:
        now = time.monotonic()
        left = deadline - now
        if left <= 0:
            return now
        if left > spin:
            time.sleep(left - spin)
