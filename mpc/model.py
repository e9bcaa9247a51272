"""The state-extended model of the seed paper (§2.1.3–3.2), with its signs (model notes).

State (11), all at t − τ: ``[X1, Z1, X3, Z3, X5, Z5, xb1, xb3, xb5, s10, s11]`` with
``X_i = xa_i + xb_i``, ``Z_i = za_i``, ``s10 = a1 − a2 = (2xa3 − xa1 − xa5) − (f31 − f53)`` and
``s11 = b1 − b2 = s10 + 2 xb3``. Input (9): ``[xa1, xb1, za1, xa3, xb3, za3, xa5, xb5, za5]``.
The delay is the first-order Padé ``d/dt p(t − τ) = (p(t) − p(t − τ)) / τ``:

    ẋ = A x + B u + E,   A = [[−I9/τ, 0], [S, 0]],   B = [I3⊗B1; I3⊗B2; B3]
    S = (1/τ) [[1, 0, −2, 0, 1, 0, −1, 2, −1], [1, 0, −2, 0, 1, 0, −1, 0, −1]]
    B1 = (1/τ) [[1, 1, 0], [0, 0, 1]],  B2 = (1/τ) [0, 1, 0]
    B3 = (1/τ) [[−1, 0, 0, 2, 0, 0, −1, 0, 0], [−1, 0, 0, 2, 2, 0, −1, 0, 0]]
    E = [0 (9); −(ḟ31 − ḟ53); −(ḟ31 − ḟ53)]

Error model about the reference ``x_P``, ``u_P`` (:mod:`gravcomp.pipeline.reference`):
``dx̃/dt = A x̃ + B ũ + E + F`` with ``F = A x_P + B u_P − ẋ_P``. With the planned offsets ``xb`` in
states 7–9 and their feed-forward ``ub = xb + τ ẋb`` (beams ``xc + τ ẋc − ub``), and balance
references ``σ10, σ11`` in states 10–11, rows 1–9 of F vanish and

    F10 = (2ẋc3 − ẋc1 − ẋc5) + (ẋb1 − 2ẋb3 + ẋb5) − σ̇10,   F11 = (2ẋc3 − ẋc1 − ẋc5) + (ẋb1 + ẋb5) − σ̇11.

Without a plan (xb = σ = 0, the paper's references) both are ``2ẋc3 − ẋc1 − ẋc5``. With the plan's
own balance (``σ10 = s10`` along the planned positions) ``F10 = F11 = ḟ31 − ḟ53`` and ``E + F = 0``:
the plan is a trajectory of the model.
ZOH with period T gives ``Ad = e^{AT}``, ``Bd = Γ B`` and ``Γ = ∫₀ᵀ e^{Aσ} dσ``, ``d_k = Γ (E +
F)_k``. They are closed forms: ``A² = a A`` with ``a = −1/τ`` (A's block rows ``[−I/τ, 0]`` and
``[S, 0]``), so ``Aⁱ = aⁱ⁻¹ A`` and ``e^{Aσ} = I + A (e^{aσ} − 1)/a``, hence
``Ad = I + A φ``, ``Γ = T I + A (φ − T)/a`` with ``φ = (e^{aT} − 1)/a`` (tested against SciPy's
``cont2discrete`` and ``expm``). The Δu model on ``λ_k = [x̃_k; ũ_{k−1}]`` (20) is
``λ_{k+1} = Ã λ_k + B̃ Δũ_k + d̃_k`` with ``Ã = [[Ad, Bd], [0, I]]``, ``B̃ = [Bd; I]``,
``d̃ = [d; 0]``; stacked over N steps ``Ŷ = V λ_k + W ΔU + Z D`` where ``D`` stacks
``d_k … d_{k+N−1}`` (the disturbance is known from the reference; the paper's constant ``d̃_k`` is
the special case of equal blocks).

Controllability: the paper prints rank 11; these matrices give 9 — states 10–11 are fixed linear
combinations of states 1–9 plus the f terms (outputs, not independent states). The original
6-state tracking system has rank 6. :func:`controllability_ranks` computes both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gravcomp.pipeline.axes import THREE_UNITS, UnitLayout

SQUARE_TOL = 1e-12
"""``A @ A`` equals ``a A`` to this share of ``a²`` (rounding) for A to be the delay model's [-]."""


