"""One-sided rows ``G x ≤ h`` as the fewest two-sided rows ``l ≤ V x ≤ u`` (an active-set solver's form).

An MPC's constraints come in pairs, a limit above and below (``Δu ≤ Δu_max`` and ``−Δu ≤ Δu_max``),
and often twice over (the controller's beam and winch rows limit the same offset): of the
controller's 520 one-sided rows, 230 distinct rows remain. A dual active-set solver's work per
iteration and per update grows with the rows, so DAQP is handed the distinct rows once, each
with both bounds:

- rows with one entry ``a`` in column j are the row ``e_j`` with scale ``σ = a``;
- every other row is ``σ v`` with ``σ = ±1`` and ``v`` the row signed so that its first entry that
  is not zero is positive (rows equal to the bit up to their sign; no scaling that could round);
- a row ``σ v x ≤ h`` bounds ``v x`` above by ``h / σ`` (σ > 0) or below by ``h / σ`` (σ < 0), so
  each distinct row's ``u`` is the least of its upper members' and ``l`` the greatest of its lower
  members' (±:data:`INFINITY` without one).

``l > u`` beyond the solver's tolerance is an infeasible QP the solver must not be handed: DAQP
0.11, warm-started, returned "solved" points on such rows (and after them, on feasible QPs, points
that broke rows: 91 of the 1124 feasible QPs of a 60 s sweep run, by 7–18 mm in the five looked
at), so :meth:`TwoSidedRows.bounds` reports them and the caller does
not solve. The multipliers map back to the one-sided rows: a two-sided row's multiplier ``μ``
(positive where its upper bound is active, negative at its lower one, DAQP's sign) goes to the
member that set that bound, ``|μ| / |σ|`` (``μ (v x − h/σ) = (μ/σ)(σ v x − h)``), every other
member 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

INFINITY = 1e30
"""The bound of a side no row limits (DAQP's infinity) [the rows' units]."""


@dataclass(frozen=True)
class TwoSidedRows:
    """``G`` (m, n)'s rows grouped as above.

    Attributes:
        rows: (g, n) the distinct rows ``v``, C-contiguous.
        upper, lower: (w, g) indices into ``h`` extended by one entry (index m, the side no row
            limits) of each distinct row's upper and lower members (column i for row i), padded
            with m.
        upper_scale, lower_scale: (w, g) their ``|σ|`` (1 for the padding).
        zero: the rows of zeros (``0 ≤ h``: each bounds nothing, or no x meets it).
        m: the one-sided rows.
    """

    rows: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    upper_scale: np.ndarray
    lower_scale: np.ndarray
    zero: np.ndarray
    m: int

    @classmethod
    def of(cls, G: np.ndarray) -> TwoSidedRows:
        """Group the rows of ``G`` (m, n), dense (module docstring)."""
        m, n = G.shape
        members: dict[tuple[str, int | bytes], list[tuple[int, float]]] = {}
        zero = []
        for r in range(m):
            cols = np.flatnonzero(G[r])
            if cols.size == 0:
                zero.append(r)
                continue
            if cols.size == 1:
                key: tuple[str, int | bytes] = ("unit", int(cols[0]))
                sigma = float(G[r, cols[0]])
            else:
                sigma = 1.0 if G[r, cols[0]] > 0 else -1.0
                key = ("row", (sigma * G[r] + 0.0).tobytes())    # + 0.0: −0.0 and 0.0 alike
            members.setdefault(key, []).append((r, sigma))
        keys = list(members)
        rows = np.zeros((len(keys), n))
        for i, key in enumerate(keys):
            if key[0] == "unit":
                rows[i, int(key[1])] = 1.0
            else:
                r, sigma = members[key][0]
                rows[i] = sigma * G[r] + 0.0

        def side(upper: bool) -> tuple[np.ndarray, np.ndarray]:
            sides = [[(r, abs(s)) for r, s in members[key] if (s > 0) == upper] for key in keys]
            width = max([1, *(len(s) for s in sides)])
            index, scale = np.full((width, len(keys)), m, dtype=np.int64), np.ones((width, len(keys)))
            for i, s in enumerate(sides):
                for j, (r, a) in enumerate(s):
                    index[j, i], scale[j, i] = r, a
            return index, scale

        (upper, upper_scale), (lower, lower_scale) = side(True), side(False)
        zeros = np.array(zero, dtype=np.int64)
        return cls(np.ascontiguousarray(rows), upper, lower, upper_scale, lower_scale, zeros, m)

    def bounds(self, h: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """``(u, l, crossed)`` (g,) of the one-sided right-hand sides ``h`` (m,); ``crossed``: some
        row's ``l`` exceeds its ``u`` by more than ``tol``, or a row of zeros has ``h < −tol`` (no
        x meets them: the QP is infeasible). Where ``l`` exceeds ``u`` by ``tol`` or less, ``l``
        is set to ``u``. Compiled (numba: as numpy gathers these cost 20 µs a solve in the loop)."""
        return _bounds(np.asarray(h, dtype=float), self.upper, self.upper_scale, self.lower, self.lower_scale,
                       self.zero, tol)

    def multipliers(self, mu: np.ndarray, h: np.ndarray) -> np.ndarray:
        """(m,) the one-sided rows' multipliers from the two-sided rows' ``mu`` (g,) at ``h`` (m,)
        (module docstring; compiled)."""
        return _multipliers(np.asarray(mu, dtype=float), np.asarray(h, dtype=float), self.upper, self.upper_scale,
                            self.lower, self.lower_scale)


@njit(cache=True)
def _bound(h: np.ndarray, index: np.ndarray, scale: np.ndarray, i: int) -> tuple[float, int]:
    """The least ``h[r] / |σ_r|`` over the members in column i of ``index`` (w, g) (``INFINITY``
    for the padding, index m) and the position of the member that gives it (−1: none)."""
    best, at = INFINITY, -1
    for j in range(index.shape[0]):
        r = index[j, i]
        if r < h.shape[0]:
            v = h[r] / scale[j, i]
            if v < best:
                best, at = v, j
    return best, at


@njit(cache=True)
def _bounds(h: np.ndarray, upper: np.ndarray, upper_scale: np.ndarray, lower: np.ndarray, lower_scale: np.ndarray,
            zero: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray, bool]:
    """:meth:`TwoSidedRows.bounds`."""
    g = upper.shape[1]
    u, low = np.empty(g), np.empty(g)
    crossed = False
    for r in zero:
        if h[r] < -tol:
            crossed = True
    for i in range(g):
        u[i] = _bound(h, upper, upper_scale, i)[0]
        low[i] = -_bound(h, lower, lower_scale, i)[0]
        if low[i] > u[i]:
            if low[i] - u[i] > tol:
                crossed = True
            low[i] = u[i]
    return u, low, crossed


@njit(cache=True)
def _multipliers(mu: np.ndarray, h: np.ndarray, upper: np.ndarray, upper_scale: np.ndarray, lower: np.ndarray,
                 lower_scale: np.ndarray) -> np.ndarray:
    """:meth:`TwoSidedRows.multipliers`."""
    z = np.zeros(h.shape[0])
    for i in range(mu.shape[0]):
        if mu[i] > 0.0:
            at = _bound(h, upper, upper_scale, i)[1]
            if at >= 0:
                z[upper[at, i]] = mu[i] / upper_scale[at, i]
        elif mu[i] < 0.0:
            at = _bound(h, lower, lower_scale, i)[1]
            if at >= 0:
                z[lower[at, i]] = -mu[i] / lower_scale[at, i]
    return z
