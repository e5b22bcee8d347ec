"""Smoothing: per drone a QP in Bézier control points over the global step grid, then the shared time warp.

Variables: degree-7 pieces over the drone's active window (first move to last move), 8 control points × (x, y, z)
each; yaw stays 0. A piece covers a run of steps of one action (see DroneQP for the merge levels), and every
step's constraints act on the exact sub-curve of its piece over that step. Constraints: rest at both ends
(velocity and acceleration zero at the scheduled start and goal), C³ continuity at every joint (position,
velocity, acceleration, jerk: the natural maximum for degree 7 with free joints, and what the Mellinger
controller's feed-forward uses), all control points in the step's corridor, and each step's sub-curves on the
drone's side of its separating planes (steps where a pair cannot be separated by planes are pinned to the seed,
the schedule flown rest-to-rest per step). Cost: ∫‖a‖² + 5e-3 ∫‖snap‖² (Hönig et al. 2018). Before its window a
drone holds its start exactly; after it, the firmware holds the goal.

Time: the QPs are solved at the schedule's step durations, toppra finds the joint time-optimal step durations
of that smoothed motion, the QPs are re-solved at those (never faster than the schedule unless `fastest`; with
`fastest`, the steps whose re-solved pieces still exceed the limits are then stretched by their own peak ratio
and solved again), and one exact uniform stretch meets the limits; the fastest verified candidate is flown.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from compiler import bezier, qp, timewarp
from compiler.corridor import Corridors, corridors
from compiler.errors import InfeasibleError
from compiler.grid import StepGrid, quantise_ms
from compiler.separation import SEED, Planes, reseparate, separating_planes
from compiler.trajectory import MAX_POLY4D_PIECES, Trajectory
from mapf.model import Limits, Scene, Schedule

log = logging.getLogger(__name__)

ACCEL_WEIGHT = 1.0
SNAP_WEIGHT = 5e-3
#: Steps shorter than this (s) are weighted as if this long in the cost (constraints stay exact): keeps the
#: 1/T⁷ snap term from swamping the problem's scaling on millisecond steps.
COST_MIN_STEP = 0.1
CONTINUITY = 3
#: Derivatives held at zero at both ends (velocity and acceleration: a hovering drone; its jerk may start at once).
REST = 2
#: Shortest piece (s) of a drone whose trajectory goes into the compressed format.
MIN_STEP_COMPRESSED = 0.3
COMPRESSED_HEADROOM = 0.95
#: The final stretch aims this much below the limits (the verifier samples more densely than the fit).
FIT_MARGIN = 1.005
#: Scaled slack of a plane above which a merged piece is expected to find room (merge levels 4 to 2).
LOOSE = 1.0
#: Rounds (with `fastest`) that stretch just the steps over the limits and solve again.
REFINE = 2
_P = bezier.SIZE


class DroneQP:
    """One drone's QP: its window of steps, pieces (runs of steps), seeds, corridor and planes.

    Pieces: consecutive steps of one action (or one wait) share a piece (those boundaries exist only because other
    drones change action there); every constraint of a step applies to the exact sub-curve of its piece over that
    step's time. Should that QP be infeasible, runs are merged only where no other drone is near: then the seed —
    each piece flown rest-to-rest along its scheduled segment — satisfies every constraint for any step durations."""

    def __init__(
        self,
        i: int,
        grid: StepGrid,
        corr: Corridors,
        planes: Planes,
        pinned: np.ndarray,
        sel_hs: np.ndarray,
        sel_pl: np.ndarray,
        merged: int = 5,
    ):
        act = np.flatnonzero(grid.active[i])
        self.index = i
        self.first = int(act[0])
        self.steps = act
        self.n_steps = len(act)
        self.start = grid.p0[i, self.first]
        self.goal = grid.p1[i, act[-1]]
        p0, p1 = grid.p0[i, act], grid.p1[i, act]
        self.step_seed = p0[:, :, None] + (p1 - p0)[:, :, None] * SEED  # (S, 3, 8): rest-to-rest in every step
        self.step_pinned = pinned[i, act]
        self.action = grid.action[i, act]
        self.step_lo, self.step_hi = corr.lo[i, act], corr.hi[i, act]
        seg = np.stack([grid.seg0[i, act], grid.seg1[i, act]])
        self.step_seg_lo, self.step_seg_hi = seg.min(axis=0), seg.max(axis=0)
        self.grow = corr.radius
        self.local = np.full(grid.n_steps, -1)
        self.local[act] = np.arange(self.n_steps)
        sel_hs = sel_hs[self.local[corr.hs_step[sel_hs]] >= 0]  # halfspaces of the hold steps do not apply
        self.hs_step = self.local[corr.hs_step[sel_hs]]
        self.hs_n_all = corr.hs_normal[sel_hs]
        self.hs_o_all = corr.hs_offset[sel_hs]
        self.set_planes(planes, sel_pl)
        self.set_merged(merged)

    def set_merged(self, merged: int) -> None:
        """Group the window's steps into pieces: runs of one action (pinned steps alone) over 5 = all steps, 4 = runs
        of steps alike in whether their planes leave room (slack ≥ LOOSE), 3 = the same with the crowded runs cut
        into pairs of steps, 2 = only steps whose planes leave room (the others alone), 1 = steps with no other drone
        near (the seed stays feasible: a merged run flies rest-to-rest as a whole); 0 = one piece per step. The
        intermediate levels keep a crowded drone's piece count within its memory."""
        self.merged = merged
        if merged and self.n_steps > 1:
            free = ~self.step_pinned
            same = (self.action[1:] == self.action[:-1]) & free[1:] & free[:-1]
            if merged <= 4:
                tight = self.pl_slack < (LOOSE if merged >= 2 else np.inf)
                near = np.bincount(self.pl_step[tight], minlength=self.n_steps) > 0
                if merged >= 3:
                    same &= near[1:] == near[:-1]
                    if merged == 3:  # cut crowded runs into pairs: a break before every other crowded step
                        run = np.concatenate([[0], np.cumsum(~same)])
                        first = np.searchsorted(run, run)  # index of each step's run start
                        same &= ~(near[1:] & ((np.arange(1, self.n_steps) - first[1:]) % 2 == 0))
                else:
                    same &= ~near[1:] & ~near[:-1]
            self.piece_of = np.concatenate([[0], np.cumsum(~same)])
        else:
            self.piece_of = np.arange(self.n_steps)
        self.k = int(self.piece_of[-1]) + 1
        first = np.searchsorted(self.piece_of, np.arange(self.k))
        self.first_step = first
        last = np.concatenate([first[1:] - 1, [self.n_steps - 1]])
        self.seed = self.step_seed[first, :, 0][:, :, None] + (
            self.step_seed[last, :, -1] - self.step_seed[first, :, 0]
        )[:, :, None] * SEED  # (K, 3, 8) rest-to-rest per piece: a feasible point
        self.pinned = np.flatnonzero(self.step_pinned[first] & (first == last))
        self.lo = np.repeat(self.step_lo[first][:, None, :], _P, axis=1).reshape(-1)
        self.hi = np.repeat(self.step_hi[first][:, None, :], _P, axis=1).reshape(-1)
        self.seg_lo = np.repeat(self.step_seg_lo[first][:, None, :], _P, axis=1).reshape(-1)
        self.seg_hi = np.repeat(self.step_seg_hi[first][:, None, :], _P, axis=1).reshape(-1)
        # a merged piece follows one segment: its first step's corridor is every step's corridor
        keep = np.isin(self.hs_step, first)
        self.hs_k = self.piece_of[self.hs_step[keep]]
        self.hs_n = self.hs_n_all[keep]
        self.hs_o = self.hs_o_all[keep]

    def set_planes(self, planes: Planes, sel: np.ndarray) -> None:
        self.pl_step = self.local[planes.step[sel]]
        self.pl_u0 = planes.u0[sel]
        self.pl_u1 = planes.u1[sel]
        self.pl_w = planes.w[sel]
        self.pl_rhs = planes.rhs[sel]
        self.pl_slack = planes.slack[sel]
        self.pl_other = planes.other[sel]

    @property
    def compressed(self) -> bool:
        """Whether its pieces (with a hold before the window) overflow poly4d: stored as int16 mm control points."""
        return self.k + (self.first > 0) > MAX_POLY4D_PIECES

    def piece_durations(self, step_durations: np.ndarray) -> np.ndarray:
        return np.bincount(self.piece_of, weights=step_durations, minlength=self.k)

    def step_fractions(self, step_durations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each window step's [φ0, φ1] inside its piece (fractions of the piece's duration)."""
        pd = self.piece_durations(step_durations)
        ends = np.cumsum(step_durations)
        piece_start = (ends - step_durations)[self.first_step]
        t0 = ends - step_durations - piece_start[self.piece_of]
        return t0 / pd[self.piece_of], (t0 + step_durations) / pd[self.piece_of]

    def step_ctrl(self, ctrl: np.ndarray, step_durations: np.ndarray) -> np.ndarray:
        """Control points (S, 3, 8) of the solution's sub-curve over every window step."""
        f0, f1 = self.step_fractions(step_durations)
        split = bezier.split_matrices(f0, f1)
        return np.einsum("sjl,sal->saj", split, ctrl[self.piece_of, :3])

    def build(self, step_durations: np.ndarray) -> qp.QP:
        """The canonical QP for the window's step durations (S,) in flight time (s)."""
        durations = self.piece_durations(step_durations)
        k, n = self.k, self.k * _P * 3
        var = np.arange(n).reshape(k, _P, 3)
        # cost: block-diagonal per piece, kron(H, I3), scaled to a unit largest entry
        t_cost = np.maximum(durations, COST_MIN_STEP)[:, None, None]
        h = (ACCEL_WEIGHT / t_cost**3) * bezier.cost_hessian(2) + (SNAP_WEIGHT / t_cost**7) * bezier.cost_hessian(4)
        h = h / h.max()
        rows = np.broadcast_to(var[:, :, None, :], (k, _P, _P, 3))
        cols = np.broadcast_to(var[:, None, :, :], (k, _P, _P, 3))
        vals = np.broadcast_to(h[..., None], (k, _P, _P, 3))
        reg = 1e-6
        diag = np.arange(n)
        P = sp.csc_matrix(
            (np.concatenate([vals.reshape(-1), np.full(n, reg)]),
             (np.concatenate([rows.reshape(-1), diag]), np.concatenate([cols.reshape(-1), diag]))),
            shape=(n, n),
        )
        q = -reg * np.transpose(self.seed, (0, 2, 1)).reshape(-1)
        # Box rows only where the arena cuts the corridor: elsewhere the segment-aligned box is tighter already.
        free_lo, free_hi = self.seg_lo - self.grow, self.seg_hi + self.grow
        binding = np.flatnonzero((self.lo > free_lo + 1e-9) | (self.hi < free_hi - 1e-9))
        box = (np.arange(len(binding)), binding, np.ones(len(binding)), self.lo[binding], self.hi[binding])
        blocks = [self._equalities(var, durations), self._halfspaces(var), self._planes(var, step_durations), box]
        offs = np.cumsum([0] + [len(b[3]) for b in blocks])
        ri = np.concatenate([b[0] + o for b, o in zip(blocks, offs[:-1], strict=True)])
        cj = np.concatenate([b[1] for b in blocks])
        A = sp.csc_matrix((np.concatenate([b[2] for b in blocks]), (ri, cj)), shape=(int(offs[-1]), n))
        lo = np.concatenate([b[3] for b in blocks])
        up = np.concatenate([b[4] for b in blocks])
        return qp.QP(P, q, A, lo, up)

    def _equalities(self, var: np.ndarray, durations: np.ndarray) -> tuple[np.ndarray, ...]:
        """Rest at both ends, pinned pieces at their seed, C^CONTINUITY at every joint."""
        k = self.k
        # rest at both ends: the first and last REST + 1 control points at the start / goal; pinned pieces: the seed
        rj_a = np.concatenate([var[0, : REST + 1].reshape(-1), var[k - 1, _P - 1 - REST :].reshape(-1),
                               var[self.pinned].reshape(-1)])
        rb_a = np.concatenate([np.tile(self.start, REST + 1), np.tile(self.goal, REST + 1),
                               np.transpose(self.step_seed[self.first_step[self.pinned]], (0, 2, 1)).reshape(-1)])
        ri_a = np.arange(len(rj_a))
        rv_a = np.ones(len(rj_a))
        row = len(rj_a)
        if k < 2:
            return ri_a, rj_a, rv_a, rb_a, rb_a
        # C^CONTINUITY joints: (end row_d / T_k^d) P_k - (start row_d / T_{k+1}^d) P_{k+1} = 0, row-normalised
        joints = np.arange(k - 1)
        parts_i, parts_j, parts_v = [ri_a], [rj_a], [rv_a]
        for d in range(CONTINUITY + 1):
            s_row, e_row = bezier.end_derivative_rows(d)
            left = e_row[None, :] / durations[joints, None] ** d  # (J, 8)
            right = -s_row[None, :] / durations[joints + 1, None] ** d
            coef = np.concatenate([left, right], axis=1)  # (J, 16)
            coef /= np.abs(coef).max(axis=1, keepdims=True)
            cols = np.concatenate([var[joints], var[joints + 1]], axis=1)  # (J, 16, 3)
            nz = coef != 0
            for ax in range(3):
                rows = row + np.arange(len(joints))
                row += len(joints)
                parts_i.append(np.repeat(rows, nz.sum(axis=1)))
                parts_j.append(cols[..., ax][nz])
                parts_v.append(coef[nz])
        rb_full = np.concatenate([rb_a, np.zeros(row - len(rb_a))])
        return (np.concatenate(parts_i).astype(np.int64), np.concatenate(parts_j).astype(np.int64),
                np.concatenate(parts_v), rb_full, rb_full)

    def _halfspaces(self, var: np.ndarray) -> tuple[np.ndarray, ...]:
        """nrm · P_j ≥ off for all 8 control points of the halfspace's piece (pinned pieces satisfy them)."""
        keep = ~np.isin(self.hs_k, self.pinned)
        h = int(keep.sum())
        rows = np.arange(h * _P)
        cols = var[self.hs_k[keep]]  # (h, 8, 3)
        vals = np.broadcast_to(self.hs_n[keep][:, None, :], cols.shape)
        return (np.repeat(rows, 3), cols.reshape(-1), vals.reshape(-1), np.repeat(self.hs_o[keep], _P),
                np.full(h * _P, np.inf))

    def _planes(self, var: np.ndarray, step_durations: np.ndarray) -> tuple[np.ndarray, ...]:
        """w · (S P)_j ≤ rhs for the 8 control points of each plane's sub-curve (its step's sub-interval);
        pinned pieces are the seed, which satisfies every plane, so they get none."""
        keep = np.flatnonzero(~np.isin(self.piece_of[self.pl_step], self.pinned))
        r = len(keep)
        if r == 0:
            z = np.zeros(0)
            return z.astype(np.int64), z.astype(np.int64), z, z, z
        step = self.pl_step[keep]
        f0, f1 = self.step_fractions(step_durations)
        span = f1[step] - f0[step]
        split = bezier.split_matrices(f0[step] + self.pl_u0[keep] * span, f0[step] + self.pl_u1[keep] * span)
        coef = split[:, :, :, None] * self.pl_w[keep][:, None, None, :]  # (r, 8 rows, 8 points, 3)
        rows = np.broadcast_to(np.arange(r * _P).reshape(r, _P)[:, :, None, None], coef.shape)
        cols = np.broadcast_to(var[self.piece_of[step]][:, None, :, :], coef.shape)
        nz = np.abs(coef) > 1e-14
        return (rows[nz], cols[nz], coef[nz], np.full(r * _P, -np.inf), np.repeat(self.pl_rhs[keep], _P))

    def to_ctrl(self, x: np.ndarray) -> np.ndarray:
        """Solution → control points (K, 4, 8) (yaw 0)."""
        out = np.zeros((self.k, 4, _P))
        out[:, :3] = np.transpose(x.reshape(self.k, _P, 3), (0, 2, 1))
        return out