def unit_state_map(layout: UnitLayout = THREE_UNITS) -> np.ndarray:
    """(3N, 3N) the unit states ``[X{u}, Z{u} unit by unit, xb{u}…]`` from the inputs ``u`` (input
    order): ``X = xa + xb``, ``Z = za``, and the offsets. Its inverse has entries 0 and ±1."""
    n, na = layout.n_units, layout.n_axes
    T = np.zeros((na, na))
    for j in range(n):
        T[2 * j, [layout.xa[j], layout.xb[j]]] = 1.0
        T[2 * j + 1, layout.za[j]] = 1.0
        T[2 * n + j, layout.xb[j]] = 1.0
    return T


def _inverse_map(layout: UnitLayout) -> np.ndarray:
    """The inputs from the unit states: ``xa = X − xb``, ``za = Z``, ``xb`` (exact integers)."""
    return np.rint(np.linalg.inv(unit_state_map(layout)))


def balance_state_map(layout: UnitLayout = THREE_UNITS) -> np.ndarray:
    """(2N − 4, 3N) the balance states as functions of the unit states (the f terms aside):
    ``−S`` where ``A``'s balance rows are ``S/τ`` (:func:`continuous_matrices`)."""
    L, _ = layout.balance_maps()
    return L @ _inverse_map(layout)


def margin_state_matrix(layout: UnitLayout = THREE_UNITS) -> np.ndarray:
    """(3N − 5, 5N − 4) the margins as functions of the state: ``margin = C x − P f`` (P from
    :meth:`UnitLayout.margin_maps`); the balance states do not enter."""
    M, _ = layout.margin_maps()
    C = np.zeros((layout.n_margins, layout.n_states))
    C[:, : layout.n_axes] = M @ _inverse_map(layout)
    return C


C_MARGIN = margin_state_matrix(THREE_UNITS)
"""(4, 11) the margins ``[a1, a2, b1, b2]`` of today's rig from the state (plus ``−f``)."""


def continuous_matrices(delay_s: float, layout: UnitLayout = THREE_UNITS) -> tuple[np.ndarray, np.ndarray]:
    """``A`` (5N−4, 5N−4) and ``B`` (5N−4, 3N) of the continuous model for delay τ [s], built from
    the layout: the unit states follow the delayed inputs (first-order Padé), the balance states
    are linear in the units' (``L u − Q f``, :meth:`UnitLayout.balance_maps`), so

        A = [[−I/τ, 0], [−L T⁻¹/τ, 0]],   B = [T/τ; L/τ]

    with T the unit states from the inputs (:func:`unit_state_map`). For three units these are
    the model notes' matrices (S, B1, B2, B3) exactly."""
    if delay_s <= 0:
        raise ValueError("delay_s must be positive")
    inv = 1.0 / delay_s
    na, ns = layout.n_axes, layout.n_states
    L, _ = layout.balance_maps()
    A = np.zeros((ns, ns))
    A[:na, :na] = -inv * np.eye(na)
    A[na:, :na] = inv * -balance_state_map(layout)
    B = np.vstack([inv * unit_state_map(layout), inv * L])
    return A, B


