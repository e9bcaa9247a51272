"""Model identities of the state-extended model, derived independently of its matrices."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import cont2discrete

from gravcomp.mpc.model import (
    C_MARGIN,
    build_prediction,
    continuous_matrices,
    controllability_ranks,
    discretize,
    reference_disturbance,
)
from gravcomp.pipeline.axes import N_AXES, N_STATES, XA, XB, ZA

TAU = 0.01
T = 0.01
MATRIX_TOL = 1e-12
"""Two computations of the same matrix agree to rounding [-]."""

CONDENSED_TOL = 1e-9
"""The condensed QP's cost and rows agree with the ones built from the prediction to this share of
their scale (sums of a few hundred products of the horizon's matrices) [-]."""


def states_from_positions(p: np.ndarray, f31: float = 0.0, f53: float = 0.0) -> np.ndarray:
    """The 11 states from delayed axis positions p = [xa1, xb1, za1, xa3, …] by their definitions."""
    xa, xb, za = p[XA], p[XB], p[ZA]
    s10 = (2 * xa[1] - xa[0] - xa[2]) - (f31 - f53)
    return np.array([xa[0] + xb[0], za[0], xa[1] + xb[1], za[1], xa[2] + xb[2], za[2], *xb, s10, s10 + 2 * xb[1]])


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_a_and_b_match_the_state_definitions_through_pade(seed: int) -> None:
    # d/dt p(t − τ) = (u − p(t − τ)) / τ for every axis; the states are fixed functions of p
    rng = np.random.default_rng(seed)
    p, u = rng.uniform(-2, 2, 9), rng.uniform(-2, 2, 9)
    A, B = continuous_matrices(TAU)
    p_rate = (u - p) / TAU
    h = 1e-6
    numeric = (states_from_positions(p + h * p_rate) - states_from_positions(p - h * p_rate)) / (2 * h)
    np.testing.assert_allclose(A @ states_from_positions(p) + B @ u, numeric, atol=1e-6)


def test_f_rows_1_to_9_vanish_along_the_reference(reference) -> None:
    A, B = continuous_matrices(reference.delay_s)
    F = reference.x_P @ A.T + reference.u_P @ B.T - reference.xd_P
    assert np.abs(F[:, :9]).max() <= 1e-9
    v = reference.velocity[:, :, 0]
    np.testing.assert_allclose(F[:, 9], 2 * v[:, 1] - v[:, 0] - v[:, 2], atol=1e-9)
    np.testing.assert_allclose(F[:, 10], F[:, 9], atol=1e-12)
    w = reference_disturbance(reference.xd_P, np.zeros((reference.samples, 2)))
    np.testing.assert_allclose(w, F, atol=1e-9)


def test_controllability_rank_is_nine_not_the_papers_eleven() -> None:
    ranks = controllability_ranks(TAU)
    assert ranks == {"extended": 9, "extended_states": 11, "original": 6, "original_states": 6}


def test_zoh_against_scipy_cont2discrete() -> None:
    A, B = continuous_matrices(TAU)
    Ad, Bd, Gamma = discretize(A, B, T)
    ref_Ad, ref_Bd, *_ = cont2discrete((A, B, np.eye(N_STATES), np.zeros((N_STATES, N_AXES))), T, method="zoh")
    np.testing.assert_allclose(Ad, ref_Ad, atol=MATRIX_TOL)
    np.testing.assert_allclose(Bd, ref_Bd, atol=MATRIX_TOL)
    _, ref_Gamma, *_ = cont2discrete((A, np.eye(N_STATES), np.eye(N_STATES), np.zeros((N_STATES, N_STATES))), T,
                                       method="zoh")
    np.testing.assert_allclose(Gamma, ref_Gamma, atol=MATRIX_TOL)
    assert Ad[0, 0] == pytest.approx(np.exp(-T / TAU))


@settings(max_examples=30, deadline=None)
@given(units=st.integers(2, 6), delay_s=st.floats(1e-3, 0.5), period_s=st.floats(1e-3, 0.1))
def test_the_closed_form_zoh_is_the_augmented_matrix_exponential(units: int, delay_s: float,
                                                                   period_s: float) -> None:
    """``discretize``'s closed forms (``A² = a A``) against SciPy's ``expm`` of
    ``T [[A, B, I], [0, 0, 0], [0, 0, 0]]`` (its blocks are Ad, Bd and Γ) for any number of units."""
    from scipy.linalg import expm

    from gravcomp.pipeline.axes import UnitLayout

    layout = UnitLayout(tuple(2 * i + 1 for i in range(units)))
    A, B = continuous_matrices(delay_s, layout)
    n, m = B.shape
    aug = np.zeros((2 * n + m, 2 * n + m))
    aug[:n, :n], aug[:n, n:n + m], aug[:n, n + m:] = A, B, np.eye(n)
    phi = expm(aug * period_s)
    for got, want in zip(discretize(A, B, period_s), (phi[:n, :n], phi[:n, n:n + m], phi[:n, n + m:]), strict=True):
        scale = max(1.0, float(np.abs(want).max()))
        np.testing.assert_allclose(got, want, atol=MATRIX_TOL * scale, rtol=0)


def test_discretize_refuses_a_matrix_that_is_not_the_delay_models() -> None:
    A, B = continuous_matrices(TAU)
    rotated = A.copy()
    rotated[0, 1] = 1.0 / TAU      # a coupling the delay model has not: A @ A is no longer a A
    with pytest.raises(ValueError, match="delay model"):
        discretize(rotated, B, T)
    with pytest.raises(ValueError, match="delay model"):
        discretize(-A, B, T)       # a > 0: not a delay


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), horizon=st.integers(1, 12))
def test_stacked_prediction_equals_stepping_the_delta_u_model(seed: int, horizon: int) -> None:
    rng = np.random.default_rng(seed)
    m = build_prediction(TAU, T, horizon)
    lam = rng.normal(size=N_STATES + N_AXES)
    dU = rng.normal(size=(horizon, N_AXES))
    d = rng.normal(size=(horizon, N_STATES))
    Y = m.V @ lam + m.W @ dU.ravel() + m.Z @ d.ravel()
    x = lam[:N_STATES].copy()
    u = lam[N_STATES:].copy()
    for j in range(horizon):
        u = u + dU[j]                       # ũ_k = ũ_{k−1} + Δũ_k
        x = m.Ad @ x + m.Bd @ u + d[j]      # x̃_{k+1} = Ad x̃ + Bd ũ + d_k
        np.testing.assert_allclose(Y[N_STATES * j:N_STATES * (j + 1)], x, atol=1e-9)
    # the paper's Z for a disturbance held at d̃_k is the special case of equal blocks
    held = np.tile(d[0], horizon)
    np.testing.assert_allclose(m.Z @ held, m.Z_held @ np.concatenate([d[0], np.zeros(N_AXES)]), atol=1e-9)


