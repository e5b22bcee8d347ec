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
seed (`Smoother.relax`); should a solve there fail, the timing starts again on the refined layout (`relaxed`).
Cost: ∫‖a‖² + 5e-3 ∫‖snap‖² (Hönig et al. 2018).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import scipy.sparse as sp

from compiler import qp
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

ACCEL_WEIGHT = 1.0
#: Snap weight (Hönig et al. 2018: 5e-3 in seconds) at a frame whose median piece lasts SNAP_REF_PIECE s.
SNAP_WEIGHT = 5e-3
SNAP_REF_PIECE = 0.5
#: Pieces shorter than this fraction of the frame's median piece are weighted as if that long in the cost
#: (constraints stay exact): keeps the 1/T⁷ snap term of millisecond pieces from swamping the QP's scaling.
COST_MIN_FRACTION = 0.25
#: Weight pulling the solution towards the seed (keeps the QP strictly convex where the cost is flat).
REG = 1e-6
#: The cost's unit: a piece flown at 1 m/s² costs ≈ COST_SCALE. Clarabel (its tolerances, equilibration bounds and
#: regularisation fixed) stops early on this QP at small objective scales — with the rest points substituted out
#: its own objective carries a constant ≈ 4e9 × the optimal cost (aviary_3d_8_margin) — and returned "almost
#: solved" points at up to twice the optimal cost, 5.7× over the limits at the plan's pace there. Measured on the
#: QPs of that scene, aviary_3d, hall_3d and 50 drones: within 0.1 % of the best objective, in the fewest
#: iterations, at 1e6–1e10; inaccurate at 1–1e4, failing at 1e12.
COST_SCALE = 1e8
_P = bezier.SIZE
_T = TypeVar("_T")


def relaxed(sm: Smoother, run: Callable[[bool], _T], failed: Callable[[], None]) -> _T:
    """`run(True)`, which relaxes `sm`'s layout (Smoother.relax), or if a solve there fails (then `failed()`),
    `run(False)` on the refined layout, where every QP has its seed."""
    try:
        return run(True)
    except RelaxFailed as exc:
        log.info("%s: timing again on the refined layout", exc)
        failed()
        sm.unrelax()
        return run(False)


def grid_constraints(
    g: StepGrid, swarm: Swarm, rec: Recorder | None = None
) -> tuple[list[Constraint], Relative, Units, Units]:
    """The QP's rows on grid `g` (rest, continuity, corridors, obstacle halfspaces; the relative rows of its units)
    and its units and holds; `rec` times the corridors and the units."""
    t0 = time.perf_counter()
    corr = corridors(g, swarm.r_obs + swarm.margin, swarm.scene, swarm.tube)
    t1 = time.perf_counter()
    units, holds = relative_units(g, corr, swarm.radii, swarm.margin)
    if rec is not None:
        rec.add("corridors", t1 - t0)
        rec.add("units", time.perf_counter() - t1)
    seg = np.stack([g.seg0, g.seg1])
    cons: list[Constraint] = [Rest(), Continuity(), Corridor(corr, seg.min(axis=0), seg.max(axis=0)),
                              Halfspaces(corr)]
    return cons, Relative(units, g.p0), units, holds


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
    """A QP of the relaxed layout (Smoother.relax) failed: the seed is no fallback there."""