def discretize(A: np.ndarray, B: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ZOH of the model's ``A`` (n, n), ``B`` (n, m) over ``period_s`` [s]: ``Ad = e^{AT}``,
    ``Bd = Γ B`` and ``Γ = ∫₀ᵀ e^{Aσ} dσ``, in closed form (module docstring: ``A² = a A``,
    ``a = A[0, 0] = −1/τ``). Raises ValueError for an A not of that form."""
    n = A.shape[0]
    a = float(A[0, 0])
    if a >= 0.0 or np.max(np.abs(A @ A - a * A), initial=0.0) > SQUARE_TOL * a * a:
        raise ValueError("A is not the delay model's (A @ A = a A with a = A[0, 0] < 0)")
    T = float(period_s)
    phi = math.expm1(a * T) / a                 # ∫₀ᵀ e^{aσ} dσ
    eye = np.eye(n)
    Ad = eye + A * phi
    Gamma = T * eye + A * ((phi - T) / a)
    return Ad, Gamma @ B, Gamma


def reference_disturbance(x_P_rate: np.ndarray, f_rate: np.ndarray, layout: UnitLayout = THREE_UNITS) -> np.ndarray:
    """(K, 5N−4) ``E + F`` along a reference whose input feed-forward leads by τ (module docstring).

    The unit rows vanish; each balance state's is its rate along the reference less its planned
    reference's rate: ``(L T⁻¹) ẋ_units − Q ḟ − σ̇``.

    Args:
        x_P_rate: (K, 5N−4) ``ẋ_P``: rates of the unit states and the balance references (for
            three units ``[xc1, zc1, xc3, zc3, xc5, zc5, xb1, xb3, xb5, σ10, σ11]``) [m/s].
        f_rate: (K, N−1) the boundaries' rates ``ḟ`` of the pairs, left to right [m/s].
    """
    r = np.asarray(x_P_rate, dtype=float)
    na = layout.n_axes
    _, Q = layout.balance_maps()
    out = np.zeros((len(r), layout.n_states))
    out[:, na:] = r[:, :na] @ balance_state_map(layout).T - np.asarray(f_rate, dtype=float) @ Q.T - r[:, na:]
    return out


def controllability_rank(A: np.ndarray, B: np.ndarray, tol: float | None = None) -> int:
    """Rank of ``[B, AB, …, A^{n−1}B]``."""
    n = A.shape[0]
    blocks = [B]
    for _ in range(n - 1):
        blocks.append(A @ blocks[-1])
    return int(np.linalg.matrix_rank(np.hstack(blocks), tol=tol))


def controllability_ranks(delay_s: float, layout: UnitLayout = THREE_UNITS) -> dict[str, int]:
    """Ranks of the extended (5N−4-state) and the original 2N-state tracking systems."""
    A, B = continuous_matrices(delay_s, layout)
    track = 2 * layout.n_units
    A_track = -np.eye(track) / delay_s
    B_track = unit_state_map(layout)[:track] / delay_s
    return {"extended": controllability_rank(A, B), "extended_states": layout.n_states,
            "original": controllability_rank(A_track, B_track), "original_states": track}


@dataclass(frozen=True)
class Prediction:
    """The Δu model and its stacked prediction over N steps.

    Attributes:
        A, B: continuous matrices. Ad, Bd, Gamma: discrete (ZOH), ``Γ = ∫₀ᵀ e^{Aσ} dσ``.
        At, Bt: ``Ã`` (20, 20), ``B̃`` (20, 9) for three units (n units: 8n − 4 and 3n).
        V: (11N, 20), W: (11N, 9N), Z: (11N, 11N) with ``Ŷ = V λ + W ΔU + Z D``, D = (d_k … d_{k+N−1}).
        Z_held: (11N, 20) the paper's ``Z_j = C̃ Σ_{i<j} Ã^i`` for a disturbance held at ``d̃_k``.
        N: horizon. period_s, delay_s.
    """

    A: np.ndarray
    B: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    Gamma: np.ndarray
    At: np.ndarray
    Bt: np.ndarray
    V: np.ndarray
    W: np.ndarray
    Z: np.ndarray
    Z_held: np.ndarray
    N: int
    period_s: float
    delay_s: float



def build_prediction(delay_s: float, period_s: float, horizon: int,
                     layout: UnitLayout = THREE_UNITS) -> Prediction:
    """Build every model matrix once for a campaign (τ, T, N) and its units (any number: the
    state is 5n−4 long and the input 3n for n units)."""
    A, B = continuous_matrices(delay_s, layout)
    Ad, Bd, Gamma = discretize(A, B, period_s)
    ns, na = layout.n_states, layout.n_axes
    nl = ns + na
    At = np.zeros((nl, nl))
    At[:ns, :ns] = Ad
    At[:ns, ns:] = Bd
    At[ns:, ns:] = np.eye(na)
    Bt = np.vstack([Bd, np.eye(na)])
    powers = [np.eye(nl)]
    for _ in range(horizon):
        powers.append(At @ powers[-1])
    N = horizon
    V = np.zeros((ns * N, nl))
    W = np.zeros((ns * N, na * N))
    Z = np.zeros((ns * N, ns * N))
    Z_held = np.zeros((ns * N, nl))
    for j in range(1, N + 1):
        rows = slice(ns * (j - 1), ns * j)
        V[rows] = powers[j][:ns]
        for i in range(j):
            W[rows, na * i:na * (i + 1)] = (powers[j - 1 - i] @ Bt)[:ns]
            Z[rows, ns * i:ns * (i + 1)] = powers[j - 1 - i][:ns, :ns]
            Z_held[rows] += powers[i][:ns]
    return Prediction(A=A, B=B, Ad=Ad, Bd=Bd, Gamma=Gamma, At=At, Bt=Bt, V=V, W=W, Z=Z, Z_held=Z_held, N=N,
                      period_s=period_s, delay_s=delay_s)
