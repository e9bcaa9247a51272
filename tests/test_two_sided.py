"""One-sided rows as two-sided ones (:mod:`gravcomp.pipeline.qp.two_sided`) and DAQP on them: the same
feasible set point by point, the multipliers that satisfy the one-sided KKT conditions, crossed
bounds reported infeasible without corrupting the warm start, and the controller's QPs solved as
before."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gravcomp.pipeline.qp import ParametricQP
from gravcomp.pipeline.qp.daqp_solver import DAQP_PRIMAL_TOL
from gravcomp.pipeline.qp.two_sided import TwoSidedRows

KKT_TOL = 1e-8
"""DAQP's stationarity and complementarity on these well-scaled random QPs (it is exact to
rounding; the multipliers carry the row scales' rounding)."""


def _rows(rng: np.random.Generator, n: int) -> np.ndarray:
    """A G (m, n) as an MPC's: a few distinct rows, each repeated, some negated, unit rows scaled by
    powers of two (h / σ exact), and a row of zeros."""
    base = rng.normal(size=(4, n))
    base[rng.random(base.shape) < 0.3] = 0.0
    base[:, :2] = np.abs(base[:, :2]) + 0.5          # two entries at least: none is a unit row
    rows = [s * base[i] for i in range(4) for s in (1.0, -1.0, 1.0)]
    for j in range(n):
        for scale in (1.0, -2.0, 0.5):
            e = np.zeros(n)
            e[j] = scale
            rows.append(e)
    rows.append(np.zeros(n))
    G = np.array(rows)
    return G[rng.permutation(len(G))]


def _problem(seed: int, n: int) -> tuple[np.random.Generator, np.ndarray, np.ndarray]:
    """The random stream of ``seed``, a G (m, n) of :func:`_rows` and a positive definite P (n, n)."""
    rng = np.random.default_rng(seed)
    G = _rows(rng, n)
    L = rng.normal(size=(n, n))
    return rng, G, L @ L.T + n * np.eye(n)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_the_two_sided_rows_keep_exactly_the_one_sided_feasible_set(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 4
    G = _rows(rng, n)
    rows = TwoSidedRows.of(G)
    assert len(rows.rows) == 4 + n      # four distinct rows and one per variable; the zeros aside
    h = G @ rng.normal(size=n) + rng.uniform(0.0, 1.0, len(G))   # feasible at that point
    h[rows.zero] = rng.uniform(0.0, 1.0, rows.zero.size)
    upper, lower, crossed = rows.bounds(h, 0.0)
    assert not crossed
    for _ in range(50):
        x = rng.normal(size=n) * 2.0
        one_sided = bool(np.all(G @ x <= h))
        v = rows.rows @ x
        assert one_sided == bool(np.all((lower <= v) & (v <= upper)))
    # a zero row asking 0 ≤ −1, or a variable bounded above by −1 and below by 1, is infeasible
    h_bad = h.copy()
    h_bad[rows.zero] = -1.0
    assert rows.bounds(h_bad, 0.0)[2]
    assert rows.bounds(_crossing(G, h, 0), 0.0)[2]


def _crossing(G: np.ndarray, h: np.ndarray, j: int) -> np.ndarray:
    """``h`` with the unit rows ``a e_j`` set to ``−|a|``: ``x_j ≤ −1`` (a > 0) and ``x_j ≥ 1`` (a < 0)."""
    out = h.copy()
    for r in np.flatnonzero((np.count_nonzero(G, axis=1) == 1) & (G[:, j] != 0.0)):
        out[r] = -abs(G[r, j])
    return out


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_daqp_on_the_two_sided_rows_meets_the_one_sided_kkt_conditions(seed: int) -> None:
    n = 4
    rng, G, P = _problem(seed, n)
    qp = ParametricQP(P, G, solver="daqp")
    for _ in range(5):   # warm-started solves on new vectors
        q = rng.normal(size=n) * 5.0
        h = G @ rng.normal(size=n) * 0.1 + rng.uniform(0.0, 0.3, len(G))
        h[np.all(G == 0.0, axis=1)] = 0.5
        sol = qp.solve(q, h)
        assert sol.found and sol.z is not None
        x, z = sol.x, sol.z
        assert np.all(G @ x <= h + DAQP_PRIMAL_TOL)
        assert np.all(z >= 0.0)
        np.testing.assert_allclose(P @ x + q + G.T @ z, 0.0, atol=KKT_TOL)    # stationarity
        assert np.max(np.abs(z * (G @ x - h))) <= KKT_TOL                    # complementarity
        cost = 0.5 * x @ P @ x + q @ x
        assert abs(sol.objective - cost) <= KKT_TOL * (1.0 + abs(cost))


def _crossing_row(G: np.ndarray, h: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``h`` with the rows ``±v`` set to −1: ``v x ≤ −1`` and ``v x ≥ 1``."""
    out = h.copy()
    same, opposite = G - v, G + v
    out[np.all(same == 0.0, axis=1) | np.all(opposite == 0.0, axis=1)] = -1.0
    return out


def test_crossed_bounds_are_infeasible_and_the_next_solve_is_the_cold_solve() -> None:
    # DAQP 0.11 handed crossed two-sided rows, warm-started, reports some of them solved (in 36 of
    # 2000 such QPs here), and in the controller's QPs then broke rows of feasible ones (by 7 to
    # 18 mm in the five looked at): crossed bounds never reach it
    for seed in range(40):
        n = 5
        rng, G, P = _problem(seed, n)
        warm = ParametricQP(P, G, solver="daqp")
        rows = TwoSidedRows.of(G)
        general = [v for v in rows.rows if np.count_nonzero(v) > 1]
        for trial in range(30):
            q = rng.normal(size=n) * 5.0
            h = G @ rng.normal(size=n) * 0.1 + rng.uniform(0.0, 0.3, len(G))
            h[rows.zero] = 0.5
            if trial % 3 == 1:
                crossed = (_crossing(G, h, int(rng.integers(n))) if trial % 2 else
                           _crossing_row(G, h, general[int(rng.integers(len(general)))]))
                sol = warm.solve(q, crossed)
                assert not sol.found and sol.status == "PrimalInfeasible" and sol.iterations == 0
                continue
            sol = warm.solve(q, h)
            cold = ParametricQP(P, G, solver="daqp").solve(q, h)
            assert sol.found and cold.found
            np.testing.assert_allclose(sol.x, cold.x, atol=1e-9)
            assert np.all(G @ sol.x <= h + DAQP_PRIMAL_TOL)
