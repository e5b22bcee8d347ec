"""Verification of what is emitted: the trajectories parsed back from the uploaded bytes, sampled densely.

Checks every pair's ellipsoidal separation, every drone's clearance to every box and the arena (or its tube around
the scheduled segments when there are no boxes), |v| and |a| against the limits, continuity at joints, and start
and end at the scheduled start and goal. Failures are data (the check, drone(s), time, value and limit, with the
sentence made from them), never silently dropped.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from compiler.relative import margin_metres
from core.bodies import separation_radii
from core.model import Limits, Scene
from core.trajectory import Trajectory, TrajectoryFormat, power_basis
from formats.bundle import BundleDrone

#: Pairs whose sample boxes are this far apart (normalised) are not sampled in detail.
FAR = 1.5
#: The separation check screens samples in chunks of CHUNK, pairs in batches of BATCH (memory).
CHUNK = 32
BATCH = 1024
#: Sampling period (s): the firmware's planner runs at 100 Hz.
SAMPLE_DT = 0.01
#: Allowed shortfall of the normalised separation (1.0 = touching): ~1 mm on the 0.24 m horizontal radius.
SEP_TOL = 5e-3
#: Position tolerance (m) for clearance, tube, start/goal and joints (int16 mm quantisation is ±0.5 mm).
POS_TOL = 1e-3
#: Relative tolerance on the speed and acceleration limits.
LIMIT_TOL = 1e-3
#: Velocity (m/s) and acceleration (m/s²) jumps allowed at a joint of a smoothed poly4d trajectory (float32).
VEL_TOL = 1e-3
ACC_TOL = 2e-2
#: Compressed trajectories round control points to whole mm (±0.5 mm): at a joint of pieces T_l, T_r that moves
#: the end velocity 7(P7 − P6)/T by ≤ 7 mm/T and the acceleration 42(P7 − 2P6 + P5)/T² by ≤ 84 mm/T² per side
#: and axis.
ROUND_M = 1e-3
#: |v| (m/s) and |a| (m/s²) allowed at the ends of a smoothed trajectory (at rest).
REST_V = 1e-3
REST_A = 1e-2
#: The firmware planner's tick (s): a velocity step of Δv there is a set-point acceleration of Δv / tick.
PLANNER_TICK = 0.01


class Check(StrEnum):
    """What a failure violates (units: m/s, m/s², m; separation normalised, 1.0 = touching)."""

    SPEED = "speed"
    ACCELERATION = "acceleration"
    POSITION_JUMP = "position jump"
    VELOCITY_JUMP = "velocity jump"
    ACCELERATION_JUMP = "acceleration jump"
    START = "start"
    GOAL = "goal"
    REST_SPEED = "speed at rest"
    REST_ACCELERATION = "acceleration at rest"
    SEPARATION = "separation"
    CLEARANCE = "clearance"
    TUBE = "tube"


_UNIT = {Check.SPEED: "m/s", Check.ACCELERATION: "m/s²", Check.REST_SPEED: "m/s", Check.REST_ACCELERATION: "m/s²"}


@dataclass(frozen=True)
class Failure:
    """One violated check: which (`check`), which drone (index; `other`: the second drone of a pair), when (flight
    time, s), the value measured and the limit it breaks (separation and clearance: the least allowed, else the
    most); `what` is the sentence made from them."""

    drone: int
    time: float
    check: Check
    value: float
    limit: float
    other: int | None = None

    @property
    def what(self) -> str:
        v, lim, c = self.value, self.limit, self.check
        if c in (Check.SPEED, Check.ACCELERATION):
            return f"{c} {v:.3f} {_UNIT[c]} exceeds the limit {lim:g} {_UNIT[c]}"
        if c in (Check.REST_SPEED, Check.REST_ACCELERATION):
            return f"not at rest at its ends ({c} {v:.4f} {_UNIT[c]}, allowed {lim:g} {_UNIT[c]})"
        if c is Check.POSITION_JUMP:
            return f"position jumps by {v:.4f} m at a joint"
        if c is Check.VELOCITY_JUMP:
            return f"not smooth at a joint: velocity jumps {v * 1000:.1f} mm/s (allowed {lim * 1000:.1f} mm/s)"
        if c is Check.ACCELERATION_JUMP:
            return f"not smooth at a joint: acceleration jumps {v:.3f} m/s² (allowed {lim:.3f} m/s²)"
        if c in (Check.START, Check.GOAL):
            return f"{'starts' if c is Check.START else 'ends'} {v:.4f} m from its scheduled {c}"
        if c is Check.SEPARATION:
            return f"separation {v:.3f} from drone #{self.other} (at least {lim:.3f})"
        if c is Check.CLEARANCE:
            if v < 0:
                return f"obstacle sphere {-v:.3f} m into a box or the arena wall"
            return f"obstacle sphere {v:.3f} m from a box or the arena wall, inside the {lim:g} m margin"
        return f"{v:.3f} m from its scheduled segment (tube {lim} m)"


@dataclass(frozen=True)
class Verification:
    """Margins of the emitted plan and every failed check (empty = safe to fly).

    min_separation: smallest ellipsoid-normalised distance of any pair (1.0 = touching; inf for one drone);
    min_clearance: smallest gap between an obstacle sphere and a box or arena wall (m; None without a scene);
    max_tube: largest distance from a scheduled segment (m; None unless in tube mode);
    max_speed, max_accel: largest |v|, |a| (m/s, m/s²); for unsmoothed plans max_accel is the largest velocity step
    over one 10 ms planner tick; max_jump, max_accel_jump: largest velocity (m/s) and acceleration (m/s²) jump at a
    joint; margin: the metres asked beyond the envelope and the obstacle radius; separation_m: the smallest gap
    (m) by which a pair stays outside its envelope grown on every axis (at each pair's closest samples)."""

    min_separation: float
    min_clearance: float | None
    max_tube: float | None
    max_speed: float
    max_accel: float
    max_jump: float
    failures: tuple[Failure, ...]
    max_accel_jump: float = 0.0
    margin: float = 0.0
    separation_m: float | None = None

    @property
    def ok(self) -> bool:
        return not self.failures


@dataclass(frozen=True, eq=False)
class Tube:
    """Keep-within-tube data: radius (m), step boundaries in flight time (m + 1,), segments seg0, seg1 (n, m, 3)."""

    radius: float
    times: np.ndarray
    seg0: np.ndarray
    seg1: np.ndarray


def sample_times(trajectories: Sequence[Trajectory], dt: float = SAMPLE_DT) -> np.ndarray:
    """A dense common time grid: every piece boundary of every drone plus a uniform grid of period ≤ dt."""
    end = max(t.duration for t in trajectories)
    uniform = np.linspace(0.0, end, int(np.ceil(end / dt)) + 1)
    return np.unique(np.concatenate([uniform, *(t.starts for t in trajectories)]))


@dataclass(frozen=True, eq=False)
class Fleet:
    """The drones verified: envelope radii (n, 3), obstacle radii (n,), scheduled starts and goals (n, 3), which
    are stored compressed (int16 mm: their joint tolerance includes the rounding) and the margin (m) kept beyond
    every pair's envelope (its radii grown by it) and beyond every obstacle radius."""

    radii: np.ndarray
    obstacle_radius: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    compressed: Sequence[bool] | None = None
    margin: float = 0.0

    @classmethod
    def of(cls, drones: Sequence[BundleDrone], margin: float) -> Fleet:
        """The fleet of a bundle's (or a compile's) drones."""
        return cls(np.array([d.body_radii for d in drones]), np.array([d.obstacle_radius for d in drones]),
                   np.array([d.start for d in drones]), np.array([d.goal for d in drones]),
                   [d.format == TrajectoryFormat.COMPRESSED for d in drones], margin)


def verify(
    trajectories: Sequence[Trajectory], fleet: Fleet, limits: Limits, scene: Scene | None, tube: Tube | None = None,
    smooth: bool = True,
) -> Verification:
    """Check emitted trajectories (one per drone of `fleet`, in problem order); `smooth=False` skips |a|, rest and
    joint continuity checks."""
    n = len(trajectories)
    ts = sample_times(trajectories, SAMPLE_DT)
    samples = [t.eval_orders(ts, (0, 1, 2) if smooth else (0, 1), axes=3) for t in trajectories]
    pos = np.stack([s[0] for s in samples])  # (n, T, 3)
    vel = np.stack([s[1] for s in samples])
    acc = np.stack([s[2] for s in samples]) if smooth else None
    fails: list[Failure] = []

    speed = np.linalg.norm(vel, axis=2)
    max_speed = float(speed.max())
    _limit(fails, speed, limits.vmax, ts, Check.SPEED)
    packed = list(fleet.compressed) if fleet.compressed is not None else [False] * n
    margin = fleet.margin
    joints = [_joint_jumps(t) for t in trajectories]  # per drone (k − 1, 3): position, velocity, acceleration
    jumps = np.array([j.max(axis=0) if len(j) else np.zeros(3) for j in joints])  # (n, 3)
    max_jump, max_acc_jump = float(jumps[:, 1].max()), float(jumps[:, 2].max())
    if acc is not None:  # smooth
        accel = np.linalg.norm(acc, axis=2)
        max_accel = float(accel.max())
        _limit(fails, accel, limits.amax, ts, Check.ACCELERATION)
        for i, t in enumerate(trajectories):
            _continuity(fails, i, t, joints[i], packed[i])
    else:
        max_accel = max(max_jump, _end_step(trajectories)) / PLANNER_TICK
    for i in np.flatnonzero(jumps[:, 0] > POS_TOL).tolist():
        fails.append(Failure(i, 0.0, Check.POSITION_JUMP, float(jumps[i, 0]), POS_TOL))
    _ends(fails, trajectories, fleet.starts, fleet.goals, smooth)

    radii = np.asarray(fleet.radii, dtype=float)
    sep_m = None
    if margin > 0:
        _separation(fails, pos, radii, ts, grow=margin)
        min_sep, sep_m = _separation(None, pos, radii, ts)
    else:
        min_sep, sep_m = _separation(fails, pos, radii, ts)
    min_clear = None
    if scene is not None:
        min_clear = _clearance(fails, pos, np.asarray(fleet.obstacle_radius, dtype=float), scene, ts, margin)
    max_tube = _tube(fails, pos, ts, tube) if tube is not None else None
    fails.sort(key=lambda f: (f.time, f.drone))
    return Verification(min_sep, min_clear, max_tube, max_speed, max_accel, max_jump, tuple(fails[: 20 * max(n, 1)]),
                        max_acc_jump, margin, sep_m)


def _limit(fails: list[Failure], norm: np.ndarray, bound: float, ts: np.ndarray, check: Check) -> None:
    over = norm > bound * (1 + LIMIT_TOL)
    for i in np.flatnonzero(over.any(axis=1)).tolist():
        k = int(np.argmax(norm[i]))
        fails.append(Failure(i, float(ts[k]), check, float(norm[i, k]), bound))


def _joint_jumps(traj: Trajectory) -> np.ndarray:
    """(k − 1, 3) position, velocity and acceleration jumps (m, m/s, m/s²) at every joint of the pieces."""
    if traj.n_pieces < 2:
        return np.zeros((0, 3))
    out = []
    for order in (0, 1, 2):
        left = np.einsum("kaj,kj->ka", traj.coeffs[:-1, :3], power_basis(traj.durations[:-1], order))
        right = traj.coeffs[1:, :3, order] * (2.0 if order == 2 else 1.0)
        out.append(np.linalg.norm(left - right, axis=1))
    return np.stack(out, axis=1)


def _joint_tolerance(traj: Trajectory, compressed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Allowed velocity and acceleration jumps (k − 1,) at every joint (the compressed rounding added)."""
    d = traj.durations
    vel = np.full(len(d) - 1, VEL_TOL)
    acc = np.full(len(d) - 1, ACC_TOL)
    if compressed:
        vel = vel + np.sqrt(3) * 7 * ROUND_M * (1 / d[:-1] + 1 / d[1:])  # per axis, so √3 on the norm
        acc = acc + np.sqrt(3) * 84 * ROUND_M * (1 / d[:-1] ** 2 + 1 / d[1:] ** 2)
    return vel, acc


def _continuity(fails: list[Failure], i: int, traj: Trajectory, j: np.ndarray, compressed: bool) -> None:
    """Velocity and acceleration continuous at every joint (jumps j from _joint_jumps) of a smoothed trajectory,
    within the tolerances; the first joint that is not is reported."""
    if not len(j):
        return
    vel, acc = _joint_tolerance(traj, compressed)
    bad = np.flatnonzero((j[:, 1] > vel) | (j[:, 2] > acc))
    if len(bad):
        k = int(bad[0])
        t = traj.starts[1:-1]
        if j[k, 1] > vel[k]:
            fails.append(Failure(i, float(t[k]), Check.VELOCITY_JUMP, float(j[k, 1]), float(vel[k])))
        else:
            fails.append(Failure(i, float(t[k]), Check.ACCELERATION_JUMP, float(j[k, 2]), float(acc[k])))


def _end_step(trajectories: Sequence[Trajectory]) -> float:
    """Largest velocity step at the start and the end of any trajectory (from and to rest)."""
    v0 = max(float(np.linalg.norm(t.coeffs[0, :3, 1])) for t in trajectories)
    v1 = max(float(np.linalg.norm(t.eval(np.array([t.duration]), 1)[0, :3])) for t in trajectories)
    return max(v0, v1)


def _ends(
    fails: list[Failure], trajs: Sequence[Trajectory], starts: np.ndarray, goals: np.ndarray, smooth: bool
) -> None:
    for i, t in enumerate(trajs):
        p0 = t.eval(np.array([0.0]))[0, :3]
        p1 = t.eval(np.array([t.duration]))[0, :3]
        off0, off1 = float(np.linalg.norm(p0 - starts[i])), float(np.linalg.norm(p1 - goals[i]))
        if off0 > POS_TOL:
            fails.append(Failure(i, 0.0, Check.START, off0, POS_TOL))
        if off1 > POS_TOL:
            fails.append(Failure(i, t.duration, Check.GOAL, off1, POS_TOL))
        if smooth:
            ends = np.array([0.0, t.duration])
            v = float(np.linalg.norm(t.eval(ends, 1)[:, :3], axis=1).max())
            a = float(np.linalg.norm(t.eval(ends, 2)[:, :3], axis=1).max())
            if v > REST_V:
                fails.append(Failure(i, 0.0, Check.REST_SPEED, v, REST_V))
            elif a > REST_A:
                fails.append(Failure(i, 0.0, Check.REST_ACCELERATION, a, REST_A))


def _separation(
    fails: list[Failure] | None, pos: np.ndarray, radii: np.ndarray, ts: np.ndarray, grow: float = 0.0
) -> tuple[float, float | None]:
    """Smallest normalised distance over all pairs and samples (drones hold their last point after the end).

    Samples are grouped in chunks; a pair's chunk whose bounding boxes are at scaled distance ≥ FAR is skipped
    (its separation there is at least that bound), every other pair-chunk is sampled in full, and a pair whose
    skipped bound is below the smallest sampled distance of all pairs is then sampled everywhere — so the minimum
    is exact. With `grow` the envelope's radii are grown by it (the margin); failures go to `fails` if given.
    Returns the minimum and the smallest gap in metres (margin_metres at each pair's closest sample)."""
    n, t_len, _ = pos.shape
    if n < 2:
        return float("inf"), None
    chunk, batch = CHUNK, BATCH
    n_chunks = -(-t_len // chunk)
    padded = np.concatenate([pos, np.repeat(pos[:, -1:], n_chunks * chunk - t_len, axis=1)], axis=1)
    blocks = padded.reshape(n, n_chunks, chunk, 3)
    bmin, bmax = blocks.min(axis=2), blocks.max(axis=2)  # (n, C, 3)
    ii, jj = np.triu_indices(n, 1)
    c = separation_radii(radii[ii], radii[jj]) + grow  # (p, 3)
    best = np.full(len(ii), np.inf)  # smallest sampled distance per pair
    bound_far = np.full(len(ii), np.inf)  # smallest bound of its skipped chunks
    when = np.zeros(len(ii), dtype=np.int64)
    for lo in range(0, len(ii), batch):
        p = np.arange(lo, min(lo + batch, len(ii)))
        a, b = ii[p], jj[p]
        gap = np.maximum(np.maximum(bmin[b] - bmax[a], bmin[a] - bmax[b]), 0.0) / c[p, None, :]
        bound = np.linalg.norm(gap, axis=2)  # (batch, C)
        far = bound >= FAR
        bound_far[p] = np.where(far, bound, np.inf).min(axis=1)
        pk, ck = np.nonzero(~far)
        if len(pk) == 0:
            continue
        d = (blocks[a[pk], ck] - blocks[b[pk], ck]) / c[p[pk], None, :]  # (N, chunk, 3)
        dist = np.sqrt(np.einsum("ntk,ntk->nt", d, d))
        k = dist.argmin(axis=1)
        m = dist[np.arange(len(pk)), k]
        order = np.lexsort((m, pk))  # per pair its smallest chunk minimum first
        first = order[np.concatenate([[True], pk[order][1:] != pk[order][:-1]])]
        sel = p[pk[first]]
        better = m[first] < best[sel]
        best[sel[better]] = m[first][better]
        when[sel[better]] = np.minimum(ck[first][better] * chunk + k[first][better], t_len - 1)
    exact = best.min()
    for q in np.flatnonzero(bound_far < exact).tolist():  # a bound might be the minimum: sample it all
        d = (pos[ii[q]] - pos[jj[q]]) / c[q]
        dist = np.sqrt(np.einsum("tk,tk->t", d, d))
        best[q], when[q] = dist.min(), int(dist.argmin())
    if fails is not None:  # with `grow`: the envelope grown by the margin
        for q in np.flatnonzero(best < 1 - SEP_TOL).tolist():
            fails.append(Failure(int(ii[q]), float(ts[when[q]]), Check.SEPARATION, float(best[q]), 1 - SEP_TOL,
                                 int(jj[q])))
    worst = np.argsort(best)[:64]  # the pairs that come closest
    gap = margin_metres(pos[jj[worst], when[worst]] - pos[ii[worst], when[worst]], c[worst] - grow)
    return float(best.min()), float(gap.min())


def _clearance(
    fails: list[Failure], pos: np.ndarray, r: np.ndarray, scene: Scene, ts: np.ndarray, margin: float = 0.0
) -> float:
    gaps = np.stack([scene.clearance(p) for p in pos]) - r[:, None]  # (n, T)
    for i in np.flatnonzero(gaps.min(axis=1) < margin - POS_TOL).tolist():
        k = int(np.argmin(gaps[i]))
        fails.append(Failure(i, float(ts[k]), Check.CLEARANCE, float(gaps[i, k]), margin))
    return float(gaps.min())


def _tube(fails: list[Failure], pos: np.ndarray, ts: np.ndarray, tube: Tube) -> float:
    """Largest distance of a sample from the segment of its step (either step at a boundary)."""
    m = len(tube.times) - 1
    kr = np.clip(np.searchsorted(tube.times, ts, side="right") - 1, 0, m - 1)
    kl = np.clip(np.searchsorted(tube.times, ts, side="left") - 1, 0, m - 1)
    right = _seg_dist(pos, tube.seg0[:, kr], tube.seg1[:, kr])
    dist = np.minimum(right, _seg_dist(pos, tube.seg0[:, kl], tube.seg1[:, kl]))
    for i in np.flatnonzero(dist.max(axis=1) > tube.radius + POS_TOL).tolist():
        k = int(np.argmax(dist[i]))
        fails.append(Failure(i, float(ts[k]), Check.TUBE, float(dist[i, k]), tube.radius))
    return float(dist.max())


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p (…, 3) to segments [a, b] (…, 3)."""
    ab = b - a
    ll = np.einsum("...k,...k->...", ab, ab)
    s = np.clip(np.divide(np.einsum("...k,...k->...", p - a, ab), ll, out=np.zeros_like(ll), where=ll > 0), 0.0, 1.0)
    return np.linalg.norm(p - a - s[..., None] * ab, axis=-1)