class Smoother:
    """Solves the coupled QPs at given step durations, refining the layout wherever the seed breaks a row."""

    def __init__(self, grid: StepGrid, cons: list[Constraint], relative: Relative, layout: Layout,
                 names: list[str], rec: Recorder) -> None:
        self.grid, self.cons, self.relative, self.layout = grid, cons, relative, layout
        self.names, self.rec = names, rec
        self.pool: qp.Pool | None = None
        #: drones whose relative refinement is withheld (relax), and the refined layout to go back to
        self.unrefined = np.zeros(grid.active.shape[0], dtype=bool)
        self._refined: Layout | None = None
        self._cache: dict[bytes, tuple[Relative, np.ndarray, Solved]] = {}
        self.components = components(grid, relative.units)

    def compressed(self, i: int) -> bool:
        """Whether drone i's pieces (with a hold before its window) overflow poly4d (stored as int16 mm)."""
        first = int(np.argmax(self.grid.active[i]))
        return int(self.layout.n_pieces[i]) + (first > 0) > MAX_POLY4D_PIECES

    def relax(self) -> int:
        """Withhold the relative refinement from the drones it made compressed; how many. Their units' rows lose
        the seed as a feasible point, but the QP has kept them anyway in every case measured (hall_3d: both its
        compressed drones, 181 rows the seed breaks; 200 drones: 33). With one piece per action a drone often fits
        poly4d again (exact joints), and otherwise has fewer of the short pieces whose MIN_STEP_COMPRESSED floor
        slows the whole shared warp. A failed solve raises RelaxFailed (the caller times again after `unrelax`)."""
        drones = [i for i in range(self.grid.active.shape[0]) if self.grid.active[i].any() and self.compressed(i)]
        if not drones:
            return 0
        self._refined = self.layout
        cuts = self.layout.cuts.copy()
        cuts[drones] = coarsest(self.grid).cuts[drones]
        self.layout = Layout(cuts, self.layout.active)
        self.unrefined[drones] = True
        return len(drones)

    def unrelax(self) -> None:
        """Back to the refined layout, where every QP has its seed."""
        if self._refined is not None:
            self.layout, self._refined = self._refined, None
        self.unrefined[:] = False

    def frames(self, durations: np.ndarray) -> list[Frame]:
        """Frames of every component, the layout refined until the seed satisfies every relative row (but those
        of the drones `relax` left unrefined)."""
        t0 = time.perf_counter()
        units = self.relative.units
        kept = self.unrefined[units.i] | self.unrefined[units.j]
        for _ in range(self.grid.n_steps + 1):
            frs = [frame(self.grid, self.layout, c, durations) for c in self.components]
            bad = np.zeros(len(units), dtype=bool)
            for fr in frs:
                rows = self.relative.rows(fr)
                bad[rows.tag[rows.violated(fr.seed())]] = True
            bad &= ~kept
            if not bad.any():
                break
            self.layout = refine(self.layout, self.relative.units, bad)
            self.rec.diagnostics.refined_units += int(bad.sum())
        self.rec.add("layout", time.perf_counter() - t0)
        return frs

    def solve(self, durations: np.ndarray, stage: str) -> Solved:
        return self.solve_many([durations], stage)[0]

    def solve_many(self, durations: list[np.ndarray], stage: str) -> list[Solved]:
        """Solve at several step durations in one batch (a pool of two processes solves two whole-swarm QPs at
        once: speculative candidates cost one solve's wall time). A solve whose inputs are unchanged (durations,
        relative rows, layout) is not repeated: the default and `fastest` share toppra's retiming and its rounds."""
        found: dict[int, Solved] = {}
        for k, d in enumerate(durations):
            hit = self._cache.get(d.tobytes())
            if hit is not None and hit[0] is self.relative and np.array_equal(hit[1], self.layout.cuts):
                found[k] = hit[2]
        todo = [k for k in range(len(durations)) if k not in found]
        self.rec.diagnostics.reused_solves += len(found)
        if todo:
            for k, sol in zip(todo, self._solve_batch([durations[k] for k in todo], stage), strict=True):
                found[k] = sol
                self._cache[durations[k].tobytes()] = (self.relative, self.layout.cuts, sol)
        return [found[k] for k in range(len(durations))]

    def assemble(self, fr: Frame) -> tuple[Assembled, np.ndarray]:
        """The frame's QP with every constraint's rows, and its seed (compiler.fastest adds a cost term)."""
        return assemble(fr, [*self.cons, self.relative])

    def _solve_batch(self, durations: list[np.ndarray], stage: str) -> list[Solved]:
        t0 = time.perf_counter()
        while True:  # one layout for every candidate: refining for one may cut pieces another was framed with
            layout = self.layout
            frs_all = [self.frames(d) for d in durations]
            if np.array_equal(self.layout.cuts, layout.cuts):
                break
        problems = [[self.assemble(fr) for fr in frs] for frs in frs_all]
        self.rec.add(f"{stage}_build", time.perf_counter() - t0)
        t0 = time.perf_counter()
        assert self.pool is not None
        sols = iter(self.pool.solve_many([p.qp for probs in problems for p, _ in probs]))
        self.rec.add(f"{stage}_solve", time.perf_counter() - t0)
        self.rec.report(stage, 1.0)
        out = []
        for d, frs, probs in zip(durations, frs_all, problems, strict=True):
            ctrl: dict[int, np.ndarray] = {}
            cost = 0.0
            for fr, (prob, x_seed) in zip(frs, probs, strict=True):
                sol = next(sols)
                x = sol.x
                if x is None or np.any(prob.violated(x, 1e-6)):
                    if self.unrefined[fr.drones].any():
                        raise RelaxFailed(f"the relaxed layout's QP {sol.status} at stage {stage}")
                    # Numerically failed (the QP is feasible by construction): fly the feasible seed, and say so.
                    who = ", ".join(self.names[i] for i in fr.drones[:5])
                    log.warning("smoothing QP %s for drones %s…: flying their seed (rest-to-rest pieces)", sol.status,
                                who)
                    self.rec.diagnostics.seed_fallbacks += 1
                    x = x_seed
                cost += float(0.5 * x @ (prob.qp.P @ x) + prob.qp.q @ x)
                ctrl.update(to_ctrl(fr, x))
            out.append(Solved(ctrl, frs, d, cost))
        return out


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
    t_cost = np.maximum(fr.T, COST_MIN_FRACTION * t_med)[:, None, None]
    # snap weighed at the frame's own time scale: a uniform stretch scales every term alike, so it leaves the
    # minimiser unchanged and the peaks scale exactly (|v| by 1/α, |a| by 1/α²) — the final stretch is predictable
    snap = SNAP_WEIGHT * (t_med / SNAP_REF_PIECE) ** 4
    h = (ACCEL_WEIGHT / t_cost**3) * bezier.cost_hessian(2) + (snap / t_cost**7) * bezier.cost_hessian(4)
    h = COST_SCALE * h / t_med  # ∫‖a‖² dt over a median piece: ≈ 1 at 1 m/s², then scaled for the solver
    rows = np.broadcast_to(var[:, :, None, :], (k, _P, _P, 3))
    cols = np.broadcast_to(var[:, None, :, :], (k, _P, _P, 3))
    vals = np.broadcast_to(h[..., None], (k, _P, _P, 3))
    diag = np.arange(n)
    P = sp.csc_matrix(
        (np.concatenate([vals.reshape(-1), np.full(n, REG)]),
         (np.concatenate([rows.reshape(-1), diag]), np.concatenate([cols.reshape(-1), diag]))),
        shape=(n, n),
    )
    seed = fr.seed()
    q = -REG * seed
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

