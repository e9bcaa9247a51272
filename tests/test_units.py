"""N suspension units (:class:`gravcomp.pipeline.axes.UnitLayout`): for three units the layout is
today's rig exactly; for more, its margins against the definitions and its best worst margin
against an independent LP."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from gravcomp.mpc.model import continuous_matrices, controllability_ranks, margin_state_matrix
from gravcomp.pipeline.axes import THREE_UNITS, UnitLayout
from gravcomp.pipeline.collision import gaps, margin_matrix, margins

LP_TOL_M = 1e-7
"""HiGHS's LP and the closed form agree on the best worst margin within this [m]."""

EXACT_M = 1e-12
"""Two formulas of the same margins, in floating point [m]."""


def brute_force_best(layout: UnitLayout, xc: np.ndarray, f: np.ndarray, travel_m: float) -> float:
    """``max t  s.t.  every margin ≥ t, |xb| ≤ B`` as an LP over [xb, t] (HiGHS), the margins
    written from their definitions with xa = xc − xb."""
    n = layout.n_units
    rows, rhs = [], []
    d = np.diff(xc) - f

    def row(coef: dict[int, float], const: float) -> None:   # t ≤ const + Σ coef xb
        r = np.zeros(n + 1)
        for i, c in coef.items():
            r[i] -= c
        r[n] = 1.0
        rows.append(r)
        rhs.append(const)

    for j in range(n - 1):                 # beam j+1 against beam j
        row({j: 1.0, j + 1: -1.0}, d[j])
    for i in range(1, n - 1):              # inner unit i against beams i−1 and i+1
        row({i - 1: 1.0}, d[i - 1])
        row({i + 1: -1.0}, d[i])
    res = linprog(c=np.r_[np.zeros(n), -1.0], A_ub=np.array(rows), b_ub=np.array(rhs),
                  bounds=[(-travel_m, travel_m)] * n + [(None, None)], method="highs")
    assert res.status == 0
    return float(res.x[n])


def test_three_units_are_todays_rig() -> None:
    lay = THREE_UNITS
    assert lay.axis_names == ("xa1", "xb1", "za1", "xa3", "xb3", "za3", "xa5", "xb5", "za5")
    assert lay.margin_names == ("a1", "a2", "b1", "b2") and lay.balance_names == ("s10", "s11")
    assert lay.n_states == 11 and lay.n_axes == 9 and lay.pair_names == ("31", "53")
    M, P = lay.margin_maps()
    np.testing.assert_array_equal(M, margin_matrix())
    np.testing.assert_array_equal(P, [[1, 0], [0, 1], [1, 0], [0, 1]])
    # the balance states of the paper (model notes): s10 = 2 xa3 − xa1 − xa5 − (f31 − f53), s11 = s10 + 2 xb3
    L, Q = lay.balance_maps()
    np.testing.assert_array_equal(L, [[-1, 0, 0, 2, 0, 0, -1, 0, 0], [-1, 0, 0, 2, 2, 0, -1, 0, 0]])
    np.testing.assert_array_equal(Q, [[1, -1], [1, -1]])


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=9, max_size=9), st.floats(0, 1), st.floats(0, 1))
def test_three_unit_margins_and_best_margin_equal_todays(u: list[float], f31: float, f53: float) -> None:
    u = np.array(u)
    lay = THREE_UNITS
    np.testing.assert_allclose(lay.margins(u[lay.xa], u[lay.xb], np.array([f31, f53])),
                               margins(u[lay.xa], u[lay.xb], f31, f53), atol=EXACT_M)
    xc = u[lay.xa] + u[lay.xb]
    d31, d53 = gaps(xc, f31, f53)
    np.testing.assert_allclose(lay.gaps(xc, np.array([f31, f53])), [d31, d53], atol=EXACT_M)
    # the paper's closed form m* = B + min(d31, d53)
    assert lay.best_margin(xc, np.array([f31, f53]), 0.7) == pytest.approx(0.7 + min(d31, d53), abs=EXACT_M)


