"""Take-off and landing as planned motions, checked exactly before any motor spins.

Every drone climbs straight up from its pad (where it sits) to its start height, then moves to its start at
that height, and after the trajectories descends straight down from its goal to the floor. In each of these
stages every drone flies the firmware's rest-to-rest profile over the same duration (a drone that does not move
holds still), so the relative motion of any two drones is a straight segment traversed monotonically: its
smallest ellipsoid-normalised distance is the distance of that segment from the origin, scaled by the pair's
separation radii (`core.bodies.separation_radii`) grown by the uncertainty of the phase — exact, whatever the
profile. `judge_verticals` checks the planned pads and moves with the positioning system's pair error per phase
(`core.errorbudget`) and then the estimates of where the drones sit, beyond the error they may have on the pad,
and says which of the two refused.
(Staggering vertical moves in time cannot help: two vertical columns are as far apart at every height as at
their closest, so two drones whose columns are too close — one pad for two, a drone landing onto another — are
unsafe in any order.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compiler.verify import SEP_TOL  # the shortfall of the normalised separation the verifier allows
from core.bodies import separation_radii
from core.errorbudget import Budget


@dataclass(frozen=True)
class Conflict:
    """Drones a and b (indices) come to `separation` (1.0 = touching) in stage `stage`, `fraction` through it."""

    a: int
    b: int
    stage: int
    fraction: float
    separation: float


def stage_separation(frm: np.ndarray, to: np.ndarray, radii: np.ndarray, grow: float = 0.0
                     ) -> tuple[float, Conflict | None]:
    """Smallest normalised separation over stages where each drone moves straight from frm[s, i] to to[s, i]
    (s, n, 3) on one shared monotone profile, every pair's envelope grown by `grow` m (the compile's margin, as
    `compiler.verify` grows it); the worst pair as a Conflict if it is below 1 − SEP_TOL."""
    n = frm.shape[1]
    if n < 2:
        return float("inf"), None
    ii, jj = np.triu_indices(n, 1)
    c = separation_radii(radii[ii], radii[jj]) + grow  # (p, 3)
    r0 = (frm[:, ii] - frm[:, jj]) / c  # (s, p, 3): relative position at the stage's start, scaled
    r1 = (to[:, ii] - to[:, jj]) / c
    d = r1 - r0
    dd = np.einsum("spk,spk->sp", d, d)
    u = np.clip(np.divide(-np.einsum("spk,spk->sp", r0, d), dd, out=np.zeros_like(dd), where=dd > 0), 0.0, 1.0)
    dist = np.linalg.norm(r0 + u[..., None] * d, axis=-1)  # (s, p)
    s, p = np.unravel_index(int(np.argmin(dist)), dist.shape)
    best = float(dist[s, p])
    if best >= 1 - SEP_TOL:
        return best, None
    return best, Conflict(int(ii[p]), int(jj[p]), int(s), float(u[s, p]), best)


#: The stages checked before take-off, and what a drone does in each.
TAKE_OFF, MOVE, TO_SPOTS, LAND = "take-off", "the move to start", "the move to the landing spots", "landing"
STAGES = (TAKE_OFF, MOVE, TO_SPOTS, LAND)
_HOW = {TAKE_OFF: "climbing straight up from its pad", MOVE: "moving from above its pad to its start",
        TO_SPOTS: "moving from its goal to above its landing spot",
        LAND: "descending straight down to its landing spot"}


@dataclass(frozen=True)
class Uncertainty:
    """How far a drone may be from where it is believed to be, as the take-off and landing checks use it: `grow`
    (m per stage of STAGES) is added to every pair's envelope for the planned motion — the positioning system's
    pair error in that phase (`core.errorbudget`), at least the bundle's `margin` — and `pad` (m) is the pair
    error of the estimates on the pad; `name` says whose figures they are."""

    grow: dict[str, float]
    pad: float
    name: str
    margin: float

    @classmethod
    def of_budget(cls, need: Budget, margin: float) -> Uncertainty:
        """The positioning system's pair errors phase by phase, each at least `margin` (m)."""
        phase = {TAKE_OFF: "take-off", MOVE: "move to start", TO_SPOTS: "landing", LAND: "landing"}
        grow = {s: max(margin, need.pair(p)) for s, p in phase.items()}
        return cls(grow, need.pair("pad"), f"{need.label}'s error", margin)

    @classmethod
    def of_margin(cls, margin: float) -> Uncertainty:
        """The bundle's margin alone (a plan with no positioning system's figures: a hover's)."""
        return cls(dict.fromkeys(STAGES, margin), 0.0, f"the {margin:g} m margin", margin)


