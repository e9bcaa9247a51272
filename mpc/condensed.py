"""The MPC's QP over the horizon, condensed: every matrix that does not change from step to step.

With the stacked prediction ``Ŷ = V λ + W ΔU + Z D`` (:class:`gravcomp.mpc.model.Prediction`,
λ = ``[x̃_k; ũ_{k−1}]``, ΔU the input increments over the horizon (3nN,), D the reference
disturbance (5n−4)N), the cost ``Σ ŷᵀ Q ŷ + Δuᵀ R Δu`` is ``½ ΔUᵀ H ΔU + gᵀ ΔU`` with

    H = 2 (Wᵀ Q̄ W + R̄),   g = G_λ λ + G_D D,   G_λ = 2 Wᵀ Q̄ V,   G_D = 2 Wᵀ Q̄ Z

(Q̄, R̄ block-diagonal over the horizon). The rows ``A_full ΔU ≤ b`` are, in this order: travel up
and down (``L ΔU`` and ``−L ΔU``, L the cumulative sum over the horizon), the increments (``±I``),
their changes (``±Dif``, ``Δũ_{k+i} − Δũ_{k+i−1}``), braking (``±(L + g_b)``, ``g_b = v_max / (a_b
T)`` per axis, :meth:`gravcomp.pipeline.axes.AxisArrays.brake_gain`) and, with hard margins, the
margins of the predicted states (``−C_M W ΔU ≤ r_M − target + C_M (V λ + Z D) + C δ``, r_M the
margins along the reference, C_M the margin rows of the state over the horizon, δ the input bias in
state space).

``tracking-priority`` eliminates the tracking equalities: each unit's global x and its slider's z
move by the correction's increments c, so ``ΔU = M z + c`` with z the winch offsets' increments
(nN,), M one +1 (the winch) and one −1 (the beam) per column; then ``H_z = Mᵀ H M``, ``g_z = Mᵀ g
+ (Mᵀ H)[:, c] c``, and the rows ``A_full M z ≤ b − A_full[:, c] c``, less the slider rows, which
do not depend on z. The unconstrained minimiser ``z* = −H⁻¹ g`` is ``K_λ λ + K_D D (+ K_c c)``.

This module is NumPy alone (no compiled kernels, no solver): the design review
(:mod:`gravcomp.mpc.review`) reads it, and the settings it is built from (:func:`mpc_preset`),
without loading the controller's kernels, and :class:`gravcomp.mpc.controller.MPCController`
builds its step from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gravcomp.pipeline.axes import UnitLayout
from gravcomp.pipeline.campaign import PRESETS, Campaign
from gravcomp.pipeline.errors import InputError


def tracking_gain_is_stable(gain: float, delay_steps: int) -> bool:
    """The input-bias estimate of gain ``gain`` (:mod:`gravcomp.mpc.estimator`), whose correction
    the rig sees d periods later than the model assumes, is stable iff every root of
    ``z^{d+1} − z^d + gain`` lies inside the unit circle (the same polynomial as an integral
    feedback ``fb += gain · e`` through a pure delay of d periods); checked with d the model's
    delay, so a rig up to twice as late is covered."""
    coeffs = np.zeros(delay_steps + 2)
    coeffs[0], coeffs[1], coeffs[-1] = 1.0, -1.0, gain
    return bool(np.max(np.abs(np.roots(coeffs))) < 1.0)


def mpc_preset(campaign: Campaign, preset: str | None = None) -> str:
    """The preset the MPC of ``campaign`` runs (``preset``, else the campaign's), checked: one of
    :data:`~gravcomp.pipeline.campaign.PRESETS`, and for ``tracking-priority`` a tracking gain
    that is stable through the rig's delay (:func:`tracking_gain_is_stable`). The controller and
    the design review both build on it.

    Raises:
        InputError: naming the preset or ``controller.tracking_gain``.
    """
    chosen = preset or campaign.controller.preset
    if chosen not in PRESETS:
        raise InputError("controller", "preset", f"tracking-priority or paper, got {chosen!r}")
    gain, delay = campaign.controller.tracking_gain, campaign.rig.delay_steps
    if chosen == "tracking-priority" and not tracking_gain_is_stable(gain, delay):
        raise InputError(campaign.path, "controller.tracking_gain",
                         f"a gain that is stable through a delay of {delay} period(s), got {gain}")
    return chosen


@dataclass(frozen=True)
class CondensedQP:
    """The condensed QP of one controller (module docstring); shapes for n units, horizon N and
    nz variables (nN with the equalities eliminated, else 3nN).

    Attributes:
        H: (nz, nz) the Hessian. A: (m, nz) the inequality rows kept (``A_full M`` less the rows
            that do not depend on the variables). A_eq: (2nN, 3nN) the tracking equalities when they
            are left to the solver, else None. A_full: (8·3nN [+ (3n−5)N], 3nN) every row over ΔU.
        M: (3nN, nN) ``ΔU = M z + c`` (tracking-priority), else None. keep: (len(A_full),) bool, the
            rows of A_full that are in A. A_c: (len(A_full), 2nN) ``A_full[:, c_cols_all]`` (b less
            ``A_c c``), or (len(A_full), 0). eliminated: the equalities are eliminated (M and no A_eq).
        c_cols: (2n,) one step's entries of ΔU the correction moves, the units' x then their z.
        c_cols_all: (2nN,) those of every step.
        g_lam, g_D, g_c: ``g = G_λ λ + G_D D + G_c c`` in the variables, (nz, 8n−4), (nz, (5n−4)N),
            (nz, 2nN) (G_c (nz, 0) without elimination).
        K_lam, K_D, K_c: ``z* = −H⁻¹ g`` as ``K_λ λ + K_D D + K_c c``, the same shapes.
        CM_V, CM_Z: ((3n−5)N, 8n−4) and ((3n−5)N, (5n−4)N) the predicted margins' terms ``C_M V``,
            ``C_M Z``. margin_delta: ((3n−5)N, 5n−4) the bias's share ``C δ`` over the horizon.
    """

    H: np.ndarray
    A: np.ndarray
    A_eq: np.ndarray | None
    A_full: np.ndarray
    M: np.ndarray | None
    keep: np.ndarray
    A_c: np.ndarray
    eliminated: bool
    c_cols: np.ndarray
    c_cols_all: np.ndarray
    g_lam: np.ndarray
    g_D: np.ndarray
    g_c: np.ndarray
    K_lam: np.ndarray
    K_D: np.ndarray
    K_c: np.ndarray
    CM_V: np.ndarray
    CM_Z: np.ndarray
    margin_delta: np.ndarray

    def unconstrained(self, lam: np.ndarray, D: np.ndarray, c_vals: np.ndarray | None) -> np.ndarray:
        """(nz,) ``z* = −H⁻¹ g`` at λ (8n−4,), D ((5n−4)N,) and the correction's increments
        ``c_vals`` (2nN,) (None without elimination), through the precomputed gains."""
        z = self.K_lam @ lam + self.K_D @ D
        return z + self.K_c @ c_vals if c_vals is not None else z


def condense(V: np.ndarray, W: np.ndarray, Z: np.ndarray, C_margin: np.ndarray, layout: UnitLayout,
             horizon: int, Q: np.ndarray, R: np.ndarray, brake_gain: np.ndarray, tracking: bool,
             hard_margins: bool, eliminate: bool) -> CondensedQP:
    """The condensed QP (module docstring) of the prediction ``V, W, Z``
    (:class:`gravcomp.mpc.model.Prediction`) over ``horizon`` steps for ``layout``'s units.

    Args:
        C_margin: (3n−5, 5n−4) the margins from the state (:func:`gravcomp.mpc.model.margin_state_matrix`).
        Q, R: (5n−4, 5n−4) and (3n, 3n) the state and input weights.
        brake_gain: (3n,) ``v_max / (a_b T)`` per axis [-].
        tracking: the tracking-priority preset (the equalities ``ΔU = M z + c``); False: the paper's.
        hard_margins: the margin rows are in the QP.
        eliminate: (with ``tracking``) eliminate the equalities; False leaves them to the solver.
    """
    N = horizon
    na, nu = layout.n_axes, layout.n_units
    XA, XB, ZA = layout.xa, layout.xb, layout.za
    Qb = np.kron(np.eye(N), Q)
    Rb = np.kron(np.eye(N), R)
    H = 2.0 * (W.T @ Qb @ W + Rb)
    G_lam = 2.0 * W.T @ Qb @ V           # g = G_lam λ + G_D D
    G_D = 2.0 * W.T @ Qb @ Z
    # the input bias, held over the horizon, shifts every predicted margin by C δ (the cost stays
    # on the nominal states: chasing a bias a saturated axis shows would feed it)
    margin_delta = np.tile(C_margin, (N, 1))
    L = np.kron(np.tril(np.ones((N, N))), np.eye(na))
    eye = np.eye(na * N)
    Dif = np.kron(np.eye(N) - np.eye(N, k=-1), np.eye(na))   # Δũ_{k+i} − Δũ_{k+i−1}
    CM = np.kron(np.eye(N), C_margin)
    # braking: u + (v_max / a_b) · Δu/T within travel, a_b = BRAKE_ACCEL_SHARE · a. The set is
    # invariant under braking at a_b (Δ' = Δ − a_b T² keeps u' + gΔ' ≤ u + gΔ whenever
    # Δ ≤ v_max T), so an axis heading for a stop can always brake in time and the next QP
    # stays feasible; the rest of a is left to the reference's own acceleration (a beam must
    # mirror its winch's braking on top of following the unit)
    brake = L + np.kron(np.eye(N), np.diag(brake_gain))
    blocks = [L, -L, eye, -eye, Dif, -Dif, brake, -brake] + ([-CM @ W] if hard_margins else [])
    A_full = np.vstack(blocks)
    c_cols = np.concatenate([XA, ZA])    # one step's entries of c: units' x, then z
    c_cols_all = np.concatenate([na * j + c_cols for j in range(N)])
    M: np.ndarray | None = None
    A_eq: np.ndarray | None = None
    if tracking:
        M = np.zeros((na * N, nu * N))
        for j in range(N):
            for i in range(nu):
                M[na * j + XB[i], nu * j + i] = 1.0
                M[na * j + XA[i], nu * j + i] = -1.0
    if tracking and eliminate:
        assert M is not None
        H_qp = M.T @ H @ M
        g_lam, g_D = M.T @ G_lam, M.T @ G_D
        g_c = np.ascontiguousarray((M.T @ H)[:, c_cols_all])
        Ab = A_full @ M
        keep = np.any(np.abs(Ab) > 0, axis=1)        # slider rows do not depend on the offsets
        A = Ab[keep]
        A_c = A_full[:, c_cols_all]                  # b_b = b − A_full c
    else:
        H_qp, g_lam, g_D, A = H, G_lam, G_D, A_full
        keep = np.ones(A_full.shape[0], dtype=bool)
        g_c = np.zeros((H.shape[0], 0))
        A_c = np.zeros((A_full.shape[0], 0))
        if tracking:
            # the full nine-input QP with the tracking equalities: Δũ_xa + Δũ_xb = c_x, Δũ_za = c_z
            A_eq = np.zeros((2 * nu * N, na * N))
            for j in range(N):
                for i in range(nu):
                    A_eq[2 * nu * j + i, [na * j + XA[i], na * j + XB[i]]] = 1.0
                    A_eq[2 * nu * j + nu + i, na * j + ZA[i]] = 1.0
    H_inv_neg = -np.linalg.inv(H_qp)
    return CondensedQP(H=H_qp, A=A, A_eq=A_eq, A_full=A_full, M=M, keep=keep, A_c=A_c,
                       eliminated=tracking and eliminate, c_cols=c_cols, c_cols_all=c_cols_all, g_lam=g_lam,
                       g_D=g_D, g_c=g_c, K_lam=H_inv_neg @ g_lam, K_D=H_inv_neg @ g_D, K_c=H_inv_neg @ g_c,
                       CM_V=CM @ V, CM_Z=CM @ Z, margin_delta=margin_delta)
