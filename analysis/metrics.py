"""Flight metrics on plain arrays: error statistics, path deviation, separation, clearance, hover, acceleration.

Every function is pure and vectorised; positions are metres, times seconds. The seed's definitions are kept:
AVG = mean Euclidean deviation, MSE = mean squared Euclidean deviation, max = worst single sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.bodies import separation_radii
from core.errors import InputError

#: Points × segments handled per block in `polyline_distance`, to bound memory on long logs.
_BLOCK = 2_000_000


@dataclass(frozen=True)
class ErrorStats:
    """The seed's per-flight error figures (metres; MSE in m²) over `samples` samples."""

    avg: float
    mse: float
    max: float
    samples: int

    def to_json(self) -> dict[str, float | int]:
        figures = {"avg": self.avg, "mse": self.mse, "max": self.max}
        return {**{k: round(v, 6) for k, v in figures.items()}, "samples": self.samples}


def error_stats(errors: np.ndarray) -> ErrorStats:
    """AVG, MSE and max of non-negative deviations (n,); NaN figures when there are no samples."""
    e = np.asarray(errors, dtype=float)
    if e.size == 0:
        return ErrorStats(float("nan"), float("nan"), float("nan"), 0)
    return ErrorStats(float(e.mean()), float(np.mean(e**2)), float(e.max()), int(e.size))


def deviations(flown: np.ndarray, intended: np.ndarray) -> np.ndarray:
    """Euclidean distance (n,) between flown and intended positions (n, 3) at the same instants."""
    return np.linalg.norm(np.asarray(flown, dtype=float) - np.asarray(intended, dtype=float), axis=-1)


def polyline_distance(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Distance (n,) of each point (n, 3) to the polyline through `vertices` (m, 3) — time-free path deviation."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    v = np.asarray(vertices, dtype=float).reshape(-1, 3)
    if len(v) == 0:
        raise InputError("polyline_distance: vertices: expected at least one vertex")
    if len(v) == 1:
        return np.linalg.norm(pts - v[0], axis=1)
    a, d = v[:-1], np.diff(v, axis=0)  # segment starts (m-1, 3) and directions
    dd = np.einsum("ij,ij->i", d, d)
    out = np.empty(len(pts))
    step = max(1, _BLOCK // len(a))
    for lo in range(0, len(pts), step):
        p = pts[lo : lo + step, None, :] - a[None]  # (b, m-1, 3)
        s = np.clip(np.divide(np.einsum("bij,ij->bi", p, d), dd, out=np.zeros(p.shape[:2]), where=dd > 0), 0, 1)
        out[lo : lo + step] = np.linalg.norm(p - s[..., None] * d[None], axis=2).min(axis=1)
    return out


@dataclass(frozen=True)
class Separation:
    """Smallest ellipsoid-normalised distance between two drones (1.0 = bodies touching), where and when."""

    value: float
    pair: tuple[int, int] | None
    time: float | None


def min_separation(t: np.ndarray, positions: np.ndarray, radii: np.ndarray) -> Separation:
    """Closest approach of any two drones flown on a common time grid t (n,), positions (k, n, 3), radii (k, 3).

    Each pair's distance is scaled per axis by the radii of the ellipsoid containing their Minkowski sum
    (`mapf.validate.separation_radii`), the same normalisation the planner's check uses."""
    pos = np.asarray(positions, dtype=float)
    r = np.asarray(radii, dtype=float)
    best = Separation(float("inf"), None, None)
    for i in range(len(pos) - 1):
        c = separation_radii(np.broadcast_to(r[i], r[i + 1 :].shape), r[i + 1 :])  # (k-i-1, 3)
        d = np.linalg.norm((pos[i + 1 :] - pos[i]) / c[:, None, :], axis=2)  # (k-i-1, n)
        j, n = np.unravel_index(int(np.argmin(d)), d.shape)
        if d[j, n] < best.value:
            best = Separation(float(d[j, n]), (i, i + 1 + int(j)), float(t[n]))
    return best


@dataclass(frozen=True)
class HoverStats:
    """Localisation of a drone meant to stay still (the seed's idle statistics): centre and deviations from it."""

    centre: np.ndarray
    stats: ErrorStats

    def to_json(self) -> dict[str, object]:
        return {"centre": np.round(self.centre, 6).tolist(), **self.stats.to_json()}


def hover_stats(positions: np.ndarray) -> HoverStats:
    """Centre of all samples (n, 3) and the AVG / MSE / max of each sample's distance to it."""
    p = np.asarray(positions, dtype=float).reshape(-1, 3)
    centre = p.mean(axis=0) if len(p) else np.full(3, np.nan)
    return HoverStats(centre, error_stats(np.linalg.norm(p - centre, axis=1)))


def peak_acceleration(t: np.ndarray, velocity: np.ndarray) -> float:
    """Largest acceleration norm (m/s²) from velocity samples (n, 3) at times t (n,), by finite differences."""
    ts = np.asarray(t, dtype=float)
    if len(ts) < 2:
        return 0.0
    acc = np.gradient(np.asarray(velocity, dtype=float), ts, axis=0)
    return float(np.linalg.norm(acc, axis=1).max())
