"""Verification of what is emitted: the trajectories parsed back from the uploaded bytes, sampled densely.

Checks every pair's ellipsoidal separation, every drone's clearance to every box and the arena (or its tube around
the scheduled segments when there are no boxes), |v| and |a| against the limits, continuity at joints, and start
and end at the scheduled start and goal. Failures are values (drone, time, what), never silently dropped.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from compiler.relative import margin_metres
from core.bodies import separation_radii
from core.model import Limits, Scene
from core.trajectory import Trajectory, power_basis

#: Pairs whose sample boxes are this far apart (normalised) are not sampled in detail.
FAR = 1.5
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
#: The firmware planner's tick (s): a velocity step of Δv there is a set-point acceleration of Δv / tick.
PLANNER_TICK = 0.01


@dataclass(frozen=True)
class Failure:
    """One violated check: which drone (index), when (flight time, s) and what."""

    drone: int
    time: float
    what: str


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


def verify(
    trajectories: Sequence[Trajectory],
    radii: np.ndarray,
    obstacle_radius: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    limits: Limits,
    scene: Scene | None,
    tube: Tube | None = None,
    smooth: bool = True,
    dt: float = SAMPLE_DT,
    margin: float = 0.0,
    compressed: Sequence[bool] | None = None,
) -> Verification:
    """Check emitted trajectories (one per drone, in problem order); `smooth=False` skips |a|, rest and joint
    continuity checks. `margin` (m) is kept beyond every pair's envelope (its radii grown by it) and beyond every
    obstacle radius; `compressed` marks drones stored as int16 mm (their joint tolerance includes the rounding)."""
    n = len(trajectories)
    ts = sample_times(trajectories, dt)
    samples = [t.eval_orders(ts, (0, 1, 2) if smooth else (0, 1), axes=3) for t in trajectories]
    pos = np.stack([s[0] for s in samples])  # (n, T, 3)
    vel = np.stack([s[1] for s in samples])
    acc = np.stack([s[2] for s in samples]) if smooth else None
    fails: list[Failure] = []

    speed = np.linalg.norm(vel, axis=2)
    max_speed = float(speed.max())
    _limit(fails, speed, limits.vmax, ts, "speed", "m/s")
    packed = list(compressed) if compressed is not None else [False] * n
    joints = [_joint_jumps(t) for t in trajectories]  # per drone (k − 1, 3): position, velocity, acceleration
    jumps = np.array([j.max(axis=0) if len(j) else np.zeros(3) for j in joints])  # (n, 3)
    max_jump, max_acc_jump = float(jumps[:, 1].max()), float(jumps[:, 2].max())
    if acc is not None:  # smooth
        accel = np.linalg.norm(acc, axis=2)
        max_accel = float(accel.max())
        _limit(fails, accel, limits.amax, ts, "acceleration", "m/s²")
        for i, t in enumerate(trajectories):
            _continuity(fails, i, t, joints[i], packed[i])
    else:
        max_accel = max(max_jump, _end_step(trajectories)) / PLANNER_TICK
    for i in np.flatnonzero(jumps[:, 0] > POS_TOL).tolist():
        fails.append(Failure(i, 0.0, f"position jumps by {jumps[i, 0]:.4f} m at a joint"))
    _ends(fails, trajectories, starts, goals, smooth)

    radii = np.asarray(radii, dtype=float)
    sep_m = None
    if margin > 0:
        _separation(fails, pos, radii, ts, grow=margin)
        min_sep, sep_m = _separation(None, pos, radii, ts)
    else:
        min_sep, sep_m = _separation(fails, pos, radii, ts)
    min_clear = None
    if scene is not None:
        min_clear = _clearance(fails, pos, np.asarray(obstacle_radius, dtype=float), scene, ts, margin)
    max_tube = _tube(fails, pos, ts, tube) if tube is not None else None
    fails.sort(key=lambda f: (f.time, f.drone))
    return Verification(min_sep, min_clear, max_tube, max_speed, max_accel, max_jump, tuple(fails[: 20 * max(n, 1)]),
                        max_acc_jump, margin, sep_m)


def _limit(fails: list[Failure], norm: np.ndarray, bound: float, ts: np.ndarray, what: str, unit: str) -> None:
    over = norm > bound * (1 + LIMIT_TOL)
    for i in np.flatnonzero(over.any(axis=1)).tolist():
        k = int(np.argmax(norm[i]))
        fails.append(Failure(i, float(ts[k]), f"{what} {norm[i, k]:.3f} {unit} exceeds the limit {bound:g} {unit}"))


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
        fails.append(Failure(i, float(t[k]), f"not smooth at a joint: velocity jumps {j[k, 1] * 1000:.1f} mm/s, "
                             f"acceleration {j[k, 2]:.3f} m/s² (allowed {vel[k] * 1000:.1f} mm/s, {acc[k]:.3f} m/s²)"))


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
        if np.linalg.norm(p0 - starts[i]) > POS_TOL:
            fails.append(Failure(i, 0.0, f"starts at {np.round(p0, 4).tolist()}, not at {starts[i].tolist()}"))
        if np.linalg.norm(p1 - goals[i]) > POS_TOL:
            fails.append(Failure(i, t.duration, f"ends at {np.round(p1, 4).tolist()}, not at {goals[i].tolist()}"))
        if smooth:
            ends = np.array([0.0, t.duration])
            v = np.linalg.norm(t.eval(ends, 1)[:, :3], axis=1).max()
            a = np.linalg.norm(t.eval(ends, 2)[:, :3], axis=1).max()
            if v > 1e-3 or a > 1e-2:
                fails.append(Failure(i, 0.0, f"not at rest at its ends (|v| {v:.4f} m/s, |a| {a:.4f} m/s²)"))


def _separation(
    fails: list[Failure] | None, pos: np.ndarray, radii: np.ndarray, ts: np.ndarray, grow: float = 0.0,
    chunk: int = 32, batch: int = 1024,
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
    if fails is not None:
        what = "separation" if grow == 0 else f"separation (envelope grown by the {grow:g} m margin)"
        for q in np.flatnonzero(best < 1 - SEP_TOL).tolist():
            fails.append(Failure(int(ii[q]), float(ts[when[q]]), f"{what} {best[q]:.3f} from drone #{int(jj[q])}"))
    worst = np.argsort(best)[:64]  # the pairs that come closest
    gap = margin_metres(pos[jj[worst], when[worst]] - pos[ii[worst], when[worst]], c[worst] - grow)
    return float(best.min()), float(gap.min())


def _clearance(
    fails: list[Failure], pos: np.ndarray, r: np.ndarray, scene: Scene, ts: np.ndarray, margin: float = 0.0
) -> float:
    gaps = np.stack([scene.clearance(p) for p in pos]) - r[:, None]  # (n, T)
    for i in np.flatnonzero(gaps.min(axis=1) < margin - POS_TOL).tolist():
        k = int(np.argmin(gaps[i]))
        if gaps[i, k] < 0:
            fails.append(Failure(i, float(ts[k]), f"obstacle sphere {-gaps[i, k]:.3f} m into a box or the arena wall"))
        else:
            fails.append(Failure(i, float(ts[k]), f"obstacle sphere {gaps[i, k]:.3f} m from a box or the arena wall, "
                                 f"inside the {margin:g} m margin"))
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
        fails.append(Failure(i, float(ts[k]), f"{dist[i, k]:.3f} m from its scheduled segment (tube {tube.radius} m)"))
    return float(dist.max())


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p (…, 3) to segments [a, b] (…, 3)."""
    ab = b - a
    ll = np.einsum("...k,...k->...", ab, ab)
    s = np.clip(np.divide(np.einsum("...k,...k->...", p - a, ab), ll, out=np.zeros_like(ll), where=ll > 0), 0.0, 1.0)
    return np.linalg.norm(p - a - s[..., None] * ab, axis=-1)
