"""Unsafe intervals: one collision forbids every pair of the two agents' actions on those edges whose timing
collides too (mapf.unsafe), which is what lets SMT-CBS^R converge on dense lattices."""

from __future__ import annotations

import numpy as np
import pytest
from _plan_helpers import MAPS

from core.bodies import separation_radii
from core.model import CRAZYFLIE_BODY
from core.motion import min_separation
from formats.scene import load_scene
from mapf import smtcbsr
from mapf.planning import with_margin
from mapf.status import PlanStatus
from mapf.unsafe import Motion, UnsafeIntervals, family_pairs

#: SAT calls SMT-CBS^R needs on the 6-drone aviary with unsafe intervals: 61 (cadical195); without them, 232.
BUDGET = 120


def _aviary():  # type: ignore[no-untyped-def]
    pb = load_scene(MAPS / "aviary_3d.yaml")
    return with_margin(pb, pb.margin)


def test_the_dense_aviary_plans_within_its_budget_thanks_to_unsafe_intervals() -> None:
    res = smtcbsr.search(_aviary(), max_iterations=BUDGET)
    assert res.status == PlanStatus.SOLVED and res.optimal
    assert res.stats.families > 0 and res.stats.iterations <= BUDGET


def test_without_them_the_same_budget_is_not_enough() -> None:
    res = smtcbsr.search(_aviary(), max_iterations=BUDGET, unsafe_intervals=False)
    assert res.status == PlanStatus.TIMEOUT


@pytest.mark.parametrize("seed", range(6))
def test_move_move_interval_matches_sampled_separations(seed: int) -> None:
    """τa − τb collides exactly on the interval the family gives (brute force over 4,001 offsets)."""
    rng = np.random.default_rng(seed)
    c = separation_radii(CRAZYFLIE_BODY.radii, CRAZYFLIE_BODY.radii)
    steps = np.array([[0.3, 0, 0], [0.3, 0.3, 0], [0, 0, 0.3], [0.3, -0.3, 0.3], [-0.3, 0, 0.3]])
    pa = np.zeros(3)
    sa, sb = steps[rng.integers(len(steps))], steps[rng.integers(len(steps))]
    pb = rng.uniform(-0.3, 0.3, 3)
    da, db = np.linalg.norm(sa) / 0.4, np.linalg.norm(sb) / 0.4
    deltas = np.linspace(-3, 3, 4001)
    n = len(deltas)
    sep = min_separation(np.broadcast_to(pa, (n, 3)), np.broadcast_to(sa / da, (n, 3)), deltas, deltas + da,
                         np.broadcast_to(pb, (n, 3)), np.broadcast_to(sb / db, (n, 3)), np.zeros(n), np.full(n, db),
                         np.broadcast_to(c, (n, 3)))
    hit = np.flatnonzero(sep < 1.0)
    if not hit.size:
        return
    k = int(hit[len(hit) // 2])
    ma = Motion(pa, sa / da, float(deltas[k]), float(deltas[k] + da), True)
    mb = Motion(pb, sb / db, 0.0, float(db), True)
    f = UnsafeIntervals().family(0, (0, 1), ma, 1, (2, 3), mb, c)
    i, _ = family_pairs(f, (deltas, deltas + da), (np.zeros(1), np.full(1, db)))
    inside = np.zeros(n, bool)
    inside[i] = True
    assert np.all(np.diff(hit) == 1)  # the colliding offsets are one interval
    step = deltas[1] - deltas[0]
    wrong = deltas[np.flatnonzero(inside != (sep < 1.0))]
    assert np.all(np.minimum(np.abs(wrong - f.lo), np.abs(wrong - f.hi)) <= 1.5 * step)
