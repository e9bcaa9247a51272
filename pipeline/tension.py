"""The winch tension plan: at every reference sample, the cable tensions that take the arm's weight
off its joints best.

With the joints' static moments affine in the tensions, ``M_j(F) = M0_j + B_j F``
(:mod:`gravcomp.pipeline.statics`, frame A, [N·m]), the plan at each sample is

    F* = argmin  Σ_j w_j ‖M0_j + B_j F‖²      subject to  tension_min_N ≤ F_i ≤ tension_max_N
              F

(the objective in N²·m², the weights ``w_j`` [-] default 1: every joint's moment counts alike;
the base carries the rest, ``m g − Σ F_i`` [N]), plus a tie-break ``ε ‖F‖²`` with ``ε = TIE_BREAK ·
tr(G) / U`` [m²] (G below): among the tensions of least moment, the least loaded. The moments alone
need not fix the tensions: on the five-point example (two cables on each of two booms) the
combination (−1, 2, −4, 3, 0) of the five tensions changes no joint's moment at any sample (rank 4
of 5: it is a zero wrench on link3 and a force through joint4's axis on link4), and without the
tie-break the plan jumped along it from sample to sample (25 kN/s against 500 N/s). With it the
plan is unique and continuous in the pose: 23.5 N/s there, and the moments within 1e-12 N·m of the
untied optimum on both examples (``python bench/tension.py``).

It is a bounded least squares in U unknowns: at the
optimum each tension is free or at one of its bounds, and on each of the 3^U such faces the cost is
least at the solution of the face's normal equations (a pseudo-inverse where they are singular).
The optimum is the least-cost face solution that lies within the bounds (each is feasible, so none
beats the optimum, and the optimum's own face gives it): exact, with no iteration, and batched over
the samples (27 faces for three cables).

:class:`TensionPlan` holds the tensions, the residual moments with and without the cables, the
base's share and the tension rates; :meth:`TensionPlan.windows` says where a plan is not feasible:
a tension at its upper bound (the winch has no reserve left for the arm's weight) or changing faster
than ``tension_rate_max_N_s``.
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass

import numpy as np

from gravcomp.pipeline.campaign import Cables, Campaign
from gravcomp.pipeline.kinematics import ArmModel
from gravcomp.pipeline.statics import StaticLoads, static_loads

TIE_BREAK = 1e-10
"""The tie-break's weight relative to the mean of G's diagonal [-] (module docstring): small enough
that a well-posed plan moves by < 1e-5 N (the default campaign: 4.5e-6 N), large enough against the
1e-16 round-off of a rank-deficient G."""

AT_BOUND_TOL_N = 1e-6
"""A tension within this of its upper bound counts as at it [N]."""


@dataclass(frozen=True)
class Window:
    """Samples ``[start, end)`` where a unit's tension plan is not feasible, and why (``at
    tension_max_N`` or ``rate``), with the worst value there ([N] or [N/s])."""

    unit: int
    start: int
    end: int
    why: str
    worst: float


@dataclass(frozen=True)
class TensionPlan:
    """The tensions over a reference (module docstring).

    Attributes:
        t_s: (K,) [s]. units: (U,) the units' ids, in the tensions' column order.
        joint_names: (J,) the arm's joints.
        tension_N: (K, U) the cables' tensions [N].
        residual_Nm: (K, J) each joint's moment with the cables, ‖M_j(F)‖ [N·m].
        gravity_Nm: (K, J) without them, ‖M0_j‖ [N·m].
        weight_N: the arm's weight [N].
        limits: the cables (their tension and rate limits).
    """

    t_s: np.ndarray
    units: tuple[int, ...]
    joint_names: tuple[str, ...]
    tension_N: np.ndarray
    residual_Nm: np.ndarray
    gravity_Nm: np.ndarray
    weight_N: float
    limits: Cables

    @property
    def base_force_N(self) -> np.ndarray:
        """(K,) the vertical force the base carries, ``m g − Σ F_i`` [N]."""
        return self.weight_N - self.tension_N.sum(axis=1)

    @property
    def rate_N_s(self) -> np.ndarray:
        """(K, U) the tensions' rates of change [N/s] (central differences)."""
        if len(self.t_s) < 2:
            return np.zeros_like(self.tension_N)
        return np.gradient(self.tension_N, self.t_s, axis=0)

    def windows(self) -> list[Window]:
        """Where a tension is at its upper bound or changes faster than its limit, per unit, as
        contiguous windows of samples."""
        out = []
        rate = np.abs(self.rate_N_s)
        for i, unit in enumerate(self.units):
            for why, bad, value in (
                    ("at tension_max_N", self.tension_N[:, i] >= self.limits.tension_max_N - AT_BOUND_TOL_N,
                     self.tension_N[:, i]),
                    ("rate", rate[:, i] > self.limits.tension_rate_max_N_s, rate[:, i])):
                edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(int), [0]])))
                for start, end in zip(edges[0::2], edges[1::2], strict=True):
                    out.append(Window(unit, int(start), int(end), why, float(value[start:end].max())))
        return sorted(out, key=lambda w: (w.start, w.unit))


