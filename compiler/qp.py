"""The canonical QP form and its solver: min ½ xᵀPx + qᵀx  s.t.  l ≤ Ax ≤ u  (l = u for equalities).

Shapes: P (n, n) sparse symmetric, q (n,), A (r, n) sparse, l and u (r,) with ±inf for absent sides. Only
`solve` knows the solver (Clarabel, native API, sparse): measured in the spec at 6.8 ms for 240 variables against
17 ms through cvxpy, and it needs no dense matrix ever.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from enum import StrEnum

import clarabel
import numpy as np
import scipy.sparse as sp

from compiler import knobs


@dataclass(frozen=True, eq=False)
class QP:
    """One quadratic program in canonical form (see the module docstring for shapes)."""

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray  # noqa: E741 - the canonical name
    u: np.ndarray

    @property
    def n_vars(self) -> int:
        return self.P.shape[0]


class QPStatus(StrEnum):
    """How a solve ended. ALMOST is Clarabel's reduced-accuracy solution, to be checked by the caller against its
    rows; the others carry no solution."""

    SOLVED = "solved"
    ALMOST = "almost"
    INFEASIBLE = "infeasible"
    LIMIT = "stopped at its iteration or time limit"
    NUMERICAL = "numerical trouble"


#: Clarabel's status names (SolverStatus) → ours; any other name is NUMERICAL.
_CLARABEL = {
    "Solved": QPStatus.SOLVED, "AlmostSolved": QPStatus.ALMOST,
    "PrimalInfeasible": QPStatus.INFEASIBLE, "DualInfeasible": QPStatus.INFEASIBLE,
    "AlmostPrimalInfeasible": QPStatus.INFEASIBLE, "AlmostDualInfeasible": QPStatus.INFEASIBLE,
    "MaxIterations": QPStatus.LIMIT, "MaxTime": QPStatus.LIMIT,
}


@dataclass(frozen=True, eq=False)
class QPSolution:
    """Solver outcome: status, x (n,) when SOLVED or ALMOST, iterations, seconds."""

    status: QPStatus
    x: np.ndarray | None
    iterations: int
    seconds: float

    @property
    def ok(self) -> bool:
        return self.status == QPStatus.SOLVED


#: Free variables between which Clarabel factors with faer (supernodal) instead of qdldl: faer is 2.4× faster on a
#: 20-drone coupled QP, qdldl 10–20 % faster on the whole-swarm QPs of 100 and 200 drones (35k, 100k variables).
LARGE = 3000
HUGE = 20_000
#: Feasibility tolerance (Clarabel's default) for rows left without free variables by the presolve.
FEAS_TOL = 1e-8


def solve(qp: QP) -> QPSolution:
    """Solve with Clarabel: equality rows → zero cone, each finite side of the others → non-negative cone.

    Presolve (exact): variables fixed by an equality row of one entry are substituted out, so Clarabel factors
    only the free ones; a row left without free variables must hold at the fixed values (else infeasible)."""
    t0 = time.perf_counter()
    A = qp.A.tocsr()
    A.eliminate_zeros()
    eq = qp.l == qp.u
    single = np.flatnonzero(eq & (np.diff(A.indptr) == 1))
    x = np.zeros(qp.n_vars)
    fixed = np.zeros(qp.n_vars, dtype=bool)
    cols = A.indices[A.indptr[single]]
    x[cols] = qp.u[single] / A.data[A.indptr[single]]
    fixed[cols] = True
    free = np.flatnonzero(~fixed)
    shift = A @ x
    lower, upper = qp.l - shift, qp.u - shift
    A = A[:, free]
    empty = np.diff(A.indptr) == 0
    tol = FEAS_TOL * np.maximum(1.0, np.abs(shift[empty]))
    if np.any((lower[empty] > tol) | (upper[empty] < -tol)):
        return QPSolution(QPStatus.INFEASIBLE, None, 0, time.perf_counter() - t0)
    if len(free) == 0:
        return QPSolution(QPStatus.SOLVED, x, 0, time.perf_counter() - t0)
    rows = ~empty
    eq, up, lo = eq & rows, ~eq & rows & np.isfinite(upper), ~eq & rows & np.isfinite(lower)
    Ac = sp.vstack([A[eq], A[up], -A[lo]]).tocsc()
    b = np.concatenate([upper[eq], upper[up], -lower[lo]])
    cones = [clarabel.ZeroConeT(int(eq.sum())), clarabel.NonnegativeConeT(int(up.sum() + lo.sum()))]
    P = qp.P.tocsc()
    q = qp.q[free] + (P @ x)[free]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_threads = 1
    settings.tol_gap_abs = settings.tol_gap_rel = 1e-5  # the objective need not be exact; feasibility stays 1e-8
    if LARGE < len(free) <= HUGE:
        settings.direct_solve_method = "faer"  # supernodal: 2.4× faster than qdldl on a 20-drone coupled QP
    if len(free) > HUGE:
        # measured on the 100- and 200-drone whole-swarm QPs: 23–30 % faster, rows held within 1e-12, objective
        # within 0.6 % (the caller checks every row of the solution anyway)
        settings.iterative_refinement_enable = False
    solver = clarabel.DefaultSolver(sp.triu(P[free][:, free]).tocsc(), q, Ac, b, cones, settings)
    sol = solver.solve()
    status = _CLARABEL.get(str(sol.status).split(".")[-1], QPStatus.NUMERICAL)
    x_free = np.asarray(sol.x, dtype=float)
    if status in (QPStatus.SOLVED, QPStatus.ALMOST) and not np.all(np.isfinite(x_free)):
        status = QPStatus.NUMERICAL
    if status not in (QPStatus.SOLVED, QPStatus.ALMOST):
        return QPSolution(status, None, int(sol.iterations), time.perf_counter() - t0)
    x[free] = x_free
    return QPSolution(status, x, int(sol.iterations), time.perf_counter() - t0)


class Pool:
    """Solves batches of independent QPs, largest first, in worker processes started once and reused until close.

    workers None: 2 processes (at most the CPU count) for batches beyond ~20k variables, else in this process."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    def solve_many(self, qps: Sequence[QP]) -> list[QPSolution]:
        """Solutions in the order of `qps`."""
        workers = self.workers
        if workers is None:
            workers = min(os.cpu_count() or 1, 2) if sum(q.n_vars for q in qps) > knobs.KNOBS.cheap_vars else 1
        if workers <= 1 or len(qps) < 2:
            return [solve(q) for q in qps]
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=workers)
        order = sorted(range(len(qps)), key=lambda i: -qps[i].n_vars)  # big ones first: the batch ends balanced
        out: list[QPSolution | None] = [None] * len(qps)
        for i, sol in zip(order, self._pool.map(solve, [qps[i] for i in order]), strict=True):
            out[i] = sol
        return out  # type: ignore[return-value]

    def close(self) -> None:
        """Stop the worker processes (if any were started)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __enter__(self) -> Pool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def solve_many(qps: Sequence[QP], workers: int | None = None) -> list[QPSolution]:
    """Solve independent QPs, in a process pool when it pays (see Pool)."""
    with Pool(workers) as pool:
        return pool.solve_many(qps)
