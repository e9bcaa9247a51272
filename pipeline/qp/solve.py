"""The two ways in: :func:`solve_problem` (one problem, raises on failure) and
:class:`ParametricQP` (constant matrices, per-solve vectors, never raises on a failed solve)."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from gravcomp.pipeline.errors import SolverError
from gravcomp.pipeline.qp.clarabel_solver import ClarabelParametric, solve_clarabel
from gravcomp.pipeline.qp.daqp_solver import DaqpParametric, solve_daqp
from gravcomp.pipeline.qp.problem import Problem
from gravcomp.pipeline.qp.solution import Solution

SOLVERS: tuple[str, ...] = ("clarabel", "daqp")
"""The backends' names."""


def _rows(M: Any) -> int:
    """The first dimension of a dense or sparse matrix (0 for a scalar)."""
    return int(np.shape(M)[0]) if np.ndim(M) else 0


def _unknown(solver: str) -> ValueError:
    return ValueError(f"unknown QP solver {solver!r}")


def solve_problem(problem: Problem, solver: str = "clarabel", *, verbose: bool = False,
                  accept_almost: bool = False, equilibrate: bool = True, refine: bool = True) -> Solution:
    """Solve ``problem`` once.

    Args:
        problem: the QP (dense or sparse matrices).
        solver: ``"clarabel"`` (sparse interior point) or ``"daqp"`` (dense active set).
        verbose, accept_almost, equilibrate, refine: Clarabel's settings (see
            :func:`~gravcomp.pipeline.qp.clarabel_solver.solve_clarabel`). DAQP has no scaling
            step and no refinement (``equilibrate`` and ``refine`` have no effect there), no
            printout and no reduced-accuracy status.

    Returns:
        The solution, ``found`` True.

    Raises:
        SolverError: the solver reached no solution (its name, status and iterations).
        ValueError: an unknown solver, or ``verbose``/``accept_almost`` asked of DAQP.
    """
    if solver == "clarabel":
        sol = solve_clarabel(problem, verbose=verbose, accept_almost=accept_almost, equilibrate=equilibrate,
                             refine=refine)
    elif solver == "daqp":
        if verbose or accept_almost:
            raise ValueError("verbose and accept_almost are Clarabel settings; DAQP has neither")
        sol = solve_daqp(problem)
    else:
        raise _unknown(solver)
    if not sol.found:
        raise SolverError(solver, sol.status, sol.iterations)
    return sol


class _Parametric(Protocol):
    p: int

    def solve(self, q: np.ndarray, h: np.ndarray, b: np.ndarray | None = None) -> Solution: ...


class ParametricQP:
    """A QP ``min ½ xᵀ P x + qᵀ x  s.t.  G x ≤ h,  A x = b`` with constant ``P`` (n, n), ``G``
    (m, n) and optional ``A`` (p, n), set up once; ``q``, ``h`` and ``b`` change per solve.

    Args:
        P, G, A: the constant matrices (made dense). solver: ``"daqp"`` (warm-started active
            set, the real-time choice) or ``"clarabel"`` (interior point, the reference).

    Raises:
        ValueError: the matrices' shapes do not agree (the field and the shapes named), or an
            unknown solver.
    """

    def __init__(self, P: Any, G: Any, A: Any = None, *, solver: str = "daqp") -> None:
        # the shapes checked as a Problem's, on zero vectors
        check = Problem(P, np.zeros(_rows(P)), G, np.zeros(_rows(G)), A, None if A is None else np.zeros(_rows(A)))
        self.solver = solver
        self.n, self.m, self.p = check.n, check.m, check.p
        self._backend: _Parametric
        if solver == "daqp":
            self._backend = DaqpParametric(check.P, check.G, check.A)
        elif solver == "clarabel":
            self._backend = ClarabelParametric(check.P, check.G, check.A)
        else:
            raise _unknown(solver)

    def solve(self, q: np.ndarray, h: np.ndarray, b: np.ndarray | None = None) -> Solution:
        """Solve with ``q`` (n,), ``h`` (m,) and, with equality rows, ``b`` (p,) (ignored without).

        A failed solve is never raised and never passed on as found: ``found`` is False with the
        solver's status (``NonFiniteSolution`` when it reported a solution that is not finite).

        Raises:
            ValueError: ``b`` missing while the QP has equality rows (a misuse, not a failure).
        """
        if self.p and b is None:
            raise ValueError(f"b: missing while the QP has {self.p} equality rows")
        return self._backend.solve(q, h, b)