def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(K, f) ``A⁻¹ b`` for (K, f, f) and (K, f); through the pseudo-inverse when some A is
    singular (a least-norm solution, which has the face's least cost too)."""
    try:
        return np.linalg.solve(A, b[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return np.einsum("kab,kb->ka", np.linalg.pinv(A, hermitian=True), b)


def bounded_least_squares(G: np.ndarray, h: np.ndarray, lower: float, upper: float) -> np.ndarray:
    """(K, U) ``argmin_F Fᵀ G F − 2 hᵀ F`` within ``[lower, upper]`` for each of K problems, G (K,
    U, U) symmetric positive semidefinite, h (K, U) (module docstring: the least-cost face
    solution within the bounds)."""
    best = _solve(G, h)                                   # the free face first: within the bounds, done
    inside = np.all((best >= lower) & (best <= upper), axis=1)
    if np.all(inside):
        return best
    rest = ~inside
    best[rest] = bounded_least_squares_faces(G[rest], h[rest], lower, upper)
    return best


def bounded_least_squares_faces(G: np.ndarray, h: np.ndarray, lower: float, upper: float) -> np.ndarray:
    """:func:`bounded_least_squares` by every face (3^U of them)."""
    K, U = h.shape
    best = np.full((K, U), np.nan)
    best_cost = np.full(K, np.inf)
    for faces in itertools.product((0, 1, 2), repeat=U):            # 0 free, 1 at lower, 2 at upper
        free = [i for i, f in enumerate(faces) if f == 0]
        fixed = [i for i, f in enumerate(faces) if f != 0]
        F = np.empty((K, U))
        for i in fixed:
            F[:, i] = lower if faces[i] == 1 else upper
        if free:
            rhs = h[:, free] - np.einsum("kab,kb->ka", G[:, free][:, :, fixed], F[:, fixed])
            F[:, free] = _solve(G[:, free][:, :, free], rhs)
            inside = np.all((F[:, free] >= lower) & (F[:, free] <= upper), axis=1)
        else:
            inside = np.ones(K, dtype=bool)
        cost = np.einsum("ka,kab,kb->k", F, G, F) - 2.0 * np.einsum("ka,ka->k", h, F)
        take = inside & (cost < best_cost)
        best[take], best_cost[take] = F[take], cost[take]
    return best


def plan_tensions(loads: StaticLoads, t_s: np.ndarray, units: tuple[int, ...], limits: Cables,
                  joint_weights: np.ndarray | None = None, tie_break: float = TIE_BREAK) -> TensionPlan:
    """The tension plan over the samples of ``loads`` at times ``t_s`` (K,) [s] (module
    docstring); ``joint_weights`` (J,) [-] (None: 1 each); ``tie_break`` [-] (0: the moments alone,
    the bound the tied plan is measured against)."""
    J = len(loads.joint_names)
    w = np.ones(J) if joint_weights is None else np.asarray(joint_weights, dtype=float)
    if w.shape != (J,) or np.any(w < 0):
        raise ValueError(f"{J} joint weights ≥ 0, got {w}")
    K, U = loads.per_tension_m.shape[0], loads.per_tension_m.shape[3]
    root = np.sqrt(w)[None, :, None]
    A = (loads.per_tension_m * root[..., None]).reshape(K, 3 * J, U)          # the rows √w_j B_j
    b = (loads.gravity_Nm * root).reshape(K, 3 * J, 1)
    At = A.transpose(0, 2, 1)
    G = At @ A
    G = G + (tie_break * np.trace(G, axis1=1, axis2=2) / U)[:, None, None] * np.eye(U)
    h = -(At @ b)[..., 0]
    F = bounded_least_squares(G, h, limits.tension_min_N, limits.tension_max_N)
    return evaluate_tensions(loads, t_s, units, limits, F)


def campaign_tensions(campaign: Campaign, model: ArmModel, t_s: np.ndarray, q: np.ndarray, base_a: np.ndarray,
                      units: tuple[int, ...], tension_N: np.ndarray | None = None) -> TensionPlan | None:
    """The tension plan of a campaign's reference: joints ``q`` (K, n) in the keyframes' order,
    the base (K, 3) in frame A, the campaign's gravity and cables; ``tension_N`` (K, U) [N]: the
    tensions already planned (a reference file's), evaluated instead of planned again. None, with a
    warning naming the URDF, when its links have no mass (no inertias: nothing to compensate)."""
    loads = static_loads(model, model.full_coordinates(q, base_a), campaign.rig.gravity_m_s2)
    if loads.weight_N <= 0.0:
        warnings.warn(f"{campaign.urdf_path}: the URDF's links have no inertias: the reference has no tension "
                      "columns and the check no gravity-compensation section", stacklevel=2)
        return None
    if tension_N is None:
        return plan_tensions(loads, t_s, units, campaign.rig.cables)
    return evaluate_tensions(loads, t_s, units, campaign.rig.cables, tension_N)


def evaluate_tensions(loads: StaticLoads, t_s: np.ndarray, units: tuple[int, ...], limits: Cables,
                      tension_N: np.ndarray) -> TensionPlan:
    """The plan of given tensions (K, U) [N]: their residual moments and windows."""
    F = np.asarray(tension_N, dtype=float)
    return TensionPlan(t_s=np.asarray(t_s, dtype=float), units=units, joint_names=loads.joint_names, tension_N=F,
                       residual_Nm=np.linalg.norm(loads.moments(F), axis=2),
                       gravity_Nm=np.linalg.norm(loads.gravity_Nm, axis=2), weight_N=loads.weight_N, limits=limits)