def test_margin_rows_are_the_margin_definitions() -> None:
    rng = np.random.default_rng(5)
    p = rng.uniform(-2, 2, 9)
    x = states_from_positions(p)
    xa, xb = p[XA], p[XB]
    expected = [xa[1] - xa[0], xa[2] - xa[1], xa[1] + xb[1] - xa[0], xa[2] - xa[1] - xb[1]]
    np.testing.assert_allclose(C_MARGIN @ x, expected, atol=MATRIX_TOL)
    # and states 10, 11 are the margin differences a1 − a2, b1 − b2 (f = 0 here)
    np.testing.assert_allclose(x[9:], [expected[0] - expected[1], expected[2] - expected[3]], atol=MATRIX_TOL)


def test_with_the_plan_f_rows_1_to_9_still_vanish_and_the_plan_is_a_model_trajectory(reference, campaign) -> None:
    """Planned offsets in states 7–9 (feed-forward leading by τ) and the plan's own balance in
    states 10–11: F from its definition matches the closed form of the model docstring, and
    ``E + F`` vanishes (the plan is a trajectory of the model)."""
    from gravcomp.pipeline.collision import boundaries

    n, T = reference.samples, reference.period_s
    t = reference.t_s
    xb = np.column_stack([0.3 * np.sin(0.05 * t), 0.1 * np.cos(0.03 * t), -0.2 * np.sin(0.02 * t)])
    vb = np.column_stack([0.015 * np.cos(0.05 * t), -0.003 * np.sin(0.03 * t), -0.004 * np.cos(0.02 * t)])
    planned = reference.with_offsets(xb, vb)
    b = boundaries(reference.position[:, :, 2], reference.velocity[:, :, 2], campaign.rig)
    f31_rate, f53_rate = np.gradient(b.f31, T), np.gradient(b.f53, T)
    x_P, xd_P = planned.x_P, planned.xd_P
    xa = reference.position[:, :, 0] - xb
    x_P[:, 9] = (2 * xa[:, 1] - xa[:, 0] - xa[:, 2]) - (b.f31 - b.f53)
    x_P[:, 10] = x_P[:, 9] + 2 * xb[:, 1]
    va = reference.velocity[:, :, 0] - vb
    xd_P[:, 9] = (2 * va[:, 1] - va[:, 0] - va[:, 2]) - (f31_rate - f53_rate)
    xd_P[:, 10] = xd_P[:, 9] + 2 * vb[:, 1]
    A, B = continuous_matrices(reference.delay_s)
    F = x_P @ A.T + planned.u_P @ B.T - xd_P
    assert np.abs(F[:, :9]).max() <= 1e-9
    np.testing.assert_allclose(F[:, 9], f31_rate - f53_rate, atol=1e-9)
    np.testing.assert_allclose(F[:, 10], f31_rate - f53_rate, atol=1e-9)
    w = reference_disturbance(xd_P, np.column_stack([f31_rate, f53_rate]))   # E + F
    assert np.abs(w).max() <= 1e-9 and n == len(w)


