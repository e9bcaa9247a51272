"""Sparse quadratic programs solved with Clarabel.

``minimize ½ xᵀ P x + qᵀ x  subject to  A x ≤ b`` (and optional equalities), with scipy sparse
matrices. A status other than Solved becomes a :class:`~gravcomp.pipeline.errors.SolverError` that carries
it; the caller decides what a failure means.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from gravcomp.pipeline.errors import SolverError

SOLVED = ("Solved",)


@dataclass(frozen=True)
class QPSolution:
    """A solved QP.

    Attributes:
        x: (n,) primal solution. z: (m,) multipliers of the inequality rows (≥ 0).
        status: Clarabel's status. iterations: interior-point iterations. solve_time_s: [s].
        objective: ``½ xᵀ P x + qᵀ x``.
    """

    x: np.ndarray
    z: np.ndarray
    status: str
    iterations: int
    solve_time_s: float
    objective: float


def solve_qp(P: sp.spmatrix, q: np.ndarray, A: sp.spmatrix, b: np.ndarray,
             A_eq: sp.spmatrix | None = None, b_eq: np.ndarray | None = None,
             *, verbose: bool = False, accept_almost: bool = False, equilibrate: bool = True) -> QPSolution:
    """Solve ``min ½xᵀPx + qᵀx  s.t.  A x ≤ b, A_eq x = b_eq`` with Clarabel.

    Args:
        P: (n, n) symmetric positive semidefinite (only its upper triangle is passed on).
        q: (n,). A: (m, n). b: (m,); entries ≥ 1e20 are dropped by Clarabel's presolve.
        accept_almost: also accept ``AlmostSolved`` (reduced accuracy).
        equilibrate: Clarabel's row/column scaling (False halves the iterations of the plan's QP,
            whose rows are already in metres).

    Raises:
        SolverError: any other status (infeasible, iteration limit, numerical error, …).
    """
    import clarabel

    P = sp.triu(sp.csc_matrix(P), format="csc")
    blocks, rhs, cones = [], [], []
    if A_eq is not None and A_eq.shape[0]:
        blocks.append(sp.csc_matrix(A_eq))
        rhs.append(np.asarray(b_eq, dtype=float))
        cones.append(clarabel.ZeroConeT(A_eq.shape[0]))
    blocks.append(sp.csc_matrix(A))
    rhs.append(np.asarray(b, dtype=float))
    cones.append(clarabel.NonnegativeConeT(A.shape[0]))
    settings = clarabel.DefaultSettings()
    settings.verbose = verbose
    settings.equilibrate_enable = equilibrate
    solver = clarabel.DefaultSolver(P, np.asarray(q, dtype=float), sp.vstack(blocks, format="csc"),
                                    np.concatenate(rhs), cones, settings)
    sol = solver.solve()
    status = str(sol.status).split(".")[-1]
    ok = SOLVED + (("AlmostSolved",) if accept_almost else ())
    if status not in ok:
        raise SolverError("clarabel", status, int(sol.iterations))
    x = np.asarray(sol.x)
    z = np.asarray(sol.z)[-A.shape[0]:]
    return QPSolution(x=x, z=z, status=status, iterations=int(sol.iterations),
                      solve_time_s=float(sol.solve_time), objective=float(sol.obj_val))
