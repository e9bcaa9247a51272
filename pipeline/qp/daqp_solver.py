"""DAQP, the dual active-set backend (C, made for embedded MPC).

:class:`DaqpParametric` sets its workspace up once for constant ``P, G, A`` and warm-starts each
solve from the previous active set: the controller's real-time solver (on its 30- to 90-variable
dense QPs an order of magnitude faster than an interior-point method). :func:`solve_daqp` is the
one-shot form. DAQP wants a positive definite P for an exact answer (with a semidefinite one it
iterates on a proximal term).

DAQP (and numba, for :mod:`gravcomp.pipeline.qp.two_sided`) is imported on first use, so importing this
module stays light.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from gravcomp.pipeline.qp.problem import Problem, dense
from gravcomp.pipeline.qp.solution import Solution, finite

DAQP_STATUS = {1: "Solved", 2: "SolvedSoft", -1: "PrimalInfeasible", -2: "Cycling", -3: "Unbounded",
               -4: "MaxIterations", -5: "NonConvex", -6: "OverdeterminedInitialActiveSet"}
"""DAQP's exit flags by name; only 1 (``Solved``) counts as found, any other flag is ``Exit<flag>``."""

DAQP_PRIMAL_TOL = 1e-10
"""DAQP's primal feasibility tolerance for the controller's QP [m]."""

EQUALITY = 5
"""DAQP's sense flag of an equality row (``blower = bupper``)."""


class DaqpParametric:
    """DAQP on a QP with constant ``P`` (n, n), ``G`` (m, n) and optional ``A`` (p, n) (made dense);
    ``q``, ``h`` and ``b`` change per solve. DAQP is handed ``[A; V]``: the equalities as rows
    ``b ≤ A x ≤ b``, then G's distinct rows V, each with both its bounds
    (:class:`~gravcomp.pipeline.qp.two_sided.TwoSidedRows`: the controller's 520 one-sided rows
    are 230, and a solve takes about half the time). A QP whose bounds cross is reported
    ``PrimalInfeasible`` without a solve (DAQP's warm start does not survive one).
    """

    def __init__(self, P: Any, G: Any, A: Any = None) -> None:
        import daqp

        from gravcomp.pipeline.qp.two_sided import INFINITY, TwoSidedRows  # compiled: numba on first use

        self.P = dense(P)
        self.G = dense(G)
        self.n = self.P.shape[0]
        self.p = 0 if A is None else A.shape[0]
        self.two_sided = TwoSidedRows.of(self.G)
        rows = self.two_sided.rows
        # every array handed to the workspace is kept here, alive as long as the workspace
        self._rows = np.ascontiguousarray(rows if A is None else np.vstack([dense(A), rows]))
        total = self._rows.shape[0]
        self._sense = np.concatenate([np.full(self.p, EQUALITY), np.zeros(rows.shape[0])]).astype(np.int32)
        self._q0, self._upper0, self._lower0 = np.zeros(self.n), np.zeros(total), np.full(total, -INFINITY)
        self._model = daqp.Model()
        self._model.setup(self.P, self._q0, self._rows, self._upper0, self._lower0, self._sense)
        self._model.settings = {**self._model.settings, "primal_tol": DAQP_PRIMAL_TOL}
        # load the compiled kernels now, not in the first solve (a controller's first QP step)
        self.two_sided.bounds(np.zeros(self.two_sided.m), DAQP_PRIMAL_TOL)
        self.two_sided.multipliers(np.zeros(rows.shape[0]), np.zeros(self.two_sided.m))

    def solve(self, q: np.ndarray, h: np.ndarray, b: np.ndarray | None = None) -> Solution:
        """Solve with ``q`` (n,), ``h`` (m,) and, with equality rows, ``b`` (p,), warm-started from
        the previous active set; never raises on a failed solve (``found`` False, x NaN where no
        solve ran). ``solve_time_s``: the call's wall time [s]."""
        start = time.perf_counter()
        upper, lower, crossed = self.two_sided.bounds(h, DAQP_PRIMAL_TOL)
        if crossed:
            return Solution(x=np.full(self.n, np.nan), z=None, found=False, status=DAQP_STATUS[-1], iterations=0,
                            solve_time_s=time.perf_counter() - start)
        if self.p:
            upper, lower = np.concatenate([b, upper]), np.concatenate([b, lower])
        self._model.update(f=q, bupper=upper, blower=lower)
        x, fval, flag, info = self._model.solve()
        status = DAQP_STATUS.get(int(flag), f"Exit{int(flag)}")
        iterations, lam = (int(info.get("iterations", 0)), info.get("lam")) if isinstance(info, dict) else (0, None)
        x = np.asarray(x, dtype=float)
        found, status = finite(x, int(flag) == 1, status)
        z = None if lam is None else self.two_sided.multipliers(np.asarray(lam, dtype=float)[self.p:], h)
        return Solution(x=x, z=z, found=found, status=status, iterations=iterations,
                        solve_time_s=time.perf_counter() - start, objective=float(fval) if found else float("nan"))


def solve_daqp(problem: Problem) -> Solution:
    """Solve ``problem`` once with DAQP (its matrices made dense; no G: no inequality rows).

    Returns:
        The solution; ``found`` False on any flag but 1. ``solve_time_s``: the solve's wall time,
        setup excluded [s].
    """
    G = np.zeros((0, problem.n)) if problem.G is None else problem.G
    h = np.zeros(0) if problem.h is None else problem.h
    return DaqpParametric(problem.P, G, problem.A).solve(problem.q, h, problem.b)
