"""Preflight and in-flight checks as pure functions: what the drone reports against what its plan needs.

Each check returns the reason a drone must not fly (one line a user can act on), or None when it may."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.errorbudget import Budget
from core.errors import InputError
from core.trajectory import POLY4D_BYTES

#: The most pieces a define-trajectory command can name (u8).
MAX_PIECES = 255


@dataclass(frozen=True)
class PreflightLimits:
    """Thresholds of the checks; defaults follow Bitcraze's examples and the Crazyflie 2.1's battery."""

    variance_spread: float = 0.001  # m², max − min of each kalman.varP* over the window: the estimate has settled
    min_battery: float = 3.8  # V at rest before take-off (4.2 full; the firmware warns at 3.2 in flight)
    flight_battery: float = 3.2  # V in flight under which a drone counts as failed
    start_tolerance: float = 0.25  # m, horizontal distance from the drone to its planned start
    tracking_error: float = 0.5  # m, largest distance from the planned position while flying the trajectory
    silence: float = 0.5  # s without a log packet after which a drone counts as dropped out

    def __post_init__(self) -> None:
        values = (self.variance_spread, self.min_battery, self.flight_battery, self.start_tolerance,
                  self.tracking_error, self.silence)
        if not all(np.isfinite(v) and v > 0 for v in values):
            raise InputError(f"PreflightLimits: expected positive finite limits, got {self}")


def estimate_problem(health: np.ndarray, window: int, limits: PreflightLimits) -> str | None:
    """Why the position estimate is not converged, from health samples (k, 4): varPX, varPY, varPZ, vbat."""
    if len(health) < window:
        return f"position estimate: {len(health)} of {window} variance samples received"
    var = health[-window:, :3]
    if not np.all(np.isfinite(var)):
        return "position estimate: variance is not a number"
    spread = var.max(axis=0) - var.min(axis=0)
    if np.any(spread >= limits.variance_spread):
        return (f"position estimate not converged (variance spread {spread.max():.4f} m² ≥ "
                f"{limits.variance_spread:g} m²)")
    return None


def battery_problem(health: np.ndarray, limits: PreflightLimits) -> str | None:
    """Why the battery is too low to take off (median over the samples, so one noisy reading does not count)."""
    if len(health) == 0:
        return "battery: no reading"
    volts = float(np.median(health[:, 3]))
    if not volts >= limits.min_battery:
        return f"battery {volts:.2f} V below {limits.min_battery:.2f} V"
    return None


def start_problem(position: np.ndarray, start: np.ndarray, limits: PreflightLimits, what: str = "start") -> str | None:
    """Why the drone is not on its pad: horizontal distance from it (`what` = "start" when the pad is below the
    start in the air, "pad" when it was put beside it)."""
    if not np.all(np.isfinite(position)):
        return "no position estimate"
    off = float(np.linalg.norm(np.asarray(position[:2]) - np.asarray(start[:2])))
    if off > limits.start_tolerance:
        at = ", ".join(f"{v:.2f}" for v in position[:3])
        want = ", ".join(f"{v:.2f}" for v in start[:2])
        return (f"{off:.2f} m from its {what} ({at}) vs ({want}, ·), tolerance {limits.start_tolerance:g} m; "
                "place it there or pass --goto-start")
    return None


def budget_problem(margin: float, need: Budget) -> str | None:
    """Why a bundle compiled with `margin` (m) must not fly with the system of budget `need`: its margin does not
    cover that system's error budget (the phase that sets it named)."""
    if margin >= need.total - 1e-9:
        return None
    worst = need.worst
    return (f"margin {margin * 100:.1f} cm is below the {need.label} error budget {need.total * 100:.1f} cm "
            f"({worst}: {need.phases[worst] * 100:.1f} cm; `mapfly verify` itemises it): plan and compile with a "
            f"margin of {need.total:g} m (a scene saying `localisation: {need.system}` without defaults.margin has "
            f"it by default), or pass --below-budget")


def memory_problem(n_bytes: int, n_pieces: int, fmt: str, memory_size: int) -> str | None:
    """Why the trajectory does not fit the drone's trajectory memory or the define command."""
    if n_bytes > memory_size:
        return f"trajectory of {n_bytes} bytes does not fit the drone's {memory_size}-byte trajectory memory"
    if fmt == "poly4d" and n_bytes != n_pieces * POLY4D_BYTES:
        return f"poly4d trajectory of {n_bytes} bytes is not {n_pieces} pieces of {POLY4D_BYTES} bytes"
    if not 0 < n_pieces <= MAX_PIECES:
        return f"{n_pieces} pieces: a trajectory has 1..{MAX_PIECES}"
    return None


def flight_problem(position: np.ndarray, planned: np.ndarray, battery: float, silent_for: float,
                   limits: PreflightLimits) -> str | None:
    """Why a drone counts as failed while flying its trajectory: silent, off its plan, or the battery gave out."""
    if silent_for > limits.silence:
        return f"dropped out: no data for {silent_for:.1f} s"
    if np.isfinite(battery) and battery < limits.flight_battery:
        return f"battery {battery:.2f} V below {limits.flight_battery:.2f} V in flight"
    error = float(np.linalg.norm(np.asarray(position[:3]) - np.asarray(planned[:3])))
    if not error <= limits.tracking_error:
        return f"{error:.2f} m off its trajectory (limit {limits.tracking_error:g} m)"
    return None
