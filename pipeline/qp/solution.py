"""The result of one QP solve, whatever the backend."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NON_FINITE = "NonFiniteSolution"
"""Status of a solve the solver reported solved whose x is not finite (it is not passed on)."""


@dataclass(frozen=True)
class Solution:
    """One solve of ``min ½ xᵀ P x + qᵀ x  s.t.  G x ≤ h,  A x = b``.

    Attributes:
        x: (n,) primal solution, in the variables' units (meaningful only if ``found``).
        z: (m,) multipliers of the inequality rows ``G x ≤ h`` (≥ 0 at a solution, in cost units
            per row unit), or None when not computed.
        found: the solver reached a solution (by the accepted statuses) and x is finite.
        status: the solver's status as a string (``"Solved"``, ``"PrimalInfeasible"``,
            ``"MaxIterations"``, :data:`NON_FINITE`, …).
        iterations: the solver's iterations (interior-point or active-set).
        solve_time_s: solve time [s]: Clarabel's own for a one-shot solve, the call's wall time
            for a parametric one.
        objective: ``½ xᵀ P x + qᵀ x`` as the solver reports it, in cost units, or nan when not
            computed (no solution).
    """

    x: np.ndarray
    z: np.ndarray | None
    found: bool
    status: str
    iterations: int
    solve_time_s: float
    objective: float = float("nan")


def finite(x: np.ndarray, found: bool, status: str) -> tuple[bool, str]:
    """``(found, status)``, with a found solution whose x is not finite turned into a failure
    (:data:`NON_FINITE`): a solver's output is never passed on as found unless it is finite."""
    if found and not np.all(np.isfinite(x)):
        return False, NON_FINITE
    return found, status
