"""The state-extended MPC: ``command = controller.step(measurement)``.

Built once per campaign from the model (:mod:`gravcomp.mpc.model`), the reference and the rig limits;
each step only forms the state, the linear term ``g`` and the right-hand sides ``b``. Everything
is built from the reference's units (:class:`gravcomp.pipeline.axes.UnitLayout`): n units give
5n − 4 states, 3n inputs and 3n − 5 margins (for three units the paper's 11, 9 and ``a1, a2, b1,
b2``); the shapes below are the three units'.

Per step k (``λ = [x̃_k; ũ_{k−1}]``, ``D`` = the reference disturbance over the horizon; k is the
arm's progress along the reference, :attr:`gravcomp.mpc.interface.Measurement.progress`, and the
reference is read between samples where it falls between them):

1. **Fast path** — the unconstrained minimiser ``z* = −H⁻¹ g`` (one matrix–vector product with a
   precomputed inverse) is taken when it satisfies every constraint: it is then the QP's optimum.
   It is computed and checked with the step's QP data in one compiled call (:func:`_formulate`).
2. **QP** — otherwise DAQP or Clarabel (campaign setting) on the same H and A; if it is
   infeasible because the rig starts below the clearance, once more with the margin bounds
   funnelled up from the measured margins, and if no plan keeps the margins, once more with the
   margin rows softened (a slack on each at a high quadratic cost, :data:`SOFT_MARGIN_WEIGHT`:
   the margins held as closely as the limits allow; counted as margins dropped, the safety layer
   then holds them ≥ 0). Dropping the rows instead let the offsets drift from the plan: under a
   gain, delay and arm mismatch the rig fell 160 mm behind the plan's margins in a close
   approach and was stopped. If even that has no solution, the drives' limit rows cannot all be
   met with the tracking correction as fixed (its profile plus the feed-forward's change at a
   knot of the plan can ask a beam for more than its acceleration in one period): once more with
   the correction moved by the least departure from its profile that lets the limit rows be met
   (a QP in the offsets and the correction's increments, ``ΔU = M z + S e + c``, least ``‖e‖``),
   margins softened (counted as correction yielded): the correction gives way to the drives'
   limits and to nothing else. Each axis's own limit rows are feasible from wherever it is (the
   braking rows' invariance), so the fallback is left to solver failures.
3. **Fallback** — a solver status other than solved is never passed on: the step takes the
   previous plan shifted by one step (extended past its end by the feed-forward with the offsets
   held), clipped to the travel, increment and acceleration limits, and counts it.
4. **Safety layer** — independent of the optimiser, a command whose margins at the time it takes
   effect (k + delay) would be negative is corrected before it leaves (winch offsets moved, the
   units' global x unchanged), and the event is counted.
5. **Stop guard** — where a command would make the supervisor stop the rig (its bound on the
   margins through a stop, judged at k + delay on the commanded positions plus the input bias and
   their speeds), the axes of the failing margins brake instead, when that leaves the higher bound,
   no instantaneous margin lower, and no unit more than 10 mm from its reference and further than
   it already is (:mod:`gravcomp.mpc.guard`); counted as guard-braked. The next step's correction
   starts from the command sent.

Constraints over the horizon: inputs within travel, input increments within ``speed · T``, their
changes within ``accel · T²``, both less :data:`DRIVE_RESERVE` (so the drives never saturate on a
planned move, whatever the model does not know), braking rows
(``u + v v_max / a_b`` within travel, ``a_b`` :data:`~gravcomp.pipeline.axes.BRAKE_ACCEL_SHARE`
(95 %) of the axis's acceleration: an invariant set,
so no axis runs into a stop it cannot brake for beyond the horizon), and the four margins of the
predicted states ≥ ``clearance_m`` plus what a protective stop there would take from them
(:func:`gravcomp.mpc.safety.braking_allowance`, so the supervisor need not stop a rig the MPC holds at
its clearance; f from the reference), lowered to what the reference allows
where the reference itself leaves less, and funnelled up from the measured margins where the rig
starts below the clearance (both reported as relaxed).

Presets:

- ``tracking-priority`` (default): each unit's commanded global x ``xa_i + xb_i`` and slider z
  ``za_i`` are the feed-forward ``u_P`` plus a tracking correction, as equalities eliminated from
  the QP: the variables are the winch-offset increments alone (``ΔU = M z + c``), with Table 3's
  weights on states 7–11 and R on the offsets. The controller is offset-free
  (:mod:`gravcomp.mpc.estimator`): the state is formed from the measured positions less each
  axis's estimated input bias ``b̂`` (the nominal state the model predicts from), the bias is
  added to every predicted margin (``C δ``, δ the bias in state space, held over the horizon), and
  the correction heads for ``x_P[k + D] − u_P[k] − δ + deviation`` (the feed-forward's first-order
  lead against the rig's pure delay, the bias, and where the measured arm is off its reference,
  :mod:`gravcomp.mpc.arm`) along an acceleration-limited profile over the whole horizon
  (:func:`correction_profile`, ``c`` holds its increments step by step). The increments are sent
  over the gain each axis shows (:class:`gravcomp.mpc.estimator.ResponseEstimate`), within what the
  drives can follow; a rig later than the model by e periods (learnt by the same estimate) is
  controlled e periods ahead: the reference read at the arm's progress plus e, the state formed
  from the measured positions plus the commands still in flight.
- ``paper``: Table 3's Q and R on the full nine-input problem, margins as hard constraints.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numba import njit

from gravcomp.mpc.compiled import margin_terms, state_pair
from gravcomp.mpc.compiled import state as sample_state
from gravcomp.mpc.condensed import condense, mpc_preset
from gravcomp.mpc.estimator import Estimator, ResponseEstimate
from gravcomp.mpc.guard import StopGuard
from gravcomp.mpc.interface import Command, ControllerDescription, Measurement, StepInfo, clip, rate_limited
from gravcomp.mpc.model import Prediction, build_prediction, margin_state_matrix, reference_disturbance
from gravcomp.mpc.safety import BEST_BACKOFF_M, SafetyLayer, braking_allowance
from gravcomp.pipeline.axes import AxisArrays, tracked
from gravcomp.pipeline.campaign import Campaign
from gravcomp.pipeline.collision import pair_boundaries
from gravcomp.pipeline.errors import InputError
from gravcomp.pipeline.qp import ParametricQP, Solution
from gravcomp.pipeline.reference import Reference

YIELD_OFFSET_REGULARISATION = 1e-6
"""The offsets' weight against the correction's departures (1) in the least-departure QP of a
yielding correction [-]: only there to make its Hessian positive definite."""

SOFT_MARGIN_WEIGHT = 1e4
"""The softened margin rows' slack costs this times the largest diagonal entry of the QP's H, per
m² [-] (the last resort when no plan keeps the margins: 1 mm of shortfall then weighs as 10 mm of
the costliest variable's move, so the QP gives up tracking cost before margin)."""

FAST_PATH_TOL = 1e-9
"""A constraint row counts as satisfied by the unconstrained minimiser within this [m]."""


TRACKING_STEP_LIMIT_M = 2e-4
"""The tracking correction changes by at most this per period [m] (20 mm/s): µm errors are corrected
at once, a large deviation (after a fallback, a fault) more slowly. The correction starts each step
from the last command actually sent, so it cannot wind up."""

DRIVE_RESERVE = 0.01
"""Share of each axis's speed and acceleration limits the MPC leaves to the drives [-]: its QP's
increment and acceleration rows (and its fallback) use the rest. What the model does not know acts
on top of the commands (a gain within the gain estimate's deadband, GAIN_DEADBAND = 0.5 %, the
learnt gain's own error), and a drive asked for its full limit by a command a gain above 1
magnifies saturates, trails and overshoots when it catches up: in one nominal-box run a winch ran
70 mm past its command and its unit's global x trailed the arm by 99 mm. Twice the deadband; 3 %
left the QP too little to follow the plan's offsets (whose rate changes at their knots ask for
more than the limit in one period) and three of eight nominal-box runs were stopped. The commands
sent are rate-limited to the drives' full limits (over the gain each axis shows)."""

CORRECTION_ACCEL_SHARE = 0.2
"""Share of the beam's (global x) and the slider's (z) acceleration limit the tracking correction
may use [-]: its rate changes by at most this times ``a T²`` per period, the rest is left to the
reference and the offsets."""


@njit(cache=True)
def correction_profile(position: np.ndarray, rate: np.ndarray, target: np.ndarray, rate_max: float,
                       accel: np.ndarray, steps: int) -> np.ndarray:
    """(steps, m) the per-period increments [m] of a correction at ``position`` (m,) [m], last moved
    by ``rate`` (m,) [m/period], heading for ``target`` (m,) [m]: each increment within
    ``±rate_max`` and within ``±accel`` (m,) [m/period²] of the one before, and no faster than
    lets it brake to rest at the target (:func:`gravcomp.mpc.interface.braking_speed`, per period).

    The tracking correction follows this profile over the whole horizon, so the QP's acceleration
    rows see a correction that ramps up and down within its share of the limits rather than one
    that steps and stops (which an offset's acceleration row could not absorb). Compiled (numba):
    a recursion over the horizon, element by element, by the same sums as
    ``braking_speed(gap, accel)`` at a period of 1 and ``clip``.
    """
    m = position.shape[0]
    out = np.empty((steps, m))
    for j in range(m):
        p, r, a = position[j], rate[j], accel[j]
        quarter_a2, two_a, half_a = 0.25 * (a * a), 2.0 * a, 0.5 * a
        for i in range(steps):
            gap = target[j] - p
            speed = min(rate_max, math.sqrt(quarter_a2 + two_a * abs(gap)) - half_a)
            wanted = speed if gap > 0.0 else (-speed if gap < 0.0 else 0.0)
            r = min(max(wanted, r - a), r + a)
            p += r
            out[i, j] = r
    return out


class Formulation(NamedTuple):
    """One step's QP ``min ½ zᵀ H z + gᵀ z  s.t.  A z ≤ b (, A_eq z = b_eq)`` and its inputs (a
    named tuple: immutable as a frozen dataclass, built every step in a third of its time).

    ``k``: sample (the whole part of the arm's progress; ``w`` the fraction of the way to the next
    sample the reference rows are read at); ``uP``: the feed-forward over the horizon (N, 9);
    ``lam``: λ (20,) of the nominal state (the measured positions less the input bias);
    ``delta``: the bias in state space (11,), added to every predicted margin; ``D``:
    disturbance over the horizon (11N,); ``fb``: tracking correction after this step's update (6,,
    ``[X1, Z1, X3, …]``) and ``fb_rate`` its change this step; ``c_vals``: the eliminated
    equalities' terms, the correction's increments over the horizon (6N,, step by step ``[X…,
    Z…]``; tracking-priority) or None; ``b_full``: (with c_vals) b of every row before c's
    elimination; ``u_t_prev``: ũ_{k−1} (9,); ``relaxed``: a margin bound is below
    the clearance (the reference allows less, or the rig starts below it); ``estimated``: some axes
    did not report and the controller's estimate stands in for them; ``z_free``: (with the fast
    path) the unconstrained minimiser ``−H⁻¹ g`` (:meth:`MPCController._unconstrained`'s sums) and
    ``free_feasible`` whether it meets every row ``A z ≤ b`` within :data:`FAST_PATH_TOL` (it is
    then the QP's optimum).
    """

    k: int
    w: float
    uP: np.ndarray
    lam: np.ndarray
    delta: np.ndarray
    D: np.ndarray
    fb: np.ndarray
    fb_rate: np.ndarray
    c_vals: np.ndarray | None
    g: np.ndarray
    b: np.ndarray
    b_eq: np.ndarray | None
    u_t_prev: np.ndarray
    relaxed: bool = False
    estimated: bool = False
    b_full: np.ndarray | None = None
    z_free: np.ndarray | None = None
    free_feasible: bool = False


@njit(cache=True)
def _rows(a: np.ndarray, k: int, w: float, start: int, n: int) -> np.ndarray:
    """(n, m) ``a[k + start : k + start + n]`` of ``a`` (K, m) read ``w`` (in [0, 1)) of the way to
    the next rows: the reference at a fractional sample (the arm's progress,
    :mod:`gravcomp.mpc.arm`), ``row + w (next − row)``. Rows before the first are the first; a new
    array (compiled, numba)."""
    lo = max(k + start, 0)
    if lo + n + (w != 0.0) > a.shape[0]:
        raise IndexError("the rows read run past the end of the reference")
    out = a[lo:lo + n].copy()
    if w != 0.0:
        for i in range(n):
            for j in range(a.shape[1]):
                out[i, j] = out[i, j] + w * (a[lo + i + 1, j] - out[i, j])
    return out


@njit(cache=True)
def _limit_rhs(out: np.ndarray, u_max: np.ndarray, u_min: np.ndarray, uP: np.ndarray, du_P: np.ndarray,
               ddu_P: np.ndarray, k: int, w: float, u_t_prev: np.ndarray, du_prev: np.ndarray, du_max: np.ndarray,
               ddu_max: np.ndarray, brake_gain: np.ndarray) -> None:
    """The right-hand sides of the limit rows of ``A_full ΔU ≤ b`` (compiled, numba), written into
    ``out[: 8 N 3n]`` in the rows' order: travel up and down (``u_max − u_P − ũ_{k−1}``, ``−(u_min −
    u_P) + ũ_{k−1}``), the increments (``Δu_max ∓ Δu_P``), their changes (``Δ²u_max ∓ Δ²u_P``,
    the first row's ``Δ²u_P`` taken as ``Δu_P,k − clip(Δu_{k−1}, ±Δu_max)``: the last step as the
    drives could take it, since a safety correction may have jumped) and braking (travel ∓ ``g
    Δu_P``); step by step, axis by axis. ``uP`` (N, 3n) the feed-forward over the horizon,
    ``du_P`` and ``ddu_P`` (K, 3n) its first and second differences, read at sample k + w
    (:func:`_rows`'s sums)."""
    N, na = uP.shape
    size = N * na
    du, ddu = _rows(du_P, k, w, 0, N), _rows(ddu_P, k, w, 0, N)
    for i in range(N):
        for a in range(na):
            r = i * na + a
            duP, jerk = du[i, a], ddu[i, a]
            if i == 0:
                jerk = duP - min(max(du_prev[a], -du_max[a]), du_max[a])
            upper = u_max[a] - uP[i, a] - u_t_prev[a]
            lower = -(u_min[a] - uP[i, a]) + u_t_prev[a]
            out[r] = upper
            out[size + r] = lower
            out[2 * size + r] = du_max[a] - duP
            out[3 * size + r] = du_max[a] + duP
            out[4 * size + r] = ddu_max[a] - jerk
            out[5 * size + r] = ddu_max[a] + jerk
            gain_duP = brake_gain[a] * duP
            out[6 * size + r] = upper - gain_duP
            out[7 * size + r] = lower + gain_duP


@njit(cache=True)
def _formulate(k: int, w: float, N: int, x_true: np.ndarray, x: np.ndarray, u_prev: np.ndarray,
               fb_rate_prev: np.ndarray, has_dev: bool, dev: np.ndarray, at: int, arm: float, target: np.ndarray,
               u_P: np.ndarray, x_P: np.ndarray, d: np.ndarray, lead_error: np.ndarray, clearance: np.ndarray,
               r_margin: np.ndarray, du_P: np.ndarray, ddu_P: np.ndarray, u_max: np.ndarray, u_min: np.ndarray,
               du_prev: np.ndarray, du_max: np.ndarray, ddu_max: np.ndarray, brake_gain: np.ndarray,
               CM_V: np.ndarray, CM_Z: np.ndarray, margin_delta: np.ndarray, g_lam: np.ndarray, g_D: np.ndarray,
               g_c: np.ndarray, c_ptr: np.ndarray, c_col: np.ndarray, c_val: np.ndarray, keep: np.ndarray,
               accel: np.ndarray, XA: np.ndarray, XB: np.ndarray, ZA: np.ndarray, n_rows: int, tracking: bool,
               eliminate: bool, hard_margins: bool, fast: bool, K_lam: np.ndarray, K_D: np.ndarray,
               K_c: np.ndarray, a_ptr: np.ndarray, a_col: np.ndarray, a_val: np.ndarray, tol: float):
    """One step's QP data and its unconstrained minimiser: :meth:`MPCController.formulate`'s sums
    in one compiled call (numba; each call of a kernel costs its arguments and results, about
    0.06 µs and 0.35 µs each). The reference is read at sample ``k + w`` (:func:`_rows`); the
    state ``x_true`` (5n−4,) and the nominal ``x`` come from
    :func:`gravcomp.mpc.compiled.state_pair`.

    ``has_dev``: the arm is measured off its reference by ``dev`` (2n,) ``[X1, Z1, …]`` [m] at
    sample ``at`` while its progress is ``arm`` [samples] (the correction's target moves by
    ``dev + x_P[at] − x_P(arm)``); ``target`` (N, 3n−5) [m] the margins' lower bounds, or
    (0, 3n−5) for the clearance's rows; ``c_ptr, c_col, c_val``: the rows ``keep`` of
    ``A_full[:, c_cols]`` in CSR (``b = (b_full − A_c c)[keep]``); ``accel`` (2n,) the
    correction's acceleration share [m/period²]; ``n_rows``: the rows of ``A_full``;
    ``tracking``: the tracking-priority correction (else ``fb_rate`` is zero and ``c`` empty);
    ``eliminate``: c eliminated from the QP (b and g carry it; else b is b_full, c left for the
    equalities); ``fast``: also the unconstrained minimiser ``z* = K_λ λ + K_D D (+ K_c c)``
    and whether ``A z* ≤ b + tol`` (A in CSR: ``a_ptr, a_col, a_val``), else z* empty.

    Returns ``(delta, lam, D, uP, u_t_prev, fb, fb_rate, c, b_full, b, g, z_free, free_feasible)``
    in the shapes of :class:`Formulation`'s fields (c (2nN,) step by step ``[X…, Z…]``, or
    empty)."""
    na, nu = u_P.shape[1], XA.shape[0]
    nt = 2 * nu
    delta = x_true - x
    u_t_prev = u_prev - _rows(u_P, k, w, -1, 1)[0]
    uP = _rows(u_P, k, w, 0, N)
    x_now = _rows(x_P, k, w, 0, 1)[0]
    ns = x.shape[0]
    lam = np.empty(ns + na)
    lam[:ns] = x - x_now
    lam[ns:] = u_t_prev
    D = _rows(d, k, w, 0, N).ravel()
    fb = np.empty(nt)
    fb_rate = np.zeros(nt)
    c = np.empty(nt * N if tracking else 0)
    if tracking:
        # the correction starts from where the last command was relative to the feed-forward and
        # heads for the lead less the bias (and the arm as measured) along correction_profile
        last = np.empty(nt)
        for u in range(nu):
            last[2 * u] = u_t_prev[XA[u]] + u_t_prev[XB[u]]
            last[2 * u + 1] = u_t_prev[ZA[u]]
        wanted = _rows(lead_error, k, w, 0, 1)[0] - delta[:nt]
        if has_dev:
            x_arm = _rows(x_P, int(arm), arm - int(arm), 0, 1)[0]
            for j in range(nt):
                wanted[j] = ((wanted[j] + dev[j]) + x_P[at, j]) - x_arm[j]
        rates = correction_profile(last, fb_rate_prev, wanted, TRACKING_STEP_LIMIT_M, accel, N)
        for j in range(nt):
            fb_rate[j] = rates[0, j]
            fb[j] = last[j] + fb_rate[j]
        for i in range(N):
            for u in range(nu):
                c[nt * i + u] = rates[i, 2 * u]
                c[nt * i + nu + u] = rates[i, 2 * u + 1]
    b_full = np.empty(n_rows)
    _limit_rhs(b_full, u_max, u_min, uP, du_P, ddu_P, k, w, u_t_prev, du_prev, du_max, ddu_max, brake_gain)
    if hard_margins:
        low = _rows(clearance, k, w, 1, N) if target.shape[0] == 0 else target
        m = (_rows(r_margin, k, w, 1, N) - low).ravel()
        m += CM_V @ lam
        m += CM_Z @ D
        m += margin_delta @ delta
        b_full[8 * N * na:] = m
    if eliminate:
        b = np.empty(keep.shape[0])
        for r in range(keep.shape[0]):
            s = 0.0
            for p in range(c_ptr[r], c_ptr[r + 1]):
                s += c_val[p] * c[c_col[p]]
            b[r] = b_full[keep[r]] - s
        g = (g_lam @ lam + g_D @ D) + g_c @ c
    else:
        b = b_full
        g = g_lam @ lam + g_D @ D
    z_free = np.empty(0)
    free_feasible = False
    if fast:
        z_free = K_lam @ lam + K_D @ D
        if eliminate:
            z_free += K_c @ c
        free_feasible = True
        for r in range(a_ptr.shape[0] - 1):
            s = 0.0
            for p in range(a_ptr[r], a_ptr[r + 1]):
                s += a_val[p] * z_free[a_col[p]]
            if s > b[r] + tol:
                free_feasible = False
                break
    return delta, lam, D, uP, u_t_prev, fb, fb_rate, c, b_full, b, g, z_free, free_feasible


@njit(cache=True)
def _offsets_plan(z: np.ndarray, c: np.ndarray, u_t_prev: np.ndarray, uP: np.ndarray, XA: np.ndarray,
                  XB: np.ndarray, ZA: np.ndarray) -> np.ndarray:
    """(N, 3n) :meth:`MPCController.plan_of` with the tracking equalities eliminated (compiled,
    numba): step j's increments ``ΔU = M z + c``, each winch's ``z_{j,i}``, its beam's ``c_{x,j,i}
    − z_{j,i}`` (the unit's global x moves by c), its slider's ``c_{z,j,i}``; the commands ``u_P +
    ũ_{k−1} + Σ ΔU`` (the same sums as ``M @ z``, whose rows each hold one ±1)."""
    N, na = uP.shape
    nu = XA.shape[0]
    out = np.empty((N, na))
    dU = np.zeros(na)
    moved = np.zeros(na)     # Σ ΔU so far (a cumulative sum, then added to ũ_{k−1}: numpy's order)
    for j in range(N):
        for i in range(nu):
            zi = z[nu * j + i]
            dU[XB[i]] = zi
            dU[XA[i]] = -zi + c[2 * nu * j + i]
            dU[ZA[i]] = 0.0 + c[2 * nu * j + nu + i]
        for a in range(na):
            moved[a] = dU[a] if j == 0 else moved[a] + dU[a]
            out[j, a] = (u_t_prev[a] + moved[a]) + uP[j, a]
    return out


@njit(cache=True)
def _command_sent(sent_prev: np.ndarray, sent_dprev: np.ndarray, increment: np.ndarray, gain: np.ndarray,
                  du_max: np.ndarray, ddu_max: np.ndarray, centre: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(3n,) the command to send [m] for the wanted ``increment`` (3n,) [m] on axes of the learnt
    ``gain`` (compiled, numba): the last sent plus the increment over the gain (``Δc = Δu / ĝ``,
    :mod:`gravcomp.mpc.estimator`), rate-limited to the drives' speed ``du_max`` and acceleration
    ``ddu_max`` over the gain (:func:`~gravcomp.mpc.interface.rate_limited`), within the travel
    over the gain where that is below 1 (``centre ± half / min(g, 1)``)."""
    out = np.empty(sent_prev.shape[0])
    for j in range(out.shape[0]):
        g = gain[j]
        d, dd = du_max[j] / g, ddu_max[j] / g
        step = min(max((sent_prev[j] + increment[j] / g) - sent_prev[j], sent_dprev[j] - dd), sent_dprev[j] + dd)
        sent = sent_prev[j] + min(max(step, -d), d)
        reach = 1.0 / min(g, 1.0)
        out[j] = min(max(sent, centre[j] - reach * half[j]), centre[j] + reach * half[j])
    return out


def _csr(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ptr, col, val)`` of A (m, n): row r's entries that are not zero are ``val[ptr[r] :
    ptr[r + 1]]`` in the columns ``col[…]`` (the compressed rows :func:`_formulate` reads)."""
    rows, cols = np.nonzero(A)
    return np.searchsorted(rows, np.arange(A.shape[0] + 1)).astype(np.int64), cols.astype(np.int64), A[rows, cols]


class MPCController:
    """The state-extended MPC for one campaign and its reference.

    Args:
        campaign: settings (rig, controller). reference: the reference to track.
        preset: override of ``campaign.controller.preset``.
        q_diag, r_diag: overrides of the weights (5n−4,) and (3n,) for the reference's n units
            (11 and 9 for three).
        solver: override of ``campaign.controller.solver``.
        fast_path: take the unconstrained minimiser when it satisfies every constraint.
        eliminate: (tracking-priority) eliminate the tracking equalities, leaving the offsets as
            the only variables; False hands the full nine-input QP with its equalities to the
            solver (the benchmark's baseline; same optimum).
        hard_margins: keep the margins as QP constraints (False: the paper's formulation, where
            only the balance weights act on collision avoidance).
        safety_layer: correct commands that would collide (False only to study the optimiser alone).
        stop_guard: brake instead of sending a command after which the supervisor would have to stop
            the rig (:mod:`gravcomp.mpc.guard`; False to study the controller without it).
        warm_up: load the compiled kernels now, so that the first step is timed as every other
            (False: at the first step; the design review, which never steps, saves their loading).
    """

    def __init__(self, campaign: Campaign, reference: Reference, preset: str | None = None,
                 q_diag: np.ndarray | None = None, r_diag: np.ndarray | None = None,
                 solver: str | None = None, fast_path: bool = True, eliminate: bool = True,
                 hard_margins: bool = True, safety_layer: bool = True, stop_guard: bool = True,
                 warm_up: bool = True) -> None:
        self.safety_layer = safety_layer
        self.fast_path = fast_path
        self.eliminate = eliminate
        self.hard_margins = hard_margins
        rig, settings = campaign.rig, campaign.controller
        self.preset = mpc_preset(campaign, preset)
        self.solver_name = solver or settings.solver
        self.rig = rig
        self.T = rig.period_s
        self.delay_steps = rig.delay_steps
        self.N = N = settings.horizon_steps
        self.gain = settings.tracking_gain
        self.layout = lay = reference.layout
        self.XA, self.XB, self.ZA = lay.xa, lay.xb, lay.za
        self.n_axes, self.n_units = lay.n_axes, lay.n_units
        pairs = np.array(lay.balance_pairs(), dtype=int).reshape(-1, 2)
        self._balance_i, self._balance_j = pairs[:, 0], pairs[:, 1]    # balance b = margin i − margin j
        XA, XB, *terms = margin_terms(lay)
        self._state_terms = (XA, XB, self.ZA, *terms, self._balance_i, self._balance_j)   # state_pair's after f
        self.model: Prediction = build_prediction(rig.delay_s, rig.period_s, N, lay)
        self.C_margin = margin_state_matrix(lay)
        q = settings.state_weights(lay) if q_diag is None else np.asarray(q_diag, dtype=float)
        r = settings.input_weights(lay) if r_diag is None else np.asarray(r_diag, dtype=float)
        if q.shape != (lay.n_states,) or r.shape != (lay.n_axes,):
            raise InputError(campaign.path, "controller.q_diag, controller.r_diag",
                             f"{lay.n_states} state and {lay.n_axes} input weights, got {q.size} and {r.size}")
        Q, R = np.diag(q), np.diag(r)
        self.stop_lag_s = campaign.supervisor.delay_max_s
        self.start_offsets_m = None if reference.offsets is None else reference.offsets[0].copy()
        self._prepare_reference(reference, rig, settings)
        self._prepare_qp(Q, R)
        self.safety = SafetyLayer(rig, self.f, self.delay_steps, layout=lay, warm_up=warm_up)
        self.guard = (StopGuard(rig, campaign.supervisor, self.f, lay, DRIVE_RESERVE, campaign.plant.noise_std_m,
                                campaign.plant.encoder_resolution_m) if stop_guard else None)
        self.reset(self.u_P[0])
        if warm_up:
            self._warm_up()

    def _warm_up(self) -> None:
        """Load the compiled kernels (numba: from ``__pycache__``, or compiled the first time) with
        the types the steps will call them with, so the first step is timed as every other (loading
        them there took 0.2 s, a step-time overrun in every report). Runs the pure parts of a step
        on the rig at rest at ``u_prev``: no controller state changes."""
        nu, T = self.n_units, self.T
        rest = Measurement(k=0, t_s=0.0, positions_m=self.u_prev.copy(), deviation_m=np.zeros((nu, 2)), progress=0.5)
        f = self.formulate(rest)
        command = self.plan_of(f, self._unconstrained(f.lam, f.D, f.c_vals))[0]
        self.safety.correct(command, 0, self.u_prev, self.du_prev, StepInfo(), self.estimator.bias)
        if self.guard is not None:
            self.guard.guard(0, command, self.u_prev, self.du_prev, 0.0, self.x_P[0, :2 * nu], self.x_P[0, :2 * nu])
        one = np.ones(self.n_axes)
        _command_sent(self.sent_prev, self.sent_dprev, self.du_prev, one, self.drive_du_max, self.drive_ddu_max,
                      self._centre, self._half)
        self.estimator.warm_up()
        if self.response is not None:   # a throwaway estimate: the controller's own learns nothing here
            ResponseEstimate(self.delay_steps, T, self.u_prev, self.drive_du_max / T).observe(self.u_prev)

    # ------------------------------------------------------------------ set-up

    def _prepare_reference(self, reference: Reference, rig, settings) -> None:
        """Per-sample arrays over the whole campaign (padded by the horizon).

        ``tracking-priority`` takes the reference's planned offsets (states 7–9, their feed-forward)
        and the plan's balance (states 10–11: s10, s11 along the planned positions, so that
        ``E + F = 0``); ``paper`` keeps Table 3's zero references for states 7–11."""
        if self.preset == "paper":
            reference = reference.without_offsets()
        lay = self.layout
        na, nu = lay.n_axes, lay.n_units
        K = reference.samples
        pad = self.N + self.delay_steps + 1
        idx = np.minimum(np.arange(K + pad), K - 1)
        self.K = K
        x_P, u_P, xd_P = reference.x_P, reference.u_P, reference.xd_P
        xc = reference.position[:, :, 0]
        f = pair_boundaries(reference.position[:, :, 2], reference.velocity[:, :, 2], rig)   # (K, n−1)
        self.f = f[idx]
        f_rate = np.gradient(f, self.T, axis=0)
        # the margins along x_P (C x_P − P f; margin = this + C x̃): the plan's, or the zero-offset
        # gaps without one; margin m is the gap of its pair plus G[m] · xb
        pair, G = lay.margin_offset_maps()
        self._pair = np.asarray(pair, dtype=int)
        gap = lay.gaps(xc, f)
        r_margin = gap[:, pair] + reference.planned_offsets @ G.T
        self.planned = reference.offsets is not None
        if self.planned:   # the balance states referenced to the plan's (s10 = a1 − a2, s11 = b1 − b2 for three)
            v = reference.velocity[:, :, 0]
            gap_rate = np.diff(v, axis=1) - f_rate
            r_rate = gap_rate[:, pair] + xd_P[:, 2 * nu:na] @ G.T
            for b, (i, j) in enumerate(lay.balance_pairs()):
                x_P[:, na + b] = r_margin[:, i] - r_margin[:, j]
                xd_P[:, na + b] = r_rate[:, i] - r_rate[:, j]
        w = reference_disturbance(xd_P, f_rate, lay)
        self.x_P = x_P[idx]
        self.u_P = u_P[idx]
        # the first-order lead u_P = x + τ ẋ against the rig's pure delay: the units' x and z commanded
        # at k reach the rig at k + D, where the reference is x_P[k + D] (a few µm on the default arm)
        ahead = np.minimum(np.arange(K + pad) + self.delay_steps, K - 1)
        self.lead_error = x_P[ahead, : 2 * nu] - tracked(self.u_P)
        self.du_P = np.vstack([np.zeros((1, na)), np.diff(self.u_P, axis=0)])
        self.d = (w @ self.model.Gamma.T)[idx]                     # (K+pad, 5n−4) d_k = Γ (E + F)_k
        self.r_margin = r_margin[idx]
        clearance_m = settings.clearance_m
        best = lay.best_margin(xc, f, rig.slider_travel_m)[idx]
        # the clearance plus what a protective stop would take from each margin (mpc.supervisor)
        allow = braking_allowance(xc, rig, self.stop_lag_s)[:, pair][idx]
        target = np.minimum(clearance_m + allow, (best - BEST_BACKOFF_M)[:, None])
        self.relaxed = target.min(axis=1) < clearance_m
        self.clearance = target
        if self.planned:   # the plan's margins less plan_backoff_m, where it holds more than the clearance
            self.clearance = np.maximum(self.clearance, self.r_margin - settings.plan_backoff_m)
        steps = np.arange(1, self.N + 1) * self.T
        self._recovery = 0.25 * rig.winch.accel_max_m_s2 * steps**2
        lim = AxisArrays.of(rig, lay)
        self.u_min, self.u_max = lim.lower, lim.upper
        # the drives' limits, and the share of them the MPC plans with (DRIVE_RESERVE)
        self.drive_du_max = lim.speed * self.T
        self.drive_ddu_max = lim.accel * self.T**2
        self.du_max = (1.0 - DRIVE_RESERVE) * self.drive_du_max
        self.ddu_max = (1.0 - DRIVE_RESERVE) * self.drive_ddu_max
        self._centre, self._half = 0.5 * (lim.upper + lim.lower), 0.5 * (lim.upper - lim.lower)
        accel = np.empty(2 * nu)                   # the correction's share, [X1, Z1, X3, …] [m/period²]
        accel[0::2] = CORRECTION_ACCEL_SHARE * rig.beam.accel_max_m_s2 * self.T**2
        accel[1::2] = CORRECTION_ACCEL_SHARE * rig.slider.accel_max_m_s2 * self.T**2
        self._correction_accel = accel
        self.brake_gain = lim.brake_gain(self.T)   # v_max / (a_b T) [-]
        # second differences of u_P over the horizon (the i = 0 row uses the last command's step)
        self.ddu_P = np.vstack([np.zeros((1, na)), np.diff(self.du_P, axis=0)])

    def _prepare_qp(self, Q: np.ndarray, R: np.ndarray) -> None:
        """H, A, the gains of g and of b: everything that does not change per step
        (:func:`gravcomp.mpc.condensed.condense`; the controller keeps its fields under the names
        its step reads), the solvers set up on them."""
        m, N, nu = self.model, self.N, self.n_units
        cq = self.condensed = condense(m.V, m.W, m.Z, self.C_margin, self.layout, N, Q, R, self.brake_gain,
                                       self.preset == "tracking-priority", self.hard_margins, self.eliminate)
        self.H, self.A, self.A_eq, self.A_full, self.M = cq.H, cq.A, cq.A_eq, cq.A_full, cq.M
        self._keep, self._A_c, self._eliminated = cq.keep, cq.A_c, cq.eliminated
        self._c_cols, self._c_cols_all = cq.c_cols, cq.c_cols_all
        self._g_lam, self._g_D, self._g_c = cq.g_lam, cq.g_D, cq.g_c
        # without elimination g_c, A_c and the condensed K_c have no columns (no correction in the
        # variables); K_c here is None then (_unconstrained), and _formulate takes the condensed one
        self.K_lam, self.K_D, self.K_c = cq.K_lam, cq.K_D, (cq.K_c if cq.eliminated else None)
        self._CM_V, self._CM_Z, self._margin_delta = cq.CM_V, cq.CM_Z, cq.margin_delta
        if self.A_eq is not None:
            self.fast_path = False
        # what _formulate takes: the kept rows, and their dependence on the eliminated correction
        # (A_full[:, c_cols][keep], in CSR: 1 to 2 in 10 of its entries are not zero)
        self._keep_rows = np.flatnonzero(self._keep)
        self._c_csr = _csr(self._A_c[self._keep])
        self._A_csr = _csr(self.A)
        self._no_target = np.zeros((0, self.layout.n_margins))        # _formulate: the clearance's rows
        self._no_deviation = np.zeros(2 * nu)                          # _formulate: the arm on its reference
        self.qp = ParametricQP(self.H, self.A, self.A_eq, solver=self.solver_name)
        n_margin = self.layout.n_margins * N if self.hard_margins else 0
        self._n_margin_rows = n_margin
        # the last resort before the fallback: the margin rows softened, a slack s ≥ 0 on each at
        # the quadratic cost SOFT_MARGIN_WEIGHT · max diag H per m² (the QP holds the margins as
        # closely as the limits allow; the safety layer keeps them ≥ 0)
        self.qp_soft: ParametricQP | None = None
        if n_margin:
            n = self.H.shape[0]
            lim_rows = self.A.shape[0] - n_margin
            H_soft = np.zeros((n + n_margin, n + n_margin))
            H_soft[:n, :n] = self.H
            H_soft[n:, n:] = SOFT_MARGIN_WEIGHT * float(np.max(np.diag(self.H))) * np.eye(n_margin)
            A_soft = np.zeros((self.A.shape[0] + n_margin, n + n_margin))
            A_soft[: self.A.shape[0], :n] = self.A
            A_soft[lim_rows: self.A.shape[0], n:] = -np.eye(n_margin)
            A_soft[self.A.shape[0]:, n:] = -np.eye(n_margin)
            A_eq_soft = None if self.A_eq is None else np.hstack([self.A_eq, np.zeros((self.A_eq.shape[0], n_margin))])
            self.qp_soft = ParametricQP(H_soft, A_soft, A_eq_soft, solver=self.solver_name)
        self.qp_yield: ParametricQP | None = None
        if n_margin and self.M is not None and self.A_eq is None:
            self._prepare_yield(self.A_full, n_margin)
        self._solver_fault: Callable[[float], bool] | None = None

    def _prepare_yield(self, A_full: np.ndarray, n_margin: int) -> None:
        """The least departure of the tracking correction from its profile that the drives' limit
        rows allow: ``min ½ ‖e‖² + ½ ε ‖z‖²`` over ``y = [z; e]`` subject to the limit rows of
        ``ΔU = P y + c``, ``P = [M S]`` (S puts e where c goes, so the slider rows depend on e);
        ε = :data:`YIELD_OFFSET_REGULARISATION` keeps the Hessian positive definite. The offsets
        are free here: the softened QP then chooses them for the corrected correction."""
        assert self.M is not None
        nz, ne = self.M.shape[1], len(self._c_cols_all)
        S = np.zeros((self.M.shape[0], ne))
        S[self._c_cols_all, np.arange(ne)] = 1.0
        limits = A_full.shape[0] - n_margin
        H = np.diag(np.concatenate([np.full(nz, YIELD_OFFSET_REGULARISATION), np.ones(ne)]))
        self._yield_rows = limits
        self.qp_yield = ParametricQP(H, A_full[:limits] @ np.hstack([self.M, S]), None, solver=self.solver_name)

    def _yielded(self, f: Formulation) -> tuple[Formulation, np.ndarray] | None:
        """The step ``f`` with its correction's increments ``c`` moved by the least departure e
        the limit rows allow (:meth:`_prepare_yield`), and e (6N,) in c's order; None when the
        limit rows cannot be met whatever the correction."""
        assert self.qp_yield is not None and f.c_vals is not None and f.b_full is not None
        nz = self.H.shape[0]
        b_lim = (f.b_full - self._A_c @ f.c_vals)[: self._yield_rows]
        res = self.qp_yield.solve(np.zeros(nz + len(f.c_vals)), b_lim)
        if not res.found:
            return None
        e = res.x[nz:]
        c = f.c_vals + e
        nu = self.n_units
        fb_rate = f.fb_rate.copy()
        fb_rate[0::2] += e[:nu]
        fb_rate[1::2] += e[nu:2 * nu]
        g = self._linear_term(f.lam, f.D, c)
        b = (f.b_full - self._A_c @ c)[self._keep]
        return f._replace(c_vals=c, g=g, b=b, fb_rate=fb_rate, fb=f.fb - f.fb_rate + fb_rate, z_free=None,
                          free_feasible=False), e

    def reset(self, command: np.ndarray) -> None:
        """Start from a known previous command (3n,) (the rig's initial positions)."""
        self.u_prev = np.asarray(command, dtype=float).copy()
        self.du_prev = np.zeros(self.n_axes)
        self.fb = np.zeros(2 * self.n_units)
        self.fb_rate = np.zeros(2 * self.n_units)
        self.plan = np.tile(self.u_prev, (self.N, 1))
        offset_free = self.preset == "tracking-priority"
        self.estimator = Estimator(self.delay_steps, self.u_prev, self.gain if offset_free else 0.0)
        # the gain each axis shows and the rig's delay, and the commands actually sent (the plan's
        # increments over the gain)
        self.response = (ResponseEstimate(self.delay_steps, self.T, self.u_prev, self.drive_du_max / self.T)
                         if offset_free else None)
        self.sent_prev = self.u_prev.copy()
        self.sent_dprev = np.zeros(self.n_axes)

    # ------------------------------------------------------------------ one step

    def state(self, positions: np.ndarray, k: int) -> np.ndarray:
        """(5n−4,) extended state from measured axis positions (3n,) at sample k: the units' global
        x and z, the offsets, and the balance states (differences of margins, f at k)."""
        return sample_state(np.asarray(positions, dtype=float), self.f[k], *self._state_terms)

    def _states(self, positions: np.ndarray, bias: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`state` at ``positions`` (3n,) [m] and at ``positions − bias``, compiled (the same sums)."""
        return state_pair(positions, bias, self.f[k], *self._state_terms)

    def formulate(self, measurement: Measurement, funnel: bool = False) -> Formulation:
        """This step's QP data (no controller state is changed); ``funnel``: bound the margins
        from the measured ones up to the clearance (the retry after an infeasible QP)."""
        arm = float(measurement.k) if measurement.progress is None else measurement.progress
        # a rig later than the model: its commands reach it e periods later, so the controller reads
        # the reference e ahead and predicts from where the commands in flight will put the axes
        progress = min(max(arm + self.estimator.extra_periods, 0.0), self.K - 1.0)
        k = int(progress)
        w = progress - k
        positions, estimated = self.estimator.positions(measurement)
        positions = positions + self.estimator.in_flight
        # the state there, and the nominal one (where the model puts the axes: less the bias)
        x_true, x = self._states(positions, self.estimator.bias, k)
        dev, at, has_dev = self._no_deviation, 0, False
        if self.M is not None and measurement.deviation_m is not None:
            # the arm where the rig measures it, not the plan: the deviation is from the reference at
            # measurement.k, and the arm is off the reference at its own progress by x_P[at] − x_P(arm)
            dev, at, has_dev = measurement.deviation_m.reshape(-1), min(measurement.k, self.K - 1), True
            arm = min(max(arm, 0.0), self.K - 1.0)
        target, funnel = self.margin_target(x_true, k, w) if funnel else (self._no_target, False)
        delta, lam, D, uP, u_t_prev, fb, fb_rate, c_vals, b_full, b, g, z_free, free_feasible = _formulate(
            k, w, self.N, x_true, x, self.u_prev, self.fb_rate, has_dev, dev, at, arm, target, self.u_P, self.x_P,
            self.d, self.lead_error, self.clearance, self.r_margin, self.du_P, self.ddu_P, self.u_max, self.u_min,
            self.du_prev, self.du_max, self.ddu_max, self.brake_gain, self._CM_V, self._CM_Z, self._margin_delta,
            self._g_lam, self._g_D, self._g_c, *self._c_csr, self._keep_rows, self._correction_accel, self.XA,
            self.XB, self.ZA, self.A_full.shape[0], self.M is not None, self._eliminated, self.hard_margins,
            self.fast_path, self.K_lam, self.K_D, self.condensed.K_c, *self._A_csr, FAST_PATH_TOL)
        if self.M is None:
            fb, c = self.fb, None
        else:
            c = c_vals
        b_eq = None
        if self.A_eq is not None:
            b_eq, c = c, None                   # the tracking equalities, step by step; the solver returns ΔU
        return Formulation(k=k, w=w, uP=uP, lam=lam, delta=delta, D=D, fb=fb, fb_rate=fb_rate, c_vals=c, g=g, b=b,
                           b_eq=b_eq, u_t_prev=u_t_prev, estimated=estimated,
                           b_full=b_full if c is not None else None,
                           relaxed=funnel or bool(self.relaxed[min(k + 1, len(self.relaxed) - 1)]),
                           z_free=z_free if self.fast_path else None, free_feasible=free_feasible)

    def margin_target(self, x: np.ndarray, k: int, w: float = 0.0) -> tuple[np.ndarray, bool]:
        """(N, 3n−5) lower bounds of the margins over the horizon, and whether any is below the
        clearance because the rig starts below it (a funnel back up to the clearance).

        ``min(clearance_{k+j}, m_now + ¼ a_winch (jT)²)``: from the margins measured now, the
        bound rises no faster than half the winches' acceleration can open them.
        """
        now = self.C_margin @ x - self.f[k][self._pair]
        cap = _rows(self.clearance, k, w, 1, self.N)
        funnel = now[None, :] + self._recovery[:, None]
        return np.minimum(cap, funnel), bool(np.any(funnel < cap))

    def start_offsets(self) -> np.ndarray | None:
        """(n,) the offsets the rig starts on [m]: the plan's first, when the reference carries a
        plan (None: the rehearsal's default)."""
        return self.start_offsets_m

    def describe(self) -> ControllerDescription:
        """The preset and QP solver, for the metrics."""
        return ControllerDescription(self.preset, self.solver_name)

    def set_solver_fault(self, active: Callable[[float], bool] | None) -> None:
        """The ``solver-fail`` hook: while ``active(t_s)``, the optimisation reports failure and
        the step falls back (None: never)."""
        self._solver_fault = active

    def step(self, measurement: Measurement) -> Command:
        """One control period: the command (3n,) ``[xa1, xb1, za1, …]`` [m] for the rig and how
        the step went."""
        if self.response is not None:
            self.response.observe(self.estimator.positions(measurement)[0])
        self.estimator.observe(measurement, 0.0 if self.response is None else self.response.extra_periods)
        f = self.formulate(measurement)
        k = f.k
        self.fb, self.fb_rate = f.fb, f.fb_rate
        rec = StepInfo(relaxed=f.relaxed, estimated=f.estimated)
        z = None
        if self._solver_fault is not None and self._solver_fault(measurement.t_s):
            rec.path, rec.status = "fallback", "InjectedFailure"
        elif f.free_feasible:
            z = f.z_free
        else:
            res = self.qp.solve(f.g, f.b, f.b_eq)
            if not res.found and self.hard_margins:
                retry = self.formulate(measurement, funnel=True)
                if retry.relaxed and not f.relaxed:
                    f = retry
                    rec.relaxed = True
                    res = self.qp.solve(f.g, f.b, f.b_eq)
                if not res.found and self.qp_soft is not None:   # built exactly with hard margins
                    res = self._solve_soft(f)
                    if res.found:
                        rec.relaxed = rec.margins_dropped = True
                if not res.found and self.qp_yield is not None and f.c_vals is not None:
                    yielded = self._yielded(f)
                    if yielded is not None:
                        f = yielded[0]
                        self.fb, self.fb_rate = f.fb, f.fb_rate   # the next profile starts from the correction sent
                        res = self._solve_soft(f)
                        if res.found:
                            rec.relaxed = rec.margins_dropped = rec.correction_yielded = True
            rec.iterations, rec.solve_ms, rec.status = res.iterations, 1e3 * res.solve_time_s, res.status
            if res.found:
                rec.path = "qp"
                z = res.x
                rows = len(f.b) - (self._n_margin_rows if rec.margins_dropped else 0)
                rec.violation = float(np.max(self.A[:rows] @ z - f.b[:rows]))
            else:
                rec.path = "fallback"
        if z is not None:
            plan = self.plan_of(f, z)
            command = plan[0].copy()
        else:
            plan = np.vstack([self.plan[1:], self._feed_forward(k + self.N - 1, self.plan[-1])])
            command = clip(rate_limited(plan[0], self.u_prev, self.du_prev, self.du_max, self.ddu_max),
                           self.u_min, self.u_max)
        if self.safety_layer:
            command = self.safety.correct(command, k, self.u_prev, self.du_prev, rec, self.estimator.bias)
        if self.guard is not None:
            # judged where the axes will be: the commands plus the input bias (as the safety layer does)
            bias = self.estimator.bias
            extra = 0.0 if self.response is None else self.response.extra_periods
            moved, last_moved = command + bias, self.u_prev + bias
            braked = None
            if not self.guard.clears(k, moved, last_moved, extra):
                nt, last_k = 2 * self.n_units, len(self.x_P) - 1
                braked = self.guard.guard(k, moved, last_moved, self.du_prev, extra,
                                          self.x_P[min(k + self.delay_steps, last_k), :nt],
                                          self.x_P[min(max(k - 1, 0) + self.delay_steps, last_k), :nt])
            if braked is not None:
                command, rec.guard_braked = braked - bias, True
                if self.M is not None:   # the correction as sent: the next profile starts from it
                    sent = command - f.uP[0]
                    self.fb, self.fb_rate = tracked(sent), tracked(sent - f.u_t_prev)
        self.plan = plan
        self.du_prev = command - self.u_prev
        if self.response is not None:
            # the increment over the gain the rig shows: the command is in the drive's units, so an
            # axis of gain ĝ < 1 is sent past its travel to reach its end (the travel over ĝ);
            # never faster nor harder than the drive can follow (a saturated drive overshoots): its
            # limits are on the axis's motion, ĝ times the command's
            sent = _command_sent(self.sent_prev, self.sent_dprev, self.du_prev, self.response.gain,
                                 self.drive_du_max, self.drive_ddu_max, self._centre, self._half)
            self.response.sent(sent)
        else:
            sent = command
        self.u_prev = command
        self.sent_dprev = sent - self.sent_prev
        self.sent_prev = sent
        self.estimator.sent(command)
        return Command(sent, rec)

    def _linear_term(self, lam: np.ndarray, D: np.ndarray, c_vals: np.ndarray | None) -> np.ndarray:
        """g of the QP: ``G_λ λ + G_D D`` (+ ``G_c c`` with the eliminated correction)."""
        g = self._g_lam @ lam + self._g_D @ D
        return g if c_vals is None else g + self._g_c @ c_vals

    def _solve_soft(self, f: Formulation) -> Solution:
        """The step's QP with its margin rows softened (:attr:`qp_soft`); x the QP's variables alone."""
        assert self.qp_soft is not None
        nm = self._n_margin_rows
        res = self.qp_soft.solve(np.concatenate([f.g, np.zeros(nm)]), np.concatenate([f.b, np.zeros(nm)]), f.b_eq)
        return dataclasses.replace(res, x=res.x[: len(f.g)]) if res.found else res

    def _feed_forward(self, k: int, last: np.ndarray) -> np.ndarray:
        """(3n,) a command beyond the plan: the units on their feed-forward (plus the tracking
        feedback), the winch offsets held where the plan left them."""
        XA, XB, ZA = self.XA, self.XB, self.ZA
        k = min(k, len(self.u_P) - 1)
        out = self.u_P[k].copy()
        xb = last[XB]
        # each unit's global x on its feed-forward (beam + planned offset) plus the feedback
        out[XA] += out[XB] + self.fb[0::2] - xb
        out[XB] = xb
        out[ZA] += self.fb[1::2]
        return out

    def plan_of(self, f: Formulation, z: np.ndarray) -> np.ndarray:
        """(N, 3n) absolute commands over the horizon from the QP's variables z."""
        if self.M is not None and self.A_eq is None and f.c_vals is not None:   # the offsets alone, compiled
            return _offsets_plan(z, f.c_vals, f.u_t_prev, f.uP, self.XA, self.XB, self.ZA)
        dU = self.M @ z if self.M is not None and self.A_eq is None else z.copy()
        if f.c_vals is not None:
            dU[self._c_cols_all] += f.c_vals
        u_tilde = f.u_t_prev + np.cumsum(dU.reshape(self.N, self.n_axes), axis=0)
        return u_tilde + f.uP

    def _unconstrained(self, lam: np.ndarray, D: np.ndarray, c_vals: np.ndarray | None) -> np.ndarray:
        """``z* = −H⁻¹ g``, through the precomputed gains (:meth:`CondensedQP.unconstrained`)."""
        return self.condensed.unconstrained(lam, D, c_vals)
