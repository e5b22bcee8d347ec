"""The take-off check judges the planned pads, the estimates and the positioning system's uncertainty together,
and says which refused: pads too close for the system's error are refused by name, estimates that noise alone
explains are not, and two drones seen on one spot are."""

from __future__ import annotations

import numpy as np

from compiler.verticals import Planned, Uncertainty, judge_verticals, stage_separation
from core.errorbudget import budget
from core.model import CRAZYFLIE_BODY

RADII = np.array([CRAZYFLIE_BODY.radii] * 2)
MARGIN = 0.03


def _judge(pads: np.ndarray, sat: np.ndarray, system: str | None):
    starts = np.column_stack([pads[:, :2], [1.0, 1.0]])
    goals = starts + np.array([1.5, 0.0, 0.0])
    landings = np.column_stack([goals[:, :2], [0.0, 0.0]])
    unc = Uncertainty.of_margin(MARGIN) if system is None else Uncertainty.of_budget(budget(system, 1, 1), MARGIN)
    return judge_verticals(Planned(pads, starts, goals, landings, RADII), sat, unc)


def _pads(apart: float) -> np.ndarray:
    return np.array([[0.5, 0.5, 0.0], [0.5 + apart, 0.5, 0.0]])


def test_pads_too_close_for_the_systems_error_are_refused_by_the_plan_with_the_figures() -> None:
    pads = _pads(0.30)
    assert _judge(pads, pads, "mocap") is None  # 0.24 m envelopes + 4.7 cm
    refusal = _judge(pads, pads, "lps-twr")
    assert refusal is not None and refusal.by == "plan" and refusal.stage == "take-off"
    need = 0.24 + 2 ** 0.5 * 0.1253  # the envelopes and the pair's p99 take-off error
    assert abs(refusal.need - need) < 1e-9
    text = refusal.describe("1", "2")
    assert text.startswith("take-off not safe for the planned pads: drones 1 and 2's pads 0.30 m apart need "
                           f"{need:.2f} m with Loco TWR's error")


def test_estimates_off_by_noise_are_not_refused_but_two_drones_on_one_spot_are() -> None:
    pads = _pads(0.30)
    noisy = pads + np.array([[0.023, 0.0, 0.0], [-0.023, 0.0, 0.0]])  # within Lighthouse's 4.6 cm pair error on the pad
    tops = np.column_stack([noisy[:, :2], [1.0, 1.0]])
    _, bare = stage_separation(noisy[None], tops[None], RADII, MARGIN)
    assert bare is not None  # the estimates alone, grown by the margin, would refuse drones that sit on their pads
    assert _judge(pads, noisy, "lighthouse") is None
    one_spot = np.array([pads[0], pads[0] + np.array([0.02, 0.0, 0.0])])
    refusal = _judge(pads, one_spot, "lighthouse")
    assert refusal is not None and refusal.by == "estimates"
    assert "by the estimates: they put drones 1 and 2 0.02 m apart" in refusal.describe("1", "2")