@pytest.mark.parametrize("preset", ["tracking-priority", "paper"])
def test_the_design_review_at_rest_is_the_one_on_the_whole_reference(campaign, reference, preset) -> None:
    """``gravcomp model`` reviews the QP the MPC would build from the campaign's settings alone (no
    kinematics, no keyframes, no controller): every matrix, rank and eigenvalue is the one of the
    MPC built on the whole reference, to the bit (none of them depends on where the arm is)."""
    from gravcomp.mpc.review import design_review

    assert design_review(campaign, preset) == design_review(campaign, preset, reference)


def test_the_design_review_of_four_units_at_rest_is_the_one_on_their_reference() -> None:
    """The same for four units (examples/four_point), whose reference is built from its URDF."""
    from gravcomp.mpc.review import design_review
    from gravcomp.pipeline.campaign import load_campaign
    from gravcomp.pipeline.reference import build_reference
    from tests.conftest import REPO

    four = load_campaign(REPO / "examples" / "four_point" / "campaign.toml")
    assert design_review(four) == design_review(four, reference=build_reference(four).head(400))


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), units=st.integers(2, 5), horizon=st.integers(1, 8),
       tracking=st.booleans())
def test_the_condensed_qp_is_the_cost_and_rows_over_the_horizon(seed: int, units: int, horizon: int,
                                                                 tracking: bool) -> None:
    """condense() against the cost and rows it condenses, built here from the prediction alone: with
    ``ΔU = M z + c`` (tracking-priority; ΔU = z for the paper's preset), ``Σ ŷᵀ Q ŷ + ΔUᵀ R ΔU``
    minus ``½ zᵀ H z + gᵀ z`` is the same at every z (the two differ by a constant); the
    unconstrained minimiser zeroes the gradient; the kept rows are ``A_full ΔU`` less their ``A_c
    c``, and the rows dropped do not depend on z."""
    from gravcomp.mpc.condensed import condense
    from gravcomp.mpc.model import margin_state_matrix
    from gravcomp.pipeline.axes import UnitLayout

    rng = np.random.default_rng(seed)
    lay = UnitLayout(tuple(range(1, units + 1)))
    m = build_prediction(TAU, T, horizon, lay)
    q, r = rng.uniform(0.1, 10.0, lay.n_states), rng.uniform(0.1, 10.0, lay.n_axes)
    qp = condense(m.V, m.W, m.Z, margin_state_matrix(lay), lay, horizon, np.diag(q), np.diag(r),
                  rng.uniform(0.5, 2.0, lay.n_axes), tracking, hard_margins=True, eliminate=True)
    lam = rng.normal(size=lay.n_states + lay.n_axes)
    D = 1e-3 * rng.normal(size=lay.n_states * horizon)
    c = 1e-3 * rng.normal(size=len(qp.c_cols_all)) if tracking else None
    Qb, Rb = np.kron(np.eye(horizon), np.diag(q)), np.kron(np.eye(horizon), np.diag(r))

    def dU_of(z: np.ndarray) -> np.ndarray:
        if qp.M is None:
            return z
        dU = qp.M @ z
        dU[qp.c_cols_all] += c
        return dU

    def cost(z: np.ndarray) -> float:
        dU = dU_of(z)
        y = m.V @ lam + m.W @ dU + m.Z @ D
        return float(y @ Qb @ y + dU @ Rb @ dU)

    g = qp.g_lam @ lam + qp.g_D @ D + (qp.g_c @ c if c is not None else 0.0)
    zs = [rng.normal(size=qp.H.shape[0]) for _ in range(4)]
    gaps = [cost(z) - (0.5 * z @ qp.H @ z + g @ z) for z in zs]
    scale = max(abs(cost(z)) for z in zs)
    np.testing.assert_allclose(gaps, gaps[0], rtol=0, atol=CONDENSED_TOL * scale)
    z_star = qp.unconstrained(lam, D, c)
    np.testing.assert_allclose(qp.H @ z_star + g, 0.0, atol=CONDENSED_TOL * max(1.0, np.abs(g).max()))
    z = zs[0]
    rows = qp.A_full @ dU_of(z)
    kept = qp.A @ z + (qp.A_c[qp.keep] @ c if c is not None else 0.0)
    np.testing.assert_allclose(kept, rows[qp.keep], rtol=0, atol=CONDENSED_TOL * max(1.0, np.abs(rows).max()))
    if qp.M is not None:
        assert not np.any((qp.A_full @ qp.M)[~qp.keep])
