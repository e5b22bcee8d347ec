"""Localisation systems a lab flies Crazyflies with, as presets of what their measurements look like.

Each preset says what the system measures (positions, ranges to anchors, range differences between anchors),
how often, how noisy the measurements really are (the simulated error), and the σ the firmware's filter assumes
for them (its measurement-noise setting). The true errors are calibrated so that a hovering drone's figures
match published measurements (see `CALIBRATION` and sim/README.md):

    mocap       external position (`extpos`) at 100 Hz, Vicon-like σ 0.5 mm, 30 ms latency; the filter assumes
                the firmware's default locSrv.extPosStdDev 0.01 m. Crazyswarm (Preiss et al. 2017): hover error
                0.58 cm at 100 Hz.
    lighthouse  position fixes (crossing beams) at 50 Hz: 1 mm jitter plus a slowly wandering 1 cm error (the
                system is precise locally, its accuracy is set by calibration distortions). No flight figure was
                gathered; the preset sits between motion capture and Loco.
    lps-twr     Loco Positioning two-way ranging: one range per 10 ms, anchors in turn; the filter assumes the
                firmware's σ 0.25 m and drops ranges off by 4 σ of the anchor's last 32 (lpsTwrTag.c). The seed's
                Loco flights (thesis §5.1): hover AVG 3.1–4.1 cm of the logged estimate around its centre. This is
                the default.
    lps-tdoa    Loco TDoA: two range differences per 10 ms; the filter assumes σ 0.15 m (the firmware's TDoA
                setting) and its outlier integrator (outlierFilterTdoa.c); per-anchor errors at the 10 cm level
                commonly reported for UWB TDoA.
    external    nothing onboard: the drone fuses only the external positions it receives over the link
                (cflib's extpos/extpose packets, CRTP port 6), with σ locSrv.extPosStdDev (0.01 m), an extpose's
                orientation too (σ locSrv.extQuatStdDev 4.5 mrad), as a motion-capture lab flies; without packets
                the estimate drifts on the IMU alone and its variance grows, so the preflight's convergence check
                refuses it. Any preset fuses such packets too.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from core.errors import InputError


class Measures(Enum):
    """What one update of a localisation system measures."""

    POSITION = "position"
    RANGE = "range"
    RANGE_DIFFERENCE = "range difference"
    EXTERNAL = "external"  # nothing onboard: positions arrive in extpos/extpose packets over the link


@dataclass(frozen=True)
class Localisation:
    """One localisation system: measurement kind, rate, true error model and the filter's assumed σ.

    `every` planner ticks (10 ms) one batch of `per_update` measurements arrives, `latency` ticks old;
    its true error is white (σ `noise` m) plus a bias (σ `bias` m, per axis for positions, per anchor for
    ranges) that wanders with correlation time `bias_time` s (infinite: constant). `filter_sigma` is the
    firmware's measurement-noise setting the EKF uses.
    """

    name: str
    measures: Measures
    noise: float
    filter_sigma: float
    every: int = 1
    per_update: int = 1
    latency: int = 0
    bias: float = 0.0
    bias_time: float = float("inf")

    def with_noise(self, noise: float) -> Localisation:
        """The same system with another white measurement σ (m)."""
        if not noise >= 0:
            raise InputError(f"noise: expected metres ≥ 0, got {noise}")
        return Localisation(self.name, self.measures, noise, self.filter_sigma, self.every, self.per_update,
                            self.latency, self.bias, self.bias_time)


PRESETS: dict[str, Localisation] = {
    "mocap": Localisation("mocap", Measures.POSITION, noise=0.0005, filter_sigma=0.01, latency=3),
    "lighthouse": Localisation("lighthouse", Measures.POSITION, noise=0.001, filter_sigma=0.01, every=2,
                               bias=0.01, bias_time=5.0),
    "lps-twr": Localisation("lps-twr", Measures.RANGE, noise=0.12, filter_sigma=0.25, bias=0.03),
    "lps-tdoa": Localisation("lps-tdoa", Measures.RANGE_DIFFERENCE, noise=0.06, filter_sigma=0.15, per_update=2,
                             bias=0.08),
    "external": Localisation("external", Measures.EXTERNAL, noise=0.0, filter_sigma=0.01),
}
DEFAULT_LOCALISATION = "lps-twr"

#: Published hover figures each preset is calibrated against (tests/sim/test_sim_estimator.py checks them).
CALIBRATION = {
    "mocap": "Crazyswarm (Preiss et al., ICRA 2017): hover error 0.58 cm at 100 Hz position updates; with the firmware"
             " EKF the simulated hover error is 0.6–0.7 cm (thrust noise calibrated; the floor is the filter's own)",
    "lighthouse": "uncalibrated (no published flight figure gathered): 1 mm jitter, 1 cm wandering error",
    "lps-twr": "the seed's Loco flights (thesis §5.1): hover AVG 3.1–4.1 cm of the logged estimate (simulated ≈ 3.6)",
    "lps-tdoa": "UWB TDoA accuracy at the 10 cm level (commonly reported); uncalibrated against a hover figure",
    "external": "no error of its own: the error is the packets' (sim.mocap states the simulated source's)",
}


def preset(name: str) -> Localisation:
    """The preset called `name` (one of PRESETS); InputError names the choices."""
    try:
        return PRESETS[name]
    except KeyError:
        raise InputError(f"unknown localisation {name!r}; choose from {', '.join(PRESETS)}") from None


def box_anchors(lo: np.ndarray | list[float], hi: np.ndarray | list[float]) -> np.ndarray:
    """Eight Loco anchors (8, 3) m at the corners of the box [lo, hi]: the usual lab layout, anchors in the room's
    corners around the flight space."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    corners = np.array([[i, j, k] for k in (0, 1) for j in (0, 1) for i in (0, 1)], dtype=float)
    return lo + corners * (hi - lo)


def anchors_around(starts: np.ndarray, *, margin: float = 1.0, height: float = 3.0) -> np.ndarray:
    """Anchors when the flight space is not known: the start positions' box grown by `margin` m sideways, from
    the floor to `height` m (or 1 m above the highest start)."""
    lo = starts.min(axis=0) - margin
    hi = starts.max(axis=0) + margin
    lo[2], hi[2] = 0.0, max(height, float(starts[:, 2].max()) + 1.0)
    return box_anchors(lo, hi)