@dataclass(frozen=True)
class Refusal:
    """Why drones a and b must not fly: `by` "plan" (the planned pads, spots and moves, with the uncertainty) or
    "estimates" (where the drones are seen to sit, beyond their uncertainty), in `stage`."""

    a: int
    b: int
    by: str
    stage: str
    conflict: Conflict
    apart: float  # m, horizontal distance of the pair's columns (pads, landing spots, or estimates)
    need: float  # m, what that distance must be (horizontal envelope + the uncertainty)
    grow: float  # m the envelope was grown by (negative: shrunk by the estimates' uncertainty)
    unc: Uncertainty

    def describe(self, a: str, b: str) -> str:
        """One line naming the pair, what refused and the figures."""
        pair = f"drones {a} and {b}"
        unc, envelope = self.unc, self.need - self.grow
        off = min(unc.pad, envelope / 2)
        allowing = (f"envelopes {envelope:.2f} m + the {unc.margin:g} m margin − the {off:.2f} m the pair's "
                    f"estimates may be off on the pad with {unc.name}")
        if self.by == "estimates" and self.stage == TAKE_OFF:
            return (f"take-off not safe by the estimates: they put {pair} {self.apart:.2f} m apart, under the "
                    f"{self.need:.2f} m they need ({allowing}): a drone is not on its pad, or two share one")
        if self.by == "estimates":
            return (f"{self.stage} not safe by the estimates: separation {self.conflict.separation:.2f} between "
                    f"{pair} (1 = touching; {allowing}) {self.conflict.fraction:.0%} through it, each moving from "
                    "above where it sits to its start")
        what = {TAKE_OFF: "pads", LAND: "landing spots"}.get(self.stage)
        if what is not None and self.apart < self.need:
            return (f"{self.stage} not safe for the planned {what}: {pair}'s {what} {self.apart:.2f} m apart need "
                    f"{self.need:.2f} m with {self.unc.name} (envelopes {self.need - self.grow:.2f} m + "
                    f"{self.grow:.2f} m), each {_HOW[self.stage]}; move them apart or fly a more precise system")
        return (f"{self.stage} not safe for the planned motion: separation {self.conflict.separation:.2f} between "
                f"{pair} (1 = touching, envelopes grown by {self.grow:.2f} m for {self.unc.name}) "
                f"{self.conflict.fraction:.0%} through it, each {_HOW[self.stage]}")


@dataclass(frozen=True, eq=False)
class Planned:
    """The flight's vertical stages as planned: where the drones sit (`pads`), start, end (`goals`) and land, all
    (n, 3), and their bodies' `radii` (n, 3)."""

    pads: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    landings: np.ndarray
    radii: np.ndarray


def judge_verticals(planned: Planned, sat: np.ndarray, unc: Uncertainty) -> Refusal | None:
    """The first refusal of the flight's vertical stages, or None: the `planned` motion (from the pads up, to the
    starts, from the goals to above the landing spots and down) with every pair's envelope grown by the
    uncertainty of its phase, then the take-off and the move to start from the estimated positions `sat` (n, 3:
    where the drones climb from) with the envelopes grown by the margin less the estimates' pad uncertainty (a
    conflict that noise alone cannot explain)."""
    pads, starts, goals, landings, radii = planned.pads, planned.starts, planned.goals, planned.landings, planned.radii
    tops = np.column_stack([pads[:, :2], starts[:, 2]])
    over = np.column_stack([landings[:, :2], goals[:, 2]])
    legs = {TAKE_OFF: (pads, tops), MOVE: (tops, starts), TO_SPOTS: (goals, over), LAND: (over, landings)}
    for stage, (frm, to) in legs.items():
        _, c = stage_separation(frm[None], to[None], radii, unc.grow[stage])
        if c is not None:
            return _refusal(c, ("plan", stage), frm, radii, unc.grow[stage], unc)
    c_min = float(np.min(radii[:, :2])) * 2
    shrink = unc.margin - min(unc.pad, 0.5 * c_min)  # the margin, less the estimates' error (never to nothing)
    above = np.column_stack([sat[:, :2], starts[:, 2]])
    for stage, (frm, to) in {TAKE_OFF: (sat, above), MOVE: (above, starts)}.items():  # flown from where they sit
        _, c = stage_separation(frm[None], to[None], radii, shrink)
        if c is not None:
            return _refusal(c, ("estimates", stage), frm, radii, shrink, unc)
    return None


def _refusal(c: Conflict, what: tuple[str, str], at: np.ndarray, radii: np.ndarray, grow: float, unc: Uncertainty
             ) -> Refusal:
    """The refusal of conflict `c`: `what` is (who refused: "plan" or "estimates", the stage), `at` where the pair
    stands (n, 3), `grow` m the envelopes were grown by."""
    by, stage = what
    apart = float(np.linalg.norm(at[c.a, :2] - at[c.b, :2]))
    envelope = float(separation_radii(radii[c.a], radii[c.b])[0])
    return Refusal(c.a, c.b, by, stage, c, apart, envelope + grow, grow, unc)