@pytest.mark.parametrize("n", [3, 4, 5, 8])
def test_margins_follow_their_definitions(n: int) -> None:
    lay = UnitLayout(tuple(range(1, 2 * n, 2)))
    rng = np.random.default_rng(n)
    xa, xb, f = rng.normal(size=(50, n)), rng.normal(size=(50, n)), rng.uniform(0, 1, size=(50, n - 1))
    m = lay.margins(xa, xb, f)
    assert m.shape == (50, 3 * n - 5) and len(lay.margin_names) == 3 * n - 5
    X = xa + xb
    for j in range(n - 1):                                   # beam against beam
        np.testing.assert_allclose(m[:, j], xa[:, j + 1] - xa[:, j] - f[:, j], atol=EXACT_M)
    for k, i in enumerate(range(1, n - 1)):                  # inner unit i against its neighbours' beams
        np.testing.assert_allclose(m[:, n - 1 + 2 * k], X[:, i] - xa[:, i - 1] - f[:, i - 1], atol=EXACT_M)
        np.testing.assert_allclose(m[:, n + 2 * k], xa[:, i + 1] - X[:, i] - f[:, i], atol=EXACT_M)
    L, Q = lay.balance_maps()
    u = np.zeros((50, 3 * n))
    u[:, lay.xa], u[:, lay.xb] = xa, xb
    bal = u @ L.T - f @ Q.T
    assert bal.shape == (50, 2 * n - 4) and lay.n_states == 5 * n - 4
    np.testing.assert_allclose(bal[:, 0], m[:, 0] - m[:, 1], atol=EXACT_M)      # a1 − a2
    np.testing.assert_allclose(bal[:, n - 2], m[:, n - 1] - m[:, n], atol=EXACT_M)   # first inner unit centred
    for k in range(50):                  # one sample (the control step's path) gives the same bits
        assert np.array_equal(lay.margins(xa[k], xb[k], f[k]), m[k])


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 6), st.integers(0, 2**32 - 1), st.floats(0.0, 1.0))
def test_best_margin_equals_the_lp(n: int, seed: int, travel: float) -> None:
    lay = UnitLayout(tuple(range(1, n + 1)))
    rng = np.random.default_rng(seed)
    xc = np.sort(rng.uniform(-2, 2, n)) if seed % 2 else rng.uniform(-2, 2, n)   # ordered or crossing
    f = rng.uniform(0, 1, n - 1)
    assert lay.best_margin(xc, f, travel) == pytest.approx(brute_force_best(lay, xc, f, travel), abs=LP_TOL_M)


def test_best_margin_by_hand_for_four_units() -> None:
    # four units 1 m apart, sliders level (f = G = 1 m): every gap D is 0, so a1 = xb1 − xb2 and
    # unit 3's margin to beam 2 is xb2. Both ≥ t give xb1 ≥ 2t, and xb1 ≤ B = 0.7: t ≤ 0.35,
    # reached by xb = (0.7, 0.35, −0.35, −0.7) (a1 = a3 = 0.35, a2 = 0.7, inner units 0.35).
    lay = UnitLayout((1, 2, 3, 4))
    xc = np.array([0.0, 1.0, 2.0, 3.0])
    f = np.ones(3)
    assert lay.best_margin(xc, f, 0.7) == pytest.approx(0.35, abs=EXACT_M)
    m = lay.margins(xc - np.array([0.7, 0.35, -0.35, -0.7]), np.array([0.7, 0.35, -0.35, -0.7]), f)
    assert m.min() == pytest.approx(0.35, abs=EXACT_M)
    # vectorised over samples
    many = lay.best_margin(np.tile(xc, (5, 1)), np.tile(f, (5, 1)), 0.7)
    np.testing.assert_allclose(many, 0.35, atol=EXACT_M)


# the model notes' matrices for three units, written out by hand (signs as in the notes)
S_ROWS = np.array([[1, 0, -2, 0, 1, 0, -1, 2, -1], [1, 0, -2, 0, 1, 0, -1, 0, -1]], dtype=float)
B3_ROWS = np.array([[-1, 0, 0, 2, 0, 0, -1, 0, 0], [-1, 0, 0, 2, 2, 0, -1, 0, 0]], dtype=float)
B1 = np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
B2 = np.array([[0.0, 1.0, 0.0]])


def test_the_generic_model_is_the_papers_for_three_units() -> None:
    tau = 0.01
    A, B = continuous_matrices(tau)
    A0 = np.zeros((11, 11))
    A0[:9, :9] = -np.eye(9) / tau
    A0[9:, :9] = S_ROWS / tau
    B0 = np.vstack([np.kron(np.eye(3), B1), np.kron(np.eye(3), B2), B3_ROWS]) / tau
    np.testing.assert_allclose(A, A0, rtol=0, atol=1e-12 / tau)
    np.testing.assert_allclose(B, B0, rtol=0, atol=1e-12 / tau)
    C0 = np.zeros((4, 11))
    C0[0, [2, 7, 0, 6]] = [1, -1, -1, 1]   # a1 = (X3 − xb3) − (X1 − xb1) − f31
    C0[1, [4, 8, 2, 7]] = [1, -1, -1, 1]   # a2 = (X5 − xb5) − (X3 − xb3) − f53
    C0[2, [2, 0, 6]] = [1, -1, 1]          # b1 = X3 − X1 + xb1 − f31
    C0[3, [4, 8, 2]] = [1, -1, -1]         # b2 = X5 − xb5 − X3 − f53
    np.testing.assert_array_equal(margin_state_matrix(), C0)


