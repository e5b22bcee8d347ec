"""Aborts before and after the trajectories (`compiler.phases`): the take-off's contingency and the landing, each
verified like the trajectories' contingency, and against a drone lost then."""

from __future__ import annotations

import numpy as np
import pytest

from compiler import InfeasibleError, phases
from compiler.contingency import Fleet
from core.model import Box, Limits, Scene

#: Crazyflie envelope (m) and obstacle radius, as the scenes' `body: crazyflie`.
RADII, OBSTACLE = (0.12, 0.12, 0.3), 0.15
MARGIN = 0.03


def _fleet(starts: list[list[float]], goals: list[list[float]] | None = None) -> Fleet:
    """Drones whose trajectories go from `starts` straight to `goals` (default: they stay at their starts)."""
    starts_a = np.array(starts, float)
    goals_a = starts_a if goals is None else np.array(goals, float)
    still = phases._still(starts_a)
    if goals is not None:  # a rest-to-rest go_to from start to goal in 3 s, then held
        from core import hlcommander
        from core.trajectory import Trajectory

        zero = np.zeros(3)
        still = tuple(Trajectory(hlcommander.go_to(s, zero, zero, 0.0, 0.0, g, 0.0, 3.0)[None], np.array([3.0]))
                      for s, g in zip(starts_a, goals_a, strict=True))
    n = len(starts_a)
    scene = Scene(Box(np.zeros(3), np.array([3.0, 3.0, 2.0])))
    return Fleet(still, np.tile(RADII, (n, 1)), np.full(n, OBSTACLE), Limits(), scene, MARGIN)


def test_every_take_off_instant_is_verified_down_onto_its_pad() -> None:
    fleet = _fleet([[1.0, 1.0, 1.0], [2.0, 2.0, 1.5]])
    pads = np.array([[1.0, 1.0, 0.0], [2.0, 1.0, 0.0]])
    ascent = phases.Ascent.timed(pads, fleet.state(0.0)[0], fleet.limits)
    plan, check, _ = phases.ascent_contingency(fleet, ascent)
    assert check.ok and check.min_separation >= 1.0 and check.lost_separation >= 1.0
    assert plan.times[0] == 0.0 and plan.times[-1] == pytest.approx(ascent.duration, abs=1e-4)
    assert np.diff(plan.times).max() <= 0.2 + 1e-9
    assert np.allclose(plan.spot, pads[None])  # every abort lands on the pad the drone took off from
    during_climb = plan.times < ascent.t_up
    assert np.all(plan.move[during_climb] == 0)  # braked in its column: straight down
    assert np.allclose(plan.hold[during_climb][..., :2], pads[None, :, :2])
    assert check.max_accel <= fleet.limits.amax * 1.001 and check.max_speed <= fleet.limits.vmax
    assert phases.checked(fleet, pads, pads, ["1", "2"])[0].describe(["1", "2"]).startswith(
        "take-off and move-to-start abort contingency verified at")


def test_a_drone_lost_atop_its_climb_is_kept_clear_of() -> None:
    """Drone 2 moves to its start right where drone 1 sits atop its climb before moving on: safe while both fly
    together, not when drone 1, lost during its climb, never receives its move and hovers there."""
    fleet = _fleet([[2.5, 1.5, 1.0], [1.5, 1.5, 1.0]])
    pads = np.array([[1.5, 1.5, 0.0], [0.5, 1.5, 0.0]])
    with pytest.raises(InfeasibleError, match=r"take-off and move-to-start abort contingency not safe at t = -.*"
                       r"the brake of drone \d and drone \d: .* with the other drone lost"):
        phases.checked(fleet, pads, pads, ["1", "2"])
    ascent, _ = phases.checked(fleet, pads, pads, ["1", "2"], allow_unsafe=True)
    assert not ascent.ok and ascent.min_separation >= 1.0  # with every drone obeying it is safe
    assert (1, 0, "lost, hovering atop its climb") in {(u.a, u.b, u.what[-29:]) for u in ascent.unsafe}


def test_columns_too_close_are_unsafe_at_every_take_off_instant() -> None:
    fleet = _fleet([[1.0, 1.0, 1.0], [1.2, 1.0, 1.5]])
    pads = np.array([[1.0, 1.0, 0.0], [1.2, 1.0, 0.0]])
    ascent, _ = phases.checked(fleet, pads, pads, ["1", "2"], allow_unsafe=True)
    assert not ascent.ok and ascent.min_separation < 1.0
    assert any(u.b is not None and "lost" not in u.what and "separation" in u.what for u in ascent.unsafe)


def test_a_landing_through_a_lost_drones_hover_is_refused() -> None:
    """The lower drone moves aside and both land: safe when both obey, not when the lower one is lost and hovers
    at its goal, right below the upper one's descent."""
    fleet = _fleet([[1.2, 1.2, 0.55], [1.2, 1.8, 1.45]], [[1.2, 1.2, 0.55], [1.2, 1.2, 1.45]])
    landings = np.array([[0.6, 1.2, 0.0], [1.2, 1.2, 0.0]])
    check = phases.landing_check(fleet, landings)
    assert not check.ok and check.min_separation >= 1.0
    assert {(u.a, u.b) for u in check.unsafe} == {(1, 0)} and "hovering at its goal" in check.unsafe[0].what
    assert check.describe(["1", "2"]).startswith("landing after the trajectories not safe at t = 3.00 s")
    safe = phases.landing_check(fleet, np.array([[0.6, 1.2, 0.0], [1.8, 1.2, 0.0]]))
    assert safe.ok and safe.max_accel <= fleet.limits.amax * 1.001


def test_motion_times_keep_the_firmwares_profile_within_the_limits() -> None:
    limits = Limits(vmax=1.0, amax=2.0)
    for d in (0.05, 0.3, 0.45, 1.0, 3.0):
        t = phases.motion_time(d, 0.3, 1.0, limits)
        assert 7.513 * d / t**2 <= limits.amax and 2.1875 * d / t <= limits.vmax and t >= max(1.0, d / 0.3)
    assert phases.motion_time(0.3, 0.3, 1.0, None) == 1.0
