"""The smoothing QPs: one sparse QP per group of coupled drones in Bézier control points, solved at given step
durations.

Variables: degree-7 pieces over each drone's window (first move to last move), 8 control points × (x, y, z); yaw
stays 0. Constraints (compiler.constraints): rest at both ends, C³ joints in flight time, every piece in its
corridor and obstacle halfspaces, and every nearby pair's relative motion in its relative safe corridor. The
relative rows couple two drones, so drones are solved together per connected component of the pair graph
(components in parallel). The layout starts with one piece per action and is refined only where the seed — every
piece rest-to-rest along its segment — breaks a relative row, so each QP has a feasible point by construction
and no step is ever flown rest-to-rest on purpose. A drone that refinement would push out of poly4d (more pieces
than its memory holds in that format) keeps one piece per action, as long as its QP keeps every row without the
seed (`Smoother.relaxed`); should a solve there fail, the timing starts again on the refined layout (`relaxed`).
Cost: ∫‖a‖² + 5e-3 ∫‖snap‖² (Hönig et al. 2018).
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Generic, NamedTuple, Protocol, TypeVar

import numpy as np
import scipy.sparse as sp

from compiler import knobs, qp
from compiler.constraints import Constraint, Continuity, Corridor, Halfspaces, Relative, Rest, Rows
from compiler.corridor import corridors
from compiler.diagnostics import Recorder
from compiler.flight import Swarm
from compiler.grid import StepGrid
from compiler.layout import Frame, Layout, coarsest, frame, refine, to_ctrl
from compiler.relative import Units, pair_radii, relative_units
from core import bezier
from core.trajectory import MAX_POLY4D_PIECES

log = logging.getLogger(__name__)

_P = bezier.SIZE
_T = TypeVar("_T")


@dataclass(frozen=True)
class Relaxation(Generic[_T]):
    """What `relaxed` ran: its value, how many drones were relaxed, and whether a relaxed solve failed (the value
    then comes from the refined layout)."""

    value: _T
    drones: int
    failed: bool


def relaxed(sm: Smoother, durations: np.ndarray, run: Callable[[Smoother], _T]) -> Relaxation[_T]:
    """`run` on the relaxed smoother of `sm`'s layout refined at `durations` (Smoother.relaxed), or if a solve
    there fails, on `sm` itself, where every QP has its seed (so is `run` when no drone needs relaxing)."""
    sm.frames(durations)  # refine first: whether a drone is compressed depends on it
    loose = sm.relaxed()
    if loose is None:
        return Relaxation(run(sm), 0, False)
    drones = int(loose.unrefined.sum())
    try:
        return Relaxation(run(loose), drones, False)
    except RelaxFailed as exc:
        log.info("%s: timing again on the refined layout", exc)
        return Relaxation(run(sm), drones, True)


def grid_problem(g: StepGrid, swarm: Swarm, rec: Recorder | None = None) -> tuple[Smoothing, Units, Units]:
    """The smoothing problem on grid `g` (rows: rest, continuity, corridors, obstacle halfspaces; the relative rows
    of its units) and its units and holds; `rec` times the corridors and the units."""
    t0 = time.perf_counter()
    corr = corridors(g, swarm.r_obs + swarm.margin, swarm.scene, swarm.tube)
    t1 = time.perf_counter()
    units, holds = relative_units(g, corr, swarm.radii, swarm.margin)
    if rec is not None:
        rec.add("corridors", t1 - t0)
        rec.add("units", time.perf_counter() - t1)
    seg = np.stack([g.seg0, g.seg1])
    cons = (Rest(), Continuity(), Corridor(corr, seg.min(axis=0), seg.max(axis=0)), Halfspaces(corr))
    return Smoothing(g, cons, Relative(units, g.p0)), units, holds


@dataclass
class Solved:
    """One solve of every moving drone: control points per drone (K_i, 4, 8), their frames, the durations (and,
    once measured, its pieces' peaks: timing.piece_peaks)."""

    ctrl: dict[int, np.ndarray]
    frames: list[Frame]
    durations: np.ndarray
    cost: float
    peaks: tuple[Layout, dict[int, tuple[np.ndarray, np.ndarray]]] | None = None

    def piece_durations(self, i: int) -> np.ndarray:
        fr = self.frame_of(i)
        return fr.T[fr.piece_drone == i]

    def frame_of(self, i: int) -> Frame:
        for fr in self.frames:
            if i in fr.drones:
                return fr
        raise KeyError(i)


class RelaxFailed(Exception):
    """A QP of the relaxed layout (Smoother.relaxed) failed: the seed is no fallback there."""


class CostTerm(Protocol):
    """An extra term of the QP's cost: per frame the (P, q) added to the smoothing cost; `key` identifies it by
    value (the solver's cache)."""

    @property
    def key(self) -> bytes: ...

    def terms(self, fr: Frame) -> tuple[sp.csc_matrix, np.ndarray]: ...


@dataclass(frozen=True, eq=False)
class Smoothing:
    """The smoothing problem, immutable: the step grid, the QP's rows (`cons` and the relative rows) and extra cost
    terms; its drones grouped by coupling, and `key`, which identifies it by value."""

    grid: StepGrid
    cons: tuple[Constraint, ...]
    relative: Relative
    costs: tuple[CostTerm, ...] = ()

    @cached_property
    def components(self) -> list[np.ndarray]:
        return components(self.grid, self.relative.units)

    @cached_property
    def key(self) -> bytes:
        h = hashlib.sha256()
        u = self.relative.units
        for a in (self.grid.times, self.grid.active, u.i, u.j, u.s0, u.s1, u.w, u.rhs):
            h.update(np.ascontiguousarray(a).tobytes())
        for c in self.costs:
            h.update(c.key)
        return h.digest()

    def assemble(self, fr: Frame) -> tuple[Assembled, np.ndarray]:
        """The frame's QP with every constraint's rows and every cost term, and its seed."""
        prob, seed = assemble(fr, [*self.cons, self.relative])
        for c in self.costs:
            P, q = c.terms(fr)
            prob = Assembled(qp.QP(prob.qp.P + P, prob.qp.q + q, prob.qp.A, prob.qp.l, prob.qp.u), prob.rows)
        return prob, seed


class Refined(NamedTuple):
    """A refined layout, its frames at the durations it was refined for, and how many units cut it."""

    layout: Layout
    frames: list[Frame]
    units: int


def refined(problem: Smoothing, layout: Layout, durations: np.ndarray, kept: np.ndarray) -> Refined:
    """`layout` refined until the seed at `durations` satisfies every relative row of `problem` (but those of the
    units `kept`)."""
    units = problem.relative.units
    count = 0
    for _ in range(problem.grid.n_steps + 1):
        frs = [frame(problem.grid, layout, c, durations) for c in problem.components]
        bad = np.zeros(len(units), dtype=bool)
        for fr in frs:
            rows = problem.relative.rows(fr)
            bad[rows.tag[rows.violated(fr.seed())]] = True
        bad &= ~kept
        if not bad.any():
            break
        layout = refine(layout, units, bad)
        count += int(bad.sum())
    return Refined(layout, frs, count)


class Solver:
    """Solves frame QPs in a process pool, and remembers every solve by value (problem, layout, durations): one
    whose inputs are unchanged is not repeated (the default and `fastest` share toppra's retiming and its rounds)."""

    def __init__(self, pool: qp.Pool, rec: Recorder) -> None:
        self.pool, self.rec = pool, rec
        self._cache: dict[tuple[bytes, bytes, bytes], Solved] = {}

    def known(self, key: tuple[bytes, bytes, bytes]) -> Solved | None:
        """The solve made with these inputs, if any (counted as reused)."""
        hit = self._cache.get(key)
        if hit is not None:
            self.rec.diagnostics.reused_solves += 1
        return hit

    def remember(self, key: tuple[bytes, bytes, bytes], sol: Solved) -> None:
        self._cache[key] = sol

    def solve(self, qps: list[qp.QP], stage: str) -> list[qp.QPSolution]:
        """Solutions of `qps` in order, timed and reported as `stage`."""
        t0 = time.perf_counter()
        sols = self.pool.solve_many(qps)
        self.rec.add(f"{stage}_solve", time.perf_counter() - t0)
        self.rec.report(stage, 1.0)
        return sols


class Smoother:
    """Solves a smoothing problem at given step durations, refining its layout wherever the seed breaks a row (the
    layout and the problem change only through its methods)."""

    def __init__(self, problem: Smoothing, layout: Layout, solver: Solver, names: list[str],
                 unrefined: np.ndarray | None = None) -> None:
        self.problem, self.layout, self.solver, self.names = problem, layout, solver, names
        #: drones whose relative refinement is withheld (`relaxed`): their units' rows are kept without the seed
        n = problem.grid.active.shape[0]
        self.unrefined = np.zeros(n, dtype=bool) if unrefined is None else unrefined

    @property
    def grid(self) -> StepGrid:
        return self.problem.grid

    @property
    def relative(self) -> Relative:
        return self.problem.relative

    @property
    def rec(self) -> Recorder:
        return self.solver.rec

    def use(self, problem: Smoothing) -> None:
        """Solve `problem` from now on (the same grid: re-fitted relative rows, other cost terms)."""
        self.problem = problem

    def compressed(self, i: int) -> bool:
        """Whether drone i's pieces (with a hold before its window) overflow poly4d (stored as int16 mm)."""
        first = int(np.argmax(self.grid.active[i]))
        return int(self.layout.n_pieces[i]) + (first > 0) > MAX_POLY4D_PIECES

    def relaxed(self) -> Smoother | None:
        """A smoother of the same problem and solver with the relative refinement withheld from the drones it made
        compressed (None: there are none); this one is unchanged. Their units' rows lose the seed as a feasible
        point, but the QP has kept them anyway in every case measured (hall_3d: both its compressed drones, 181
        rows the seed breaks; 200 drones: 33). With one piece per action a drone often fits poly4d again (exact
        joints), and otherwise has fewer of the short pieces whose min_step_compressed floor slows the whole shared
        warp. A failed solve there raises RelaxFailed (`relaxed` then runs on this smoother)."""
        drones = [i for i in range(self.grid.active.shape[0]) if self.grid.active[i].any() and self.compressed(i)]
        if not drones:
            return None
        cuts = self.layout.cuts.copy()
        cuts[drones] = coarsest(self.grid).cuts[drones]
        unrefined = self.unrefined.copy()
        unrefined[drones] = True
        return Smoother(self.problem, Layout(cuts, self.layout.active), self.solver, self.names, unrefined)

    def frames(self, durations: np.ndarray) -> list[Frame]:
        """Frames of every component at `durations`, the layout refined first (`refined`; the units of the drones
        `relaxed` left unrefined kept as they are)."""
        t0 = time.perf_counter()
        units = self.relative.units
        self.layout, frs, count = refined(self.problem, self.layout, durations,
                                          self.unrefined[units.i] | self.unrefined[units.j])
        self.rec.diagnostics.refined_units += count
        self.rec.add("layout", time.perf_counter() - t0)
        return frs

    def solve(self, durations: np.ndarray, stage: str) -> Solved:
        return self.solve_many([durations], stage)[0]

    def solve_many(self, durations: list[np.ndarray], stage: str) -> list[Solved]:
        """Solve at several step durations in one batch (a pool of two processes solves two whole-swarm QPs at
        once: speculative candidates cost one solve's wall time); a solve already made is not repeated."""
        found = {k: hit for k, d in enumerate(durations) if (hit := self.solver.known(self._key(d))) is not None}
        todo = [k for k in range(len(durations)) if k not in found]
        if todo:
            for k, sol in zip(todo, self._solve_batch([durations[k] for k in todo], stage), strict=True):
                found[k] = sol
                self.solver.remember(self._key(durations[k]), sol)  # at the layout it was solved on
        return [found[k] for k in range(len(durations))]

    def _key(self, durations: np.ndarray) -> tuple[bytes, bytes, bytes]:
        return self.problem.key, self.layout.cuts.tobytes(), durations.tobytes()

    def _solve_batch(self, durations: list[np.ndarray], stage: str) -> list[Solved]:
        t0 = time.perf_counter()
        while True:  # one layout for every candidate: refining for one may cut pieces another was framed with
            layout = self.layout
            frs_all = [self.frames(d) for d in durations]
            if np.array_equal(self.layout.cuts, layout.cuts):
                break
        problems = [[self.problem.assemble(fr) for fr in frs] for frs in frs_all]
        self.rec.add(f"{stage}_build", time.perf_counter() - t0)
        sols = iter(self.solver.solve([p.qp for probs in problems for p, _ in probs], stage))
        out = []
        for d, frs, probs in zip(durations, frs_all, problems, strict=True):
            ctrl: dict[int, np.ndarray] = {}
            cost = 0.0
            for fr, (prob, x_seed) in zip(frs, probs, strict=True):
                x = self._checked(next(sols), fr, prob, x_seed, stage)
                cost += float(0.5 * x @ (prob.qp.P @ x) + prob.qp.q @ x)
                ctrl.update(to_ctrl(fr, x))
            out.append(Solved(ctrl, frs, d, cost))
        return out

    def _checked(self, sol: qp.QPSolution, fr: Frame, prob: Assembled, x_seed: np.ndarray, stage: str) -> np.ndarray:
        """The solution's point, or where it failed or breaks a row, the seed (RelaxFailed on a relaxed layout)."""
        x = sol.x
        if x is not None and not np.any(prob.violated(x, 1e-6)):
            return x
        if self.unrefined[fr.drones].any():
            raise RelaxFailed(f"the relaxed layout's QP {sol.status} at stage {stage}")
        # Numerically failed (the QP is feasible by construction): fly the feasible seed, and say so.
        who = ", ".join(self.names[i] for i in fr.drones[:5])
        log.warning("smoothing QP %s for drones %s…: flying their seed (rest-to-rest pieces)", sol.status, who)
        self.rec.diagnostics.seed_fallbacks += 1
        return x_seed


@dataclass(frozen=True, eq=False)
class Assembled:
    """A frame's QP and the stacked rows it came from (for checking a solution against them)."""

    qp: qp.QP
    rows: Rows

    def violated(self, x: np.ndarray, tol: float) -> np.ndarray:
        return self.rows.violated(x, tol)


def assemble(fr: Frame, cons: list[Constraint]) -> tuple[Assembled, np.ndarray]:
    """The frame's canonical QP (cost per piece, every constraint's rows stacked) and its seed."""
    k, n = fr.n_pieces, fr.n_vars
    var = np.arange(n).reshape(k, _P, 3)
    t_med = float(np.median(fr.T))
    t_cost = np.maximum(fr.T, knobs.KNOBS.cost_min_fraction * t_med)[:, None, None]
    # snap weighed at the frame's own time scale: a uniform stretch scales every term alike, so it leaves the
    # minimiser unchanged and the peaks scale exactly (|v| by 1/α, |a| by 1/α²) — the final stretch is predictable
    snap = knobs.KNOBS.snap_weight * (t_med / knobs.KNOBS.snap_ref_piece) ** 4
    h = (knobs.KNOBS.accel_weight / t_cost**3) * bezier.cost_hessian(2) + (snap / t_cost**7) * bezier.cost_hessian(4)
    h = knobs.KNOBS.cost_scale * h / t_med  # ∫‖a‖² dt over a median piece: ≈ 1 at 1 m/s², then scaled for the solver
    rows = np.broadcast_to(var[:, :, None, :], (k, _P, _P, 3))
    cols = np.broadcast_to(var[:, None, :, :], (k, _P, _P, 3))
    vals = np.broadcast_to(h[..., None], (k, _P, _P, 3))
    diag = np.arange(n)
    P = sp.csc_matrix(
        (np.concatenate([vals.reshape(-1), np.full(n, knobs.KNOBS.reg)]),
         (np.concatenate([rows.reshape(-1), diag]), np.concatenate([cols.reshape(-1), diag]))),
        shape=(n, n),
    )
    seed = fr.seed()
    q = -knobs.KNOBS.reg * seed
    blocks = [c.rows(fr) for c in cons]
    offs = np.cumsum([0] + [b.n_rows for b in blocks])
    stacked = Rows(
        np.concatenate([b.row + o for b, o in zip(blocks, offs[:-1], strict=True)]),
        np.concatenate([b.col for b in blocks]),
        np.concatenate([b.val for b in blocks]),
        np.concatenate([b.lo for b in blocks]),
        np.concatenate([b.hi for b in blocks]),
        np.concatenate([b.tag for b in blocks]),
    )
    A = sp.csc_matrix((stacked.val, (stacked.row, stacked.col)), shape=(int(offs[-1]), n))
    return Assembled(qp.QP(P, q, A, stacked.lo, stacked.hi), stacked), seed


def components(grid: StepGrid, units: Units) -> list[np.ndarray]:
    """Moving drones grouped by coupling: two drones share a QP when a unit has pieces of both."""
    n = grid.active.shape[0]
    parent = np.arange(n)

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = int(parent[a])
        return a

    both = grid.active[units.i, units.s0] & grid.active[units.j, units.s0]
    for a, b in zip(units.i[both].tolist(), units.j[both].tolist(), strict=True):
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    movers = np.flatnonzero(grid.active.any(axis=1))
    roots = np.array([find(int(i)) for i in movers], dtype=np.int64)
    return [movers[roots == r] for r in np.unique(roots)]


def full_ctrl(grid: StepGrid, sol: Solved) -> np.ndarray:
    """Control points (n, m, 3, 8) of every drone in every step: sub-curves of its pieces, holds elsewhere."""
    out = np.repeat(grid.p0[..., None], _P, axis=3)
    for fr in sol.frames:
        di, steps = np.nonzero(fr.step_piece >= 0)
        piece = fr.step_piece[di, steps]
        f0, f1 = fr.fractions(piece, steps, steps + 1)
        split = bezier.split_matrices(f0, f1)
        pts = np.concatenate([sol.ctrl[i][:, :3] for i in fr.drones.tolist()])  # frame piece order
        out[di, steps] = np.einsum("sjl,sal->saj", split, pts[piece])
    return out


def reseparate(sm: Smoother, sol: Solved, swarm: Swarm) -> Units:
    """Units with normals re-fitted to the smoothed relative curves where that keeps the solution feasible.

    Per unit the new normal points along the centroid of its relative control points (scaled); it replaces the old
    one only if every relative control point of the current solution keeps the unit's bound on its side, so the
    current solution stays feasible and the re-solved cost cannot rise."""
    u = sm.relative.units
    c = pair_radii(swarm.radii, u.i, u.j, swarm.margin)
    total = np.zeros((len(u), 3))
    count = np.zeros(len(u))
    lowest = np.full(len(u), np.inf)
    tags_all, pts_all = [], []
    for fr in sol.frames:
        x = np.concatenate([np.transpose(sol.ctrl[i][:, :3], (0, 2, 1)).reshape(-1) for i in fr.drones.tolist()])
        tags, pts = sm.relative.points(fr, x)
        tags_all.append(tags)
        pts_all.append(pts)
    tags = np.concatenate(tags_all)
    pts = np.concatenate(pts_all) / c[tags][:, None, :]  # scaled
    np.add.at(total, tags, pts.sum(axis=1))
    np.add.at(count, tags, _P)
    nrm = total / np.maximum(np.linalg.norm(total, axis=1), 1e-12)[:, None]
    proj = np.einsum("qla,qa->ql", pts, nrm[tags]).min(axis=1)
    np.minimum.at(lowest, tags, proj)
    ok = (count > 0) & (lowest >= u.rhs + 1e-6)
    return u.refit(nrm / c, ok)

