"""The controller's QP: ``min ½ zᵀ H z + gᵀ z  s.t.  A z ≤ b`` with H and A fixed for a campaign.

Built once; each step passes only ``g`` and ``b``. Two solvers, chosen by the campaign's
``controller.solver``:

- ``daqp`` — DAQP, a dual active-set solver (C, well kept, made for embedded MPC); its workspace
  is set up once and warm-starts from the previous step's active set. Chosen for the real-time
  path: on these 30- to 90-variable dense QPs it is an order of magnitude faster than an
  interior-point method.
- ``clarabel`` — Clarabel, the reference interior-point solver: problem data set up once with
  presolve off, ``q`` and ``b`` updated per step.

A failed solve is never passed on: :meth:`DenseQP.solve` returns a :class:`QPResult` with
``solved=False`` and the solver's status, and the controller falls back.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

DAQP_STATUS = {1: "Solved", 2: "SolvedSoft", -1: "PrimalInfeasible", -2: "Cycling", -3: "Unbounded",
               -4: "MaxIterations", -5: "NonConvex", -6: "OverdeterminedInitialActiveSet"}
CLARABEL_TOL = 1e-10
"""Clarabel's gap, feasibility and KKT-ratio tolerances for the controller's QP [-]."""

DAQP_PRIMAL_TOL = 1e-10
"""DAQP's primal feasibility tolerance for the controller's QP [m]."""

INFINITY = 1e30
"""Bound used for rows without a lower bound (DAQP) [-]."""


@dataclass(frozen=True)
class QPResult:
    """One solve. ``x``: (n,) solution (meaningful only if ``solved``); ``status``: the solver's
    status; ``iterations``; ``solve_time_s``: wall time of the call [s]."""

    x: np.ndarray
    solved: bool
    status: str
    iterations: int
    solve_time_s: float


class DenseQP:
    """A QP with constant ``H`` (n, n), ``A`` (m, n) and optional equalities ``A_eq z = b_eq``
    (p, n); ``g``, ``b`` and ``b_eq`` change per solve."""

    def __init__(self, H: np.ndarray, A: np.ndarray, solver: str = "daqp", A_eq: np.ndarray | None = None) -> None:
        self.H = np.ascontiguousarray(H, dtype=float)
        self.A = np.ascontiguousarray(A, dtype=float)
        self.solver = solver
        n, m = self.H.shape[0], self.A.shape[0]
        self.p = 0 if A_eq is None else A_eq.shape[0]
        if solver == "daqp":
            import daqp

            self._daqp = daqp.Model()
            A_all = self.A if A_eq is None else np.vstack([A_eq, self.A])
            self._lower = np.full(self.p + m, -INFINITY)
            self._sense = np.concatenate([np.full(self.p, 5), np.zeros(m)]).astype(np.int32)
            self._daqp.setup(self.H, np.zeros(n), np.ascontiguousarray(A_all), np.zeros(self.p + m), self._lower,
                             self._sense)
            self._daqp.settings = {**self._daqp.settings, "primal_tol": DAQP_PRIMAL_TOL}
        elif solver == "clarabel":
            import clarabel

            settings = clarabel.DefaultSettings()
            settings.verbose = False
            settings.presolve_enable = False
            settings.input_sparse_dropzeros = False
            # the variables are position increments of µm to mm: ask for solutions to ~1e-9 m
            settings.tol_gap_abs = settings.tol_gap_rel = CLARABEL_TOL
            settings.tol_feas = settings.tol_ktratio = CLARABEL_TOL
            P = sp.triu(sp.csc_matrix(self.H), format="csc")
            Asp = sp.csc_matrix(self.A if A_eq is None else np.vstack([A_eq, self.A]))
            cones = ([clarabel.ZeroConeT(self.p)] if self.p else []) + [clarabel.NonnegativeConeT(m)]
            self._clarabel = clarabel.DefaultSolver(P, np.zeros(n), Asp, np.ones(self.p + m), cones, settings)
        else:
            raise ValueError(f"unknown QP solver {solver!r}")

    def solve(self, g: np.ndarray, b: np.ndarray, b_eq: np.ndarray | None = None) -> QPResult:
        start = time.perf_counter()
        if self.p:
            b = np.concatenate([b_eq, b])
        if self.solver == "daqp":
            lower = self._lower
            if self.p:
                lower = lower.copy()
                lower[: self.p] = b_eq
            self._daqp.update(f=g, bupper=b, blower=lower)
            x, _, flag, info = self._daqp.solve()
            status = DAQP_STATUS.get(int(flag), f"Exit{int(flag)}")
            solved = int(flag) == 1
            iterations = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
            x = np.asarray(x, dtype=float)
        else:
            self._clarabel.update(q=np.asarray(g, dtype=float), b=np.asarray(b, dtype=float))
            sol = self._clarabel.solve()
            status = str(sol.status).split(".")[-1]
            solved = status == "Solved"
            iterations = int(sol.iterations)
            x = np.asarray(sol.x, dtype=float)
        if solved and not np.all(np.isfinite(x)):
            solved, status = False, "NonFiniteSolution"
        return QPResult(x=x, solved=solved, status=status, iterations=iterations,
                        solve_time_s=time.perf_counter() - start)
