"""The shared time warp: one monotone map from schedule time to flight time for all drones.

Per-drone retiming reorders who passes first and breaks separation (measured in the spec: 1.41 m → 0.27 m), so
every drone uses the same step durations. Step boundaries are whole milliseconds, the compressed format's unit,
so poly4d and compressed drones stay on exactly the same clock.
"""

from __future__ import annotations

import numpy as np


def quantise_ms(times: np.ndarray) -> np.ndarray:
    """Boundaries (m + 1,) rounded to whole ms, strictly increasing by at least 1 ms, starting at 0."""
    ms = np.rint(np.asarray(times, dtype=float) * 1000.0)
    steps = np.maximum(np.diff(ms), 1.0)
    return np.concatenate([[0.0], np.cumsum(steps)]) / 1000.0