def smooth_trajectories(
    grid: StepGrid,
    schedule: Schedule,
    limits: Limits,
    scene: Scene | None,
    tube: float | None,
    fastest: bool,
    iterations: int,
    workers: int | None,
    timings: dict[str, float],
    report: Callable[[str, float], None],
) -> tuple[list[Trajectory], np.ndarray, dict[str, float]]:
    """Smoothed trajectories, the flight times of the grid's boundaries, and reference durations."""
    pb = schedule.problem
    radii = np.array([a.body.radii for a in pb.agents]).reshape(-1, 3)
    r_obs = np.array([a.obstacle_radius for a in pb.agents])
    t0 = time.perf_counter()
    corr = corridors(grid, r_obs, scene, tube)
    timings["corridors"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    planes, pinned = separating_planes(grid, corr, radii)
    timings["planes"] = time.perf_counter() - t0
    report("planes", 1.0)
    t0 = time.perf_counter()
    hs_groups = _groups(corr.hs_drone, pb.n_agents)
    pl_groups = _groups(planes.drone, pb.n_agents)
    movers = [i for i in range(pb.n_agents) if grid.active[i].any()]
    dqps = {i: DroneQP(i, grid, corr, planes, pinned, hs_groups[i], pl_groups[i]) for i in movers}
    timings["pinned_steps"] = float(pinned.sum())
    timings["setup"] = time.perf_counter() - t0

    names = [a.name for a in pb.agents]
    with qp.Pool(workers) as pool:
        solve = _Solver(dqps, names, pool, timings, report)
        return _timed(grid, dqps, planes, radii, limits, fastest, iterations, solve, timings, report)


class _Solver:
    """Solves every drone's QP at given step durations (fewer merges where one is infeasible), timing each stage."""

    def __init__(
        self,
        dqps: dict[int, DroneQP],
        names: list[str],
        pool: qp.Pool,
        timings: dict[str, float],
        report: Callable[[str, float], None],
    ) -> None:
        self.dqps, self.names, self.pool, self.timings, self.report = dqps, names, pool, timings, report

    def __call__(self, durations: np.ndarray, stage: str) -> dict[int, np.ndarray]:
        return _solve_all(self.dqps, durations, self.names, self.pool, self.timings, self.report, stage)


def _timed(
    grid: StepGrid,
    dqps: dict[int, DroneQP],
    planes: Planes,
    radii: np.ndarray,
    limits: Limits,
    fastest: bool,
    iterations: int,
    solve: _Solver,
    timings: dict[str, float],
    report: Callable[[str, float], None],
) -> tuple[list[Trajectory], np.ndarray, dict[str, float]]:
    """The time pipeline (module docstring): schedule timing, toppra's retimings, step refinement, uniform fit."""
    # Compressed drones store int16 mm control points: on short pieces that rounding shows in |v| and |a|
    # (7·0.5 mm/T, 42·1 mm/T²), so the steps of such drones' short pieces are stretched to MIN_STEP_COMPRESSED:
    # predicted from the pieces before solving, and checked again after merge fallbacks.
    sched_d = _steps(np.diff(grid.times), up=True)
    step_floor = _short_piece_floor(dqps, sched_d)
    sched_d = _steps(np.maximum(sched_d, step_floor), up=True)
    ctrl = solve(sched_d, "smooth")
    step_floor = _short_piece_floor(dqps, sched_d)
    if np.any(sched_d < step_floor - 1e-9):
        sched_d = _steps(np.maximum(sched_d, step_floor), up=True)
        ctrl = solve(sched_d, "smooth")
    compressed = any(d.compressed for d in dqps.values())
    extra: dict[str, float] = {}
    vpk, apk = _peaks(dqps, ctrl, sched_d)
    alpha0 = max(1.0, vpk / limits.vmax, np.sqrt(apk / limits.amax))
    extra["uniform_duration"] = float(alpha0 * sched_d.sum())

    floor = np.maximum(step_floor, 1e-3) if fastest else sched_d
    # Headroom for the compressed format's rounding, which the verifier sees in |v| and |a|.
    fit = Limits(limits.vmax * COMPRESSED_HEADROOM, limits.amax * COMPRESSED_HEADROOM) if compressed else limits
    # Candidates: the schedule-timed solution stretched uniformly, and the solutions re-solved at toppra's step
    # durations (never faster than the schedule; with `fastest` also toppra's own), then refined. The fastest
    # one is flown.
    candidates = [(ctrl, _fit_limits(dqps, ctrl, sched_d, floor, fit), _levels(dqps))]
    t0 = time.perf_counter()
    fast = timewarp.toppra_durations(full_ctrl(grid, dqps, ctrl, sched_d), sched_d, limits)
    timings["toppra"] = time.perf_counter() - t0
    report("toppra", 1.0)
    if fast is not None:
        extra["optimal_duration"] = float(fast.sum())
        retimes = [np.maximum(fast, sched_d)] + ([np.maximum(fast, floor)] if fastest else [])
        for k, target in enumerate(retimes):
            durations = _steps(target)
            ctrl = solve(durations, f"retime{k + 1}")
            for it in range(iterations):
                t0 = time.perf_counter()
                planes = reseparate(planes, full_ctrl(grid, dqps, ctrl, durations), radii)
                pl_groups = _groups(planes.drone, len(grid.active))
                for i, d in dqps.items():
                    d.set_planes(planes, pl_groups[i])
                timings[f"reseparate{it + 1}"] = time.perf_counter() - t0
                ctrl = solve(durations, f"iteration{it + 1}")
            fitted = _fit_limits(dqps, ctrl, durations, floor, fit)
            candidates.append((ctrl, fitted, _levels(dqps)))
        # toppra's durations are its own continuous retiming's; the re-solved curves (and pinned steps, which fly
        # the seed's fixed profile) exceed the limits at a few steps. Stretch just those by their peak ratio.
        for k in range(REFINE if fastest else 0):
            demand = _step_demand(grid, dqps, ctrl, durations, fit) * FIT_MARGIN
            if not np.any(demand > 1.0):
                break
            durations = _steps(np.maximum(durations * np.maximum(demand, 1.0), floor))
            ctrl = solve(durations, f"refine{k + 1}")
            candidates.append((ctrl, _fit_limits(dqps, ctrl, durations, floor, fit), _levels(dqps)))
    ctrl, durations, levels = min(candidates, key=lambda c: float(c[1].sum()))
    for i, d in dqps.items():
        if d.merged != levels[i]:
            d.set_merged(levels[i])
    # Merge fallbacks may have left compressed drones with short pieces: stretch those steps and solve again.
    for _ in range(2):
        short = _short_piece_floor(dqps, durations)
        if not np.any(durations < short - 1e-9):
            break
        durations = _steps(np.maximum(durations, short), up=True)
        ctrl = solve(durations, "short")
        fit = Limits(limits.vmax * COMPRESSED_HEADROOM, limits.amax * COMPRESSED_HEADROOM)
        durations = _fit_limits(dqps, ctrl, durations, np.maximum(floor, short), fit)
    flight = np.concatenate([[0.0], np.cumsum(durations)])
    return _trajectories(grid, dqps, ctrl, durations, flight), flight, extra


def _short_piece_floor(dqps: dict[int, DroneQP], durations: np.ndarray) -> np.ndarray:
    """Per step the duration that makes every piece of a compressed drone last at least MIN_STEP_COMPRESSED."""
    floor = np.zeros_like(durations)
    for d in dqps.values():
        if not d.compressed:
            continue
        sd = durations[d.steps]
        scale = np.maximum(MIN_STEP_COMPRESSED / d.piece_durations(sd), 1.0)[d.piece_of]
        floor[d.steps] = np.maximum(floor[d.steps], sd * scale)
    return floor


def _steps(durations: np.ndarray, up: bool = False) -> np.ndarray:
    """Step durations whose boundaries are whole milliseconds (each step ≥ 1 ms; `up`: none gets shorter)."""
    return np.diff(quantise_ms(np.concatenate([[0.0], np.cumsum(durations)]), up=up))


def _fit_limits(
    dqps: dict[int, DroneQP], ctrl: dict[int, np.ndarray], durations: np.ndarray, floor: np.ndarray, limits: Limits
) -> np.ndarray:
    """One uniform stretch (or, where allowed, compression) of all steps so the peaks just meet the limits.

    The control points stay: |v| scales by 1/α and |a| by 1/α² exactly, geometry and separation are unchanged.
    Steps are rounded up to whole ms, which moves joints by under 1 ms (a velocity mismatch of v·δ/T, verified)."""
    vpk, apk = _peaks(dqps, ctrl, durations)
    alpha = max(vpk / limits.vmax, np.sqrt(apk / limits.amax)) * FIT_MARGIN
    alpha = max(alpha, float(np.max(floor / durations)))
    return _steps(durations * alpha, up=True)


def full_ctrl(
    grid: StepGrid, dqps: dict[int, DroneQP], ctrl: dict[int, np.ndarray], durations: np.ndarray
) -> np.ndarray:
    """Control points (n, m, 3, 8) of every drone in every step: sub-curves of its pieces in its window, holds
    elsewhere."""
    out = np.repeat(grid.p0[..., None], _P, axis=3)
    for i, d in dqps.items():
        out[i, d.steps] = d.step_ctrl(ctrl[i], durations[d.steps])
    return out


def _levels(dqps: dict[int, DroneQP]) -> dict[int, int]:
    """Every drone's merge level (a candidate solution is only valid at the levels it was solved at)."""
    return {i: d.merged for i, d in dqps.items()}


def _groups(owner: np.ndarray, n: int) -> list[np.ndarray]:
    order = np.argsort(owner, kind="stable")
    bounds = np.searchsorted(owner[order], np.arange(n + 1))
    return [order[bounds[i] : bounds[i + 1]] for i in range(n)]


def _solve_all(
    dqps: dict[int, DroneQP],
    durations: np.ndarray,
    names: list[str],
    pool: qp.Pool,
    timings: dict[str, float],
    report: Callable[[str, float], None],
    stage: str,
) -> dict[int, np.ndarray]:
    t0 = time.perf_counter()
    ids = list(dqps)
    problems = [dqps[i].build(durations[dqps[i].steps]) for i in ids]
    timings[f"{stage}_build"] = timings.get(f"{stage}_build", 0.0) + time.perf_counter() - t0
    t0 = time.perf_counter()
    sols = pool.solve_many(problems)
    timings[f"{stage}_solve"] = timings.get(f"{stage}_solve", 0.0) + time.perf_counter() - t0
    report(stage, 1.0)
    sol_of = dict(zip(ids, sols, strict=True))
    retry = [i for i in ids if not sol_of[i].ok and dqps[i].merged]
    while retry:  # fewer merges: level 1 has a feasible point by construction
        for i in retry:
            log.info("drone %s: QP %s at merge level %d, retrying finer", names[i], sol_of[i].status, dqps[i].merged)
            dqps[i].set_merged(dqps[i].merged - 1)
        t0 = time.perf_counter()
        again = pool.solve_many([dqps[i].build(durations[dqps[i].steps]) for i in retry])
        timings[f"{stage}_solve"] += time.perf_counter() - t0
        timings["remerged"] = timings.get("remerged", 0.0) + len(retry)
        sol_of.update(zip(retry, again, strict=True))
        retry = [i for i in retry if not sol_of[i].ok and dqps[i].merged]
    out = {}
    for i in ids:
        d, sol = dqps[i], sol_of[i]
        if not sol.ok:
            raise InfeasibleError(
                f"smoothing QP {sol.status} (window steps {d.steps[0]}–{d.steps[-1]}, "
                f"{len(d.pl_step)} separating planes, {len(d.hs_k)} obstacle halfspaces)",
                names[i],
                int(d.steps[0]),
            )
        out[i] = d.to_ctrl(sol.x)
    return out


def _piece_peaks(
    dqps: dict[int, DroneQP], ctrl: dict[int, np.ndarray], durations: np.ndarray
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per drone its pieces' largest sampled |v| and |a| (K,) each (32 samples per piece plus its ends).

    Compressed drones are sampled as stored: control points rounded to whole mm, which shows in |a| on short
    pieces (the rounding does not scale with a stretch, so a fit on it holds for the stored bytes)."""
    out = {}
    for i, d in dqps.items():
        t = d.piece_durations(durations[d.steps])[:, None, None]
        pts = ctrl[i][:, :3]  # (K, 3, 8)
        if d.compressed:
            pts = np.rint(pts * 1000.0) / 1000.0
        v = np.einsum("kaj,uj->kua", pts, _BASIS1) / t
        a = np.einsum("kaj,uj->kua", pts, _BASIS2) / t**2
        out[i] = np.linalg.norm(v, axis=2).max(axis=1), np.linalg.norm(a, axis=2).max(axis=1)
    return out


def _peaks(dqps: dict[int, DroneQP], ctrl: dict[int, np.ndarray], durations: np.ndarray) -> tuple[float, float]:
    """Largest sampled |v| and |a| of all drones' windows."""
    peaks = _piece_peaks(dqps, ctrl, durations).values()
    return max((float(v.max()) for v, _ in peaks), default=0.0), max((float(a.max()) for _, a in peaks), default=0.0)


def _step_demand(
    grid: StepGrid, dqps: dict[int, DroneQP], ctrl: dict[int, np.ndarray], durations: np.ndarray, limits: Limits
) -> np.ndarray:
    """Per grid step the stretch its slowest piece needs to meet the limits: max(v / vmax, √(a / amax)) over drones."""
    out = np.zeros(grid.n_steps)
    for i, (v, a) in _piece_peaks(dqps, ctrl, durations).items():
        d = dqps[i]
        need = np.maximum(v / limits.vmax, np.sqrt(a / limits.amax))[d.piece_of]
        out[d.steps] = np.maximum(out[d.steps], need)
    return out


def _bern_deriv(u: np.ndarray, order: int) -> np.ndarray:
    """(len(u), 8): the `order`-th u-derivative of the Bernstein basis at u."""
    mono = np.zeros((len(u), _P))
    for j in range(order, _P):
        mono[:, j] = np.prod(np.arange(j - order + 1, j + 1)) * u ** (j - order)
    return mono @ bezier.BERNSTEIN_TO_MONOMIAL


_BASIS1 = _bern_deriv(np.linspace(0, 1, 33), 1)
_BASIS2 = _bern_deriv(np.linspace(0, 1, 33), 2)

def _trajectories(
    grid: StepGrid, dqps: dict[int, DroneQP], ctrl: dict[int, np.ndarray], durations: np.ndarray, flight: np.ndarray
) -> list[Trajectory]:
    """Per drone: a hold before its window, its pieces, nothing after (the firmware holds the last point)."""
    n = grid.active.shape[0]
    out = []
    for i in range(n):
        if i not in dqps:
            c = np.zeros((1, 4, _P))
            c[0, :3] = grid.p0[i, 0][:, None]
            out.append(Trajectory.from_bezier(c, np.array([flight[-1]])))
            continue
        d = dqps[i]
        pieces = [ctrl[i]]
        times = [d.piece_durations(durations[d.steps])]
        if d.first > 0:
            c = np.zeros((1, 4, _P))
            c[0, :3] = d.start[:, None]
            pieces.insert(0, c)
            times.insert(0, np.array([flight[d.first]]))
        out.append(Trajectory.from_bezier(np.concatenate(pieces), np.concatenate(times)))
    return out
