"""``gravcomp model``: a design review of the model and the MPC an engineer can read first."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from gravcomp.mpc.condensed import CondensedQP, condense, mpc_preset
from gravcomp.mpc.model import Prediction, build_prediction, controllability_ranks, margin_state_matrix
from gravcomp.pipeline.axes import AxisArrays, UnitLayout
from gravcomp.pipeline.campaign import Campaign

if TYPE_CHECKING:
    from gravcomp.pipeline.reference import Reference


def _m(a: np.ndarray) -> list:
    return np.round(np.asarray(a, dtype=float), 12).tolist()


def closed_loop_matrix(qp: CondensedQP, model: Prediction, layout: UnitLayout) -> np.ndarray:
    """(8n−4, 8n−4) ``λ_{k+1} = (Ã + B̃ G) λ_k`` of the unconstrained controller ``qp`` on
    ``model`` for the n units of ``layout`` ((20, 20) for three), disturbance and the tracking
    integrator held at zero; G maps λ to the first input increment."""
    N_STATES, N_AXES = layout.n_states, layout.n_axes
    XA, XB, ZA = layout.xa, layout.xb, layout.za
    n = N_STATES + N_AXES
    G = np.zeros((N_AXES, n))
    zero_D = np.zeros(N_STATES * model.N)
    for j in range(n):
        lam = np.zeros(n)
        lam[j] = 1.0
        u_prev = lam[N_STATES:]
        c_vals = None
        if qp.eliminated:
            # the correction's first step only (the linear loop; the profile's later steps are zero)
            c_vals = np.zeros(len(qp.c_cols_all))
            c_vals[: len(qp.c_cols)] = np.concatenate([-(u_prev[XA] + u_prev[XB]), -u_prev[ZA]])
        z = qp.unconstrained(lam, zero_D, c_vals)
        dU = qp.M @ z if qp.eliminated and qp.M is not None else z
        if c_vals is not None:
            dU = dU.copy()
            dU[qp.c_cols_all] += c_vals
        G[:, j] = dU[:N_AXES]
    return model.At + model.Bt @ G


def design_review(campaign: Campaign, preset: str | None = None, reference: Reference | None = None) -> dict:
    """Matrices, ranks and closed-loop eigenvalues for a campaign of any number of units
    (JSON-ready), of the MPC on ``reference``, or (None) of the QP the MPC would build
    (:func:`gravcomp.mpc.condensed.condense`, which depends on the rig, the units and the
    controller's settings, not on where the arm is: the same figures, without the kinematics, the
    keyframes, the controller's compiled kernels or a solver)."""
    if reference is None:
        lay, rig, settings = campaign.layout, campaign.rig, campaign.controller
        chosen = mpc_preset(campaign, preset)
        m = build_prediction(rig.delay_s, rig.period_s, settings.horizon_steps, lay)
        qp = condense(m.V, m.W, m.Z, margin_state_matrix(lay), lay, settings.horizon_steps,
                      np.diag(settings.state_weights(lay)), np.diag(settings.input_weights(lay)),
                      AxisArrays.of(rig, lay).brake_gain(rig.period_s), chosen == "tracking-priority",
                      hard_margins=True, eliminate=True)
    else:
        from gravcomp.mpc.controller import MPCController

        ctl = MPCController(campaign, reference, preset=preset)
        m, lay, qp, chosen = ctl.model, ctl.layout, ctl.condensed, ctl.preset
    ranks = controllability_ranks(m.delay_s, lay)
    first = lay.n_axes + 1
    paper = " (the paper prints 11)" if lay.n_units == 3 else ""
    eig = np.linalg.eigvals(closed_loop_matrix(qp, m, lay))
    eig = eig[np.argsort(-np.abs(eig))]
    return {
        "units": list(lay.units), "states": list(lay.state_names), "output_states": list(lay.balance_names),
        "preset": chosen, "nx": lay.n_states, "nu": lay.n_axes, "horizon": m.N, "period_s": m.period_s,
        "delay_s": m.delay_s,
        "A": _m(m.A), "B": _m(m.B), "Ad": _m(m.Ad), "Bd": _m(m.Bd), "disturbance_gain": _m(m.Gamma),
        "H": _m(qp.H), "qp_variables": int(qp.H.shape[0]), "qp_rows": int(qp.A.shape[0]),
        "controllability_rank": ranks,
        "closed_loop_eigenvalues": [{"re": float(e.real), "im": float(e.imag), "abs": float(abs(e))} for e in eig],
        "closed_loop_eigenvalues_abs_max": float(np.abs(eig).max()),
        "notes": (f"states {first}-{lay.n_states} ({', '.join(lay.balance_names)}, the balance states) are fixed "
                  f"combinations of states 1-{lay.n_axes} plus the f terms, so the extended system has rank "
                  f"{ranks['extended']}, not {lay.n_states}{paper}; their modes stay at 1 in the closed loop (they "
                  "are outputs)"),
    }
