"""Clarabel, the interior-point backend: a sparse one-shot solve and a parametric dense one.

- :func:`solve_clarabel` — one problem, sparse, Clarabel's default settings (equilibration
  optional); used by the feasibility check and the plan.
- :class:`ClarabelParametric` — constant ``P, G, A`` set up once (presolve off, tolerances
  :data:`CLARABEL_TOL`), ``q, h, b`` updated per solve; the controller's reference solver.

Clarabel is imported on first use, so importing this module stays light.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from gravcomp.pipeline.qp.problem import Problem, dense
from gravcomp.pipeline.qp.solution import Solution, finite

CLARABEL_TOL = 1e-10
"""Clarabel's gap, feasibility and KKT-ratio tolerances for the controller's QP [-]."""

SOLVED = ("Solved",)
"""Clarabel's statuses accepted as a solution."""

ALMOST_SOLVED = "AlmostSolved"
"""Clarabel's status of a solution at reduced accuracy (accepted on request only)."""


def _status(sol: Any) -> str:
    """Clarabel's status as a string (``SolverStatus.Solved`` → ``"Solved"``)."""
    return str(sol.status).split(".")[-1]


def solve_clarabel(problem: Problem, *, verbose: bool = False, accept_almost: bool = False,
                   equilibrate: bool = True, refine: bool = True) -> Solution:
    """Solve ``problem`` once with Clarabel, its matrices made sparse (CSC).

    Args:
        problem: the QP; P's upper triangle only is passed on; entries of h ≥ 1e20 are dropped by
            Clarabel's presolve.
        verbose: Clarabel's progress printout.
        accept_almost: also accept ``AlmostSolved`` (reduced accuracy) as found.
        equilibrate: Clarabel's row/column scaling (False halves the iterations of the plan's QP,
            whose rows are already in metres).
        refine: Clarabel's iterative refinement of each linear solve (False: 45 % less time on the
            plan's QP, the same solution there to its tolerance; a caller falls back to True on a
            failure).

    Returns:
        The solution; ``found`` False (objective nan) on any other status. ``z``: (m,)
        multipliers of ``G x ≤ h``; ``solve_time_s``: Clarabel's solve time [s].
    """
    import clarabel

    P = sp.triu(sp.csc_matrix(problem.P), format="csc")
    blocks, rhs, cones = [], [], []
    p = 0
    if problem.A is not None and problem.A.shape[0]:
        p = problem.A.shape[0]
        blocks.append(sp.csc_matrix(problem.A))
        rhs.append(np.asarray(problem.b, dtype=float))
        cones.append(clarabel.ZeroConeT(p))
    if problem.G is not None:
        blocks.append(sp.csc_matrix(problem.G))
        rhs.append(np.asarray(problem.h, dtype=float))
        cones.append(clarabel.NonnegativeConeT(problem.G.shape[0]))
    rows = sp.vstack(blocks, format="csc") if blocks else sp.csc_matrix((0, problem.n))
    settings = clarabel.DefaultSettings()
    settings.verbose = verbose
    settings.equilibrate_enable = equilibrate
    settings.iterative_refinement_enable = refine
    solver = clarabel.DefaultSolver(P, np.asarray(problem.q, dtype=float), rows,
                                    np.concatenate(rhs) if rhs else np.zeros(0), cones, settings)
    sol = solver.solve()
    status = _status(sol)
    found = status in SOLVED + ((ALMOST_SOLVED,) if accept_almost else ())
    return Solution(x=np.asarray(sol.x), z=np.asarray(sol.z)[p:], found=found, status=status,
                    iterations=int(sol.iterations), solve_time_s=float(sol.solve_time),
                    objective=float(sol.obj_val) if found else float("nan"))


class ClarabelParametric:
    """Clarabel on a QP with constant ``P`` (n, n), ``G`` (m, n) and optional ``A`` (p, n) (made dense);
    ``q``, ``h`` and ``b`` change per solve (presolve off, so the data's structure stays fixed).

    Accepts ``Solved`` only; a finite x is required too (:func:`~gravcomp.pipeline.qp.solution.finite`).
    """

    def __init__(self, P: Any, G: Any, A: Any = None) -> None:
        import clarabel

        self.P = dense(P)
        self.G = dense(G)
        n, m = self.P.shape[0], self.G.shape[0]
        self.p = 0 if A is None else A.shape[0]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        settings.input_sparse_dropzeros = False
        # the controller's variables are position increments of µm to mm: ask for solutions to ~1e-9 m
        settings.tol_gap_abs = settings.tol_gap_rel = CLARABEL_TOL
        settings.tol_feas = settings.tol_ktratio = CLARABEL_TOL
        P_up = sp.triu(sp.csc_matrix(self.P), format="csc")
        rows = sp.csc_matrix(self.G if A is None else np.vstack([dense(A), self.G]))
        cones = ([clarabel.ZeroConeT(self.p)] if self.p else []) + [clarabel.NonnegativeConeT(m)]
        self._solver = clarabel.DefaultSolver(P_up, np.zeros(n), rows, np.ones(self.p + m), cones, settings)

    def solve(self, q: np.ndarray, h: np.ndarray, b: np.ndarray | None = None) -> Solution:
        """Solve with ``q`` (n,), ``h`` (m,) and, with equality rows, ``b`` (p,); never raises on a
        failed solve (``found`` False). ``solve_time_s``: the call's wall time [s]."""
        start = time.perf_counter()
        if self.p:
            h = np.concatenate([b, h])
        self._solver.update(q=np.asarray(q, dtype=float), b=np.asarray(h, dtype=float))
        sol = self._solver.solve()
        status = _status(sol)
        x = np.asarray(sol.x, dtype=float)
        found, status = finite(x, status in SOLVED, status)
        return Solution(x=x, z=np.asarray(sol.z)[self.p:], found=found, status=status,
                        iterations=int(sol.iterations), solve_time_s=time.perf_counter() - start,
                        objective=float(sol.obj_val) if found else float("nan"))
