"""The quadratic program as data, with qpsolvers' names.

``minimize ½ xᵀ P x + qᵀ x  subject to  G x ≤ h,  A x = b``; validated once, on construction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp


def _matrix(value: Any) -> Any:
    """A scipy sparse matrix as given; anything else as a float ndarray (no copy if it is one)."""
    return value if sp.issparse(value) else np.asarray(value, dtype=float)


def dense(M: Any) -> np.ndarray:
    """A C-contiguous float ndarray of a dense or scipy sparse matrix (no copy if it is one)."""
    return np.ascontiguousarray(M.toarray() if sp.issparse(M) else M, dtype=float)


@dataclass(frozen=True)
class Problem:
    """``min ½ xᵀ P x + qᵀ x  s.t.  G x ≤ h,  A x = b`` (units are the caller's: x in the units of
    the variables, each row of ``G x ≤ h`` and ``A x = b`` in its own).

    Attributes:
        P: (n, n) symmetric positive semidefinite cost matrix, dense or scipy sparse (the
            solvers read its upper triangle only).
        q: (n,) linear cost.
        G: (m, n) inequality rows, dense or sparse, or None (no inequalities). h: (m,), or None.
        A: (p, n) equality rows, dense or sparse, or None (no equalities). b: (p,), or None.

    Vectors are stored as float ndarrays, dense matrices as float ndarrays, sparse ones as given.

    Raises:
        ValueError: the shapes do not agree, or only one of ``G, h`` (``A, b``) is given; the
            message names the field and the shapes.
    """

    P: Any
    q: np.ndarray
    G: Any = None
    h: np.ndarray | None = None
    A: Any = None
    b: np.ndarray | None = None

    def __post_init__(self) -> None:
        P = _matrix(self.P)
        if P.ndim != 2 or P.shape[0] != P.shape[1]:
            raise ValueError(f"P: expected a square (n, n) matrix, got shape {P.shape}")
        n = P.shape[0]
        q = np.asarray(self.q, dtype=float)
        if q.shape != (n,):
            raise ValueError(f"q: expected shape ({n},) to match P {P.shape}, got {q.shape}")
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "q", q)
        for M_name, v_name, rows in (("G", "h", "m"), ("A", "b", "p")):
            M, v = getattr(self, M_name), getattr(self, v_name)
            if (M is None) != (v is None):
                given, missing = (M_name, v_name) if v is None else (v_name, M_name)
                raise ValueError(f"{missing}: missing while {given} is given (shape {np.shape(M if v is None else v)})")
            if M is None:
                continue
            M = _matrix(M)
            if M.ndim != 2 or M.shape[1] != n:
                raise ValueError(f"{M_name}: expected shape ({rows}, {n}) to match P {P.shape}, got {M.shape}")
            v = np.asarray(v, dtype=float)
            if v.shape != (M.shape[0],):
                raise ValueError(f"{v_name}: expected shape ({M.shape[0]},) to match {M_name} {M.shape}, got {v.shape}")
            object.__setattr__(self, M_name, M)
            object.__setattr__(self, v_name, v)

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.P.shape[0])

    @property
    def m(self) -> int:
        """Number of inequality rows (0 without G)."""
        return 0 if self.G is None else int(self.G.shape[0])

    @property
    def p(self) -> int:
        """Number of equality rows (0 without A)."""
        return 0 if self.A is None else int(self.A.shape[0])