def _states(layout: UnitLayout, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    """The 5N − 4 states from delayed axis positions p (3N,) by their definitions."""
    xa, xb, za = p[layout.xa], p[layout.xb], p[layout.za]
    m = layout.margins(xa, xb, f)
    n = layout.n_units
    beams = [m[j] - m[j + 1] for j in range(n - 2)]
    centred = [m[n - 1 + 2 * k] - m[n + 2 * k] for k in range(n - 2)]
    units = np.column_stack([xa + xb, za]).ravel()
    return np.concatenate([units, xb, beams, centred])


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_the_model_follows_the_state_definitions_through_pade(n: int) -> None:
    # d/dt p(t − τ) = (u − p(t − τ)) / τ for every axis, f held: ẋ = A x + B u
    lay = UnitLayout(tuple(range(1, n + 1)))
    tau, h = 0.01, 1e-6
    rng = np.random.default_rng(n)
    A, B = continuous_matrices(tau, lay)
    assert A.shape == (5 * n - 4, 5 * n - 4) and B.shape == (5 * n - 4, 3 * n)
    for _ in range(10):
        p, u, f = rng.uniform(-2, 2, 3 * n), rng.uniform(-2, 2, 3 * n), rng.uniform(0, 1, n - 1)
        rate = (u - p) / tau
        numeric = (_states(lay, p + h * rate, f) - _states(lay, p - h * rate, f)) / (2 * h)
        np.testing.assert_allclose(A @ _states(lay, p, f) + B @ u, numeric, atol=1e-5)
        x = _states(lay, p, f)
        np.testing.assert_allclose(margin_state_matrix(lay) @ x - lay.margin_maps()[1] @ f,
                                   lay.margins(p[lay.xa], p[lay.xb], f), atol=EXACT_M)
    # the balance states are outputs of the unit states: the rank is that of the 3N unit states
    assert controllability_ranks(tau, lay) == {"extended": 3 * n, "extended_states": 5 * n - 4,
                                              "original": 2 * n, "original_states": 2 * n}


def test_unit_ids_are_checked() -> None:
    for bad in ((1,), (3, 1, 5), (1, 1, 3), (0, 1), (1, 2.5)):
        with pytest.raises(ValueError, match="unit ids"):
            UnitLayout(bad)  # type: ignore[arg-type]


def _four_unit_pass(n: int = 1201) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Four units 1.2 m apart on level sliders (f = G = 1 m); unit 2 drifts 0.6 m toward unit 1
    and back over 12 s: zero offsets collide (gap 0.6 − 1 m), offsets can avoid it."""
    t = np.arange(n) * 0.01
    s = np.sin(np.pi * t / t[-1]) ** 2
    xc = np.column_stack([np.zeros(n), 1.2 - 0.6 * s, np.full(n, 2.4), np.full(n, 3.6)])
    return t, xc, np.zeros((n, 4))


def test_the_plan_over_four_units_holds_its_floor_and_approaches_the_bound(campaign) -> None:
    from gravcomp.pipeline.collision import pair_boundaries
    from gravcomp.pipeline.plan import plan_offsets

    lay = UnitLayout((1, 2, 3, 4))
    t, xc, zc = _four_unit_pass()
    f = pair_boundaries(zc, np.zeros_like(zc), campaign.rig)
    np.testing.assert_allclose(f, campaign.rig.collision_distance_m)
    assert lay.margins(xc, np.zeros_like(xc), f).min() < -0.3           # zero offsets collide
    plan = plan_offsets(t, xc, f, campaign.rig, campaign.plan, campaign.controller.clearance_m, units=lay)
    assert plan.xb.shape == (len(t), 4) and plan.margins.shape == (len(t), 7) and plan.balance.shape == (len(t), 4)
    np.testing.assert_allclose(plan.margins, lay.margins(plan.xa, plan.xb, f), atol=EXACT_M)
    # the hard floor holds at every sample, within the reserved travel and the winches' speed
    assert np.all(plan.margins.min(axis=1) >= plan.floor_m - 1e-7)
    travel = campaign.rig.slider_travel_m - campaign.plan.travel_reserve_m
    assert np.abs(plan.xb).max() <= travel + 1e-7
    assert np.abs(np.diff(plan.xb, axis=0) / 0.01).max() <= campaign.rig.winch.speed_max_m_s + 1e-6
    # against the bound: the best worst margin per sample within the same travel
    best = lay.best_margin(xc, f, travel)
    np.testing.assert_allclose(plan.best_m, best)
    assert plan.min_margin_m >= min(best.min() - campaign.plan.backoff_m, campaign.plan.margin_target_m) - 1e-6
    assert not plan.shortfall_windows


@settings(max_examples=100, deadline=None)
@given(d=st.lists(st.floats(-2.0, 3.0), min_size=4, max_size=4))
def test_five_units_bound_the_margin_by_the_middle_gaps_whatever_the_travel(d: list[float]) -> None:
    """For five units the middle one has inner neighbours on both sides: its right neighbour's
    left margin and its left neighbour's right margin give ``t ≤ (D_1 + D_2) / 2`` without any
    travel edge (a cycle of the constraint graph), so with an unbounded travel that is the best."""
    lay = UnitLayout((1, 2, 3, 4, 5))
    D = np.array(d)
    xc = np.concatenate([[0.0], np.cumsum(D)])
    f = np.zeros(4)
    for travel in (0.5, 2.0):
        assert lay.best_margin(xc, f, travel) <= (D[1] + D[2]) / 2 + EXACT_M
    assert lay.best_margin(xc, f, 1e4) == pytest.approx((D[1] + D[2]) / 2, abs=1e-9)
    assert brute_force_best(lay, xc, f, 1e4) == pytest.approx((D[1] + D[2]) / 2, abs=LP_TOL_M)
