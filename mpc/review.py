"""``gravcomp model``: a design review of the model and the MPC an engineer can read first."""

from __future__ import annotations

import numpy as np

from gravcomp.mpc.controller import MPCController
from gravcomp.mpc.model import controllability_ranks
from gravcomp.pipeline.campaign import Campaign
from gravcomp.pipeline.reference import Reference

REVIEW_SOLVER = "clarabel"
"""The solver the review's controller is set up with: it never solves, and Clarabel's setup loads
no compiled kernels (DAQP's two-sided rows do); the rows and variables are the same."""


def _m(a: np.ndarray) -> list:
    return np.round(np.asarray(a, dtype=float), 12).tolist()


def closed_loop_matrix(ctl: MPCController) -> np.ndarray:
    """(8n−4, 8n−4) ``λ_{k+1} = (Ã + B̃ G) λ_k`` of the unconstrained controller for n units
    ((20, 20) for three), disturbance and the tracking integrator held at zero; G maps λ to the
    first input increment."""
    lay = ctl.layout
    N_STATES, N_AXES = lay.n_states, lay.n_axes
    XA, XB, ZA = lay.xa, lay.xb, lay.za
    n = N_STATES + N_AXES
    G = np.zeros((N_AXES, n))
    zero_D = np.zeros(N_STATES * ctl.N)
    for j in range(n):
        lam = np.zeros(n)
        lam[j] = 1.0
        u_prev = lam[N_STATES:]
        c_vals = None
        if ctl.M is not None and ctl.A_eq is None:
            # the correction's first step only (the linear loop; the profile's later steps are zero)
            c_vals = np.zeros(len(ctl._c_cols_all))
            c_vals[: len(ctl._c_cols)] = np.concatenate([-(u_prev[XA] + u_prev[XB]), -u_prev[ZA]])
        z = ctl._unconstrained(lam, zero_D, c_vals)
        dU = ctl.M @ z if ctl.M is not None and ctl.A_eq is None else z
        if c_vals is not None:
            dU = dU.copy()
            dU[ctl._c_cols_all] += c_vals
        G[:, j] = dU[:N_AXES]
    return ctl.model.At + ctl.model.Bt @ G


def rest_reference(campaign: Campaign, samples: int) -> Reference:
    """The campaign's units at rest at the origin of frame A for ``samples`` periods: every matrix
    the review reports depends on the rig, the units and the controller's settings, not on where
    the arm is (``tests/test_mpc_model.py`` compares it with the whole reference's), so the review
    needs neither the URDF's kinematics nor the keyframes."""
    units = campaign.layout.units
    T = campaign.rig.period_s
    zeros = np.zeros((samples, len(units), 3))
    return Reference(t_s=T * np.arange(samples), q=np.zeros((samples, 0)), base=np.zeros((samples, 3)),
                     position=zeros, velocity=zeros.copy(), period_s=T, delay_s=campaign.rig.delay_s,
                     mode="rest", units=units)


def design_review(campaign: Campaign, preset: str | None = None, reference: Reference | None = None) -> dict:
    """Matrices, ranks and closed-loop eigenvalues for a campaign of any number of units
    (JSON-ready), of the MPC on ``reference`` (None: the units at rest, :func:`rest_reference`;
    the same figures, without the kinematics, the keyframes or the kernels' loading)."""
    if reference is None:
        ctl = MPCController(campaign, rest_reference(campaign, campaign.controller.horizon_steps + 2),
                            preset=preset, solver=REVIEW_SOLVER, warm_up=False)
    else:
        ctl = MPCController(campaign, reference, preset=preset)
    m = ctl.model
    lay = ctl.layout
    ranks = controllability_ranks(m.delay_s, lay)
    first = lay.n_axes + 1
    paper = " (the paper prints 11)" if lay.n_units == 3 else ""
    eig = np.linalg.eigvals(closed_loop_matrix(ctl))
    eig = eig[np.argsort(-np.abs(eig))]
    return {
        "units": list(lay.units), "states": list(lay.state_names), "output_states": list(lay.balance_names),
        "preset": ctl.preset, "nx": lay.n_states, "nu": lay.n_axes, "horizon": ctl.N, "period_s": m.period_s,
        "delay_s": m.delay_s,
        "A": _m(m.A), "B": _m(m.B), "Ad": _m(m.Ad), "Bd": _m(m.Bd), "disturbance_gain": _m(m.Gamma),
        "H": _m(ctl.H), "qp_variables": int(ctl.H.shape[0]), "qp_rows": int(ctl.A.shape[0]),
        "controllability_rank": ranks,
        "closed_loop_eigenvalues": [{"re": float(e.real), "im": float(e.imag), "abs": float(abs(e))} for e in eig],
        "closed_loop_eigenvalues_abs_max": float(np.abs(eig).max()),
        "notes": (f"states {first}-{lay.n_states} ({', '.join(lay.balance_names)}, the balance states) are fixed "
                  f"combinations of states 1-{lay.n_axes} plus the f terms, so the extended system has rank "
                  f"{ranks['extended']}, not {lay.n_states}{paper}; their modes stay at 1 in the closed loop (they "
                  "are outputs)"),
    }
