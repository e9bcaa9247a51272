"""Quadratic programs: one problem type, one solution type, two backends (qpsolvers' manner).

The problem (:class:`Problem`, qpsolvers' names)::

    minimize    ½ xᵀ P x + qᵀ x
    subject to  G x ≤ h        (m rows; multipliers z ≥ 0)
                A x = b        (p rows)

with P (n, n) symmetric positive semidefinite (only its upper triangle is read), q (n,),
G (m, n), h (m,), A (p, n), b (p,); G/h and A/b are optional, each pair together. The layer has
no units of its own: x is in the variables' units (the check's and the plan's offsets in metres,
the controller's position increments in metres), each row in its own, the cost in the caller's;
times are in seconds. The constants' units are given where they are defined.

Two ways in, one result (:class:`Solution`: x, z, found, status, iterations, solve_time_s, objective):

- :func:`solve_problem` — one problem, solved once; a solver that reaches no solution raises
  :class:`~gravcomp.pipeline.errors.SolverError` (the one error type of a QP failure, a
  :class:`~gravcomp.pipeline.errors.GravcompError`) carrying its name, status and iterations.
  The feasibility check and the plan use it.
- :class:`ParametricQP` — constant P, G, A set up once; each :meth:`ParametricQP.solve` passes
  only q, h and b. A failed solve never raises: ``found`` is False with the solver's status, and x
  is never passed on as found unless finite (``NonFiniteSolution``). The controller uses it.

Backends (an unknown name is a ``ValueError``):

- ``clarabel`` (:mod:`gravcomp.pipeline.qp.clarabel_solver`) — Clarabel, interior point. One-shot:
  sparse, default settings, equilibration optional, ``AlmostSolved`` accepted on request.
  Parametric: dense data set up once with presolve off, tolerances :data:`CLARABEL_TOL`.
- ``daqp`` (:mod:`gravcomp.pipeline.qp.daqp_solver`) — DAQP, dual active set, dense; the
  parametric workspace warm-starts from the previous active set (the controller's real-time
  solver), primal tolerance :data:`DAQP_PRIMAL_TOL`.

Neither solver library is imported until a problem is set up.
"""

from __future__ import annotations

from gravcomp.pipeline.errors import SolverError
from gravcomp.pipeline.qp.clarabel_solver import CLARABEL_TOL
from gravcomp.pipeline.qp.daqp_solver import DAQP_PRIMAL_TOL
from gravcomp.pipeline.qp.problem import Problem
from gravcomp.pipeline.qp.solution import NON_FINITE, Solution
from gravcomp.pipeline.qp.solve import SOLVERS, ParametricQP, solve_problem

__all__ = ["CLARABEL_TOL", "DAQP_PRIMAL_TOL", "NON_FINITE", "SOLVERS", "ParametricQP", "Problem", "Solution",
           "SolverError", "solve_problem"]
