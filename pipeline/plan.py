"""The optimal-avoidance plan: one schedule of the winch offsets over the whole campaign.

The units' global x ``xc_i`` and the sliders' z follow the reference; the winch offsets ``xb_i``
are free, and beam i sits at ``xa_i = xc_i − xb_i``. With ``d31 = xc3 − xc1 − f31`` and
``d53 = xc5 − xc3 − f53`` (:mod:`gravcomp.pipeline.feasibility`) the margins are

    a1 = d31 + xb1 − xb3     a2 = d53 + xb3 − xb5     b1 = d31 + xb1     b2 = d53 − xb5

and the paper's balance states

    s10 = a1 − a2 = (d31 − d53) + xb1 − 2 xb3 + xb5      s11 = b1 − b2 = (d31 − d53) + xb1 + xb5.

**Why the outward layout gives the best worst margin (three units).** ``xb1`` enters the margins
only with +, ``xb5`` only with −, so ``xb1 = +B``, ``xb5 = −B`` (B the slider travel) raise all
four; then ``min(a1, b1) = d31 + B − max(xb3, 0)`` and ``min(a2, b2) = d53 + B + min(xb3, 0)``
are both best at ``xb3 = 0``: ``m*(t) = B + min(d31, d53)``. The layout is a constant, so no speed
limit stands in its way: it holds ``m*`` at every sample.

**Why the paper's centred balance gives margin away.** The paper's optimum, states 7–11 at zero
(``xb = 0``, ``a1 = a2``, ``b1 = b2``), leaves ``min(d31, d53)``: up to B less than ``m*``. Balance
acts on ``xb1 + xb5`` while the worst margin needs ``xb1 − xb5`` large; so the two conflict only
when ``d31 − d53`` is large, and safety must come first.

**What the plan adds.** Margins as large as the rig allows *first*, then balance:

- every margin ≥ ``target(t) = min(m*(t) − backoff_m, margin_target_m)`` (m* within the travel
  less ``travel_reserve_m``), softly: a shortfall costs ``TARGET_PENALTY`` per metre (an exact
  penalty, so it is zero wherever the target can be met) and is reported as windows; and every
  margin ≥ ``floor(t) = min(clearance_m, m*(t))`` hard (held :data:`FLOOR_TOL_M` inside it). The
  target is tried hard first (the usual case, and the smaller QP);
- within the winches' travel (less ``travel_reserve_m``), speed and acceleration and the beams'
  travel, speed and acceleration (``xa = xc − xb``), each speed and acceleration limit less the
  ``limit_reserve`` share (headroom for the arm's deviations and the tracking correction), and
  inside the MPC's braking envelope (:func:`_braking_rows`), so that the MPC can follow it;
- minimising ``balance_weight · mean(s10² + s11²) + motion_weight · mean((dxb/dt)²)`` [m²].

**What is unique.** The balance sees ``xb1 + xb5`` and ``xb3``; along ``xb1 − xb5`` (every margin
grows with it) only the motion term and the rows act, and where the margin target does not bind
the optimum is flat along it (a shift of 2.6 mm there changes the cost by 1e-9 m²): the plan is
the interior point's choice on that face, to its tolerance. A tie-breaker toward the outward layout
was tried: it made the plan unique (3e-5 m) and raised its worst margin to 324.9 mm, but any pull
strong enough to fix that direction trades balance where the winches cannot follow the balance
(11.5 mm of |s11| at 311 s, where m* is 1.2 m, for a pull of 1e-2 of the balance), so it is not
used; a second solve along that direction alone would be exact.

**Slow near a small margin.** The interlock (:mod:`gravcomp.mpc.supervisor`) stops the rig when a
margin could fall below its floor within a stop: every axis free for its lag ``L``, then braking.
A winch moving at ``v`` travels ``v L + v² / (2a)`` in a stop, and two winches can close one margin
(``a1 = d31 + xb1 − xb3``). So where m* is small (a reference that crosses close, or one the rig
follows at its limits, :mod:`gravcomp.pipeline.followable`), each winch is held to the speed whose
stop fits in half the room above the interlock's floor,

    v_near(t) = −a L + √((a L)² + a (m*(t) − floor)),    at least SLOW_SPEED_SHARE of the limit,

(a and the limit reserved; ``L`` and ``floor`` the ``[supervisor]``'s prior and floor): the balance
gives way there, not the margins' stop. Where m* is large ``v_near`` is above the winch's limit and
the rows are the limit's, to the bit (the default campaign: m* ≥ 325.6 mm, ``v_near`` ≥ 0.50 m/s
against 0.475). Without it, balancing the pairs while a jumped unit closed on its neighbour drove
winch 1 at its full speed into a margin of 37 mm and the interlock stopped the rig. Where the caps
make the margin target unreachable the plan falls short of it (the soft plan, as anywhere); where
they leave no plan at all it is planned without them.

The offsets are a uniform quadratic B-spline with a knot every ``knot_step_s`` (continuous speed,
piecewise-constant acceleration). The margins are held at every control sample; the winches'
travel, speed and acceleration exactly (on the control points, the knot derivatives and the
segment accelerations); the beams' at every sample through bounds on the same quantities
(:func:`_limit_rows`). One sparse QP in Clarabel, by constraint generation: the margin rows at the
knots, where the target binds and where a slider pass moves them fast, first; any other sample's
row the solution breaks is added and the QP solved again, so the result holds at every sample.

**The bound.** :func:`balance_bound` is an LP: the least ``max_t max(|s10|, |s11|)`` any schedule
can hold within the winches' limits (reserved as the plan's). Margins and beam limits are left out,
which can only lower it, so it bounds every schedule the plan could choose; it is what the plan's
and a controller's balance are measured against. It is solved in a thread beside the plan's QP
(Clarabel releases the GIL), so on two cores it adds no wall time (after it on a campaign longer than
:data:`BESIDE_MAX_SAMPLES`, whose memory the two would double).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from gravcomp.pipeline.axes import BRAKE_ACCEL_SHARE, THREE_UNITS, UNITS, UnitLayout
from gravcomp.pipeline.campaign import AxisLimits, PlanSettings, Rig, SupervisorSettings
from gravcomp.pipeline.errors import SolverError
from gravcomp.pipeline.qp import Problem, Solution, solve_problem

INFEASIBLE = ("PrimalInfeasible", "AlmostPrimalInfeasible")
"""Clarabel's statuses for a QP whose rows admit no solution."""

FLOOR_TOL_M = 1e-6
"""The floor is the clearance plus this, so that the solver's tolerance cannot leave a margin
below the clearance, or m* less this where m* is below the clearance (m* itself is reached only by
the one outward layout) [m]."""

TARGET_PENALTY = 1e3
"""Cost of one metre of shortfall on the margin target, per knot and pair (normalised by the
number of knots) [1/m]; far above the balance's price of margin, so the penalty is exact."""

SHORTFALL_TOL_M = 1e-4
"""A shortfall on the target below this opens no window [m]."""

SAMPLING_ALLOWANCE_M = 5e-5
"""Every margin row asks this much more than its bound, so that the rows between the knots, which
the first round of constraint generation leaves out, rarely need a second round [m]."""

FAST_ROW_M = 1e-3
"""A margin row whose bound moves more than this per sample is taken in the first round of
constraint generation at every sample, not only at the knots [m]."""

SLOW_SPEED_SHARE = 0.1
"""Near a small margin a winch keeps at least this share of its (reserved) speed limit [-]: where m*
leaves no room above the interlock's floor the plan must still reach the layout that holds m*."""

LAZY_TOL_M = 1e-7
"""A row left out of a QP is added when the solution breaks it by more than this (in the row's
own unit: m, m/s or m/s²); a margin row, by more than its :data:`SAMPLING_ALLOWANCE_M` (the
margin then below its bound)."""

LAZY_WINDOW = 25
"""Rows on each side of a broken row that are added with it."""

LAZY_ROUNDS = 12
"""Most constraint-generation rounds."""

BESIDE_MAX_SAMPLES = 100_000
"""Work beside the plan's QP, in threads (the balance bound's LP; the check's tension plan,
:func:`gravcomp.pipeline.feasibility.check_campaign`), up to this many samples (the default
campaign has 33,201), after it beyond: side by side, ten times that campaign peaked at 2.59 GB
with the LP and 2.45 GB with the tension plan, where one after the other it takes the largest of
them alone."""


def within(marked: np.ndarray, reach: int) -> np.ndarray:
    """(K,) bool: the samples at most ``reach`` samples from a marked one of ``marked`` (K,) (a
    convolution in ``same`` mode returned the kernel's length for a reference shorter than it)."""
    count = np.concatenate([[0], np.cumsum(marked, dtype=np.int64)])
    i = np.arange(len(marked))
    return count[np.minimum(i + reach + 1, len(marked))] - count[np.maximum(i - reach, 0)] > 0


@dataclass(frozen=True)
class PlanWindow:
    """A window where the plan holds less than the margin target.

    Attributes: ``start_s``, ``end_s`` [s]; ``shortfall_m``: the largest shortfall in it [m].
    """

    start_s: float
    end_s: float
    shortfall_m: float


@dataclass(frozen=True)
class Plan:
    """The offset plan over the campaign.

    Attributes:
        t_s: (N,) [s]. xb: (N, U) planned winch offsets, by unit left to right [m]. xb_rate:
            (N, U) their rates (the spline's derivative at each sample) [m/s]. xa: (N, U) beam x [m].
        margins: (N, 3U−5) the margins along the plan (three units: ``[a1, a2, b1, b2]``) [m].
        best_m: (N,) m*(t), the best achievable worst margin within the reserved travel [m].
        target_m: (N,) the margin target; floor_m: (N,) the hard floor [m].
        balance: (N, 2U−4) the balance states along the plan (three units: ``s10, s11``) [m].
        shortfall_windows: where the plan holds less than the target.
        balance_bound_m: the least max(|s10|, |s11|) any schedule can hold (LP, three units; −inf
            where not computed) [m].
        units: the unit ids.
        margin_target_m: the ``[plan]`` setting [m].
        knot_step_s: knot spacing [s]. variables, rows, rounds, iterations: of the QP (rows of
            its last round of constraint generation).
        solve_time_s: Clarabel's time for the QP [s]; bound_time_s: for the LP [s].
        wall_time_s: the plan with assembly, without the bound [s] (the bound's LP runs beside
            the QP: on a single core both times include their contention).
    """

    t_s: np.ndarray
    xb: np.ndarray
    xb_rate: np.ndarray
    xa: np.ndarray
    margins: np.ndarray
    best_m: np.ndarray
    target_m: np.ndarray
    floor_m: np.ndarray
    balance: np.ndarray
    shortfall_windows: tuple[PlanWindow, ...]
    balance_bound_m: float
    margin_target_m: float
    knot_step_s: float
    variables: int
    rows: int
    rounds: int
    iterations: int
    solve_time_s: float
    bound_time_s: float
    wall_time_s: float
    units: tuple[int, ...] = UNITS

    @property
    def s10(self) -> np.ndarray:
        """(N,) ``s10 = a1 − a2`` along the plan [m] (the first balance state)."""
        return self.balance[:, 0]

    @property
    def s11(self) -> np.ndarray:
        """(N,) ``s11 = b1 − b2`` along the plan [m] (three units: the second balance state)."""
        return self.balance[:, 1]

    @property
    def min_margin_m(self) -> float:
        return float(self.margins.min())

    @property
    def margin_share_95(self) -> float:
        """Share of the samples (where ``min(m*, margin target) > 0``) whose worst margin is ≥ 95 %
        of it (:func:`margin_efficiency`)."""
        return margin_efficiency(self.margins.min(axis=1), self.best_m, self.margin_target_m).share_95

    @property
    def balance_max_m(self) -> float:
        """The largest |balance state| along the plan [m] (0 without balance states)."""
        return float(max((np.abs(self.balance[:, j]).max() for j in range(self.balance.shape[1])), default=0.0))

    @property
    def balance_std_m(self) -> float:
        return float(max((self.balance[:, j].std() for j in range(self.balance.shape[1])), default=0.0))

    @property
    def travel_used_m(self) -> dict[str, float]:
        return {f"xb{u}": float(np.abs(self.xb[:, i]).max()) for i, u in enumerate(self.units)}


EFFICIENCY_SHARE = 0.95
"""``share_95`` counts the samples whose worst margin is at least this share of ``min(m*, target)``."""


@dataclass(frozen=True)
class MarginEfficiency:
    """Per sample, the worst margin over ``min(m*, margin target)`` [-]: its min, 5th percentile,
    median, the share of samples ≥ 95 %, and the samples excluded (where that reference is ≤ 0)."""

    min: float
    p5: float
    median: float
    share_95: float
    excluded_samples: int


def margin_efficiency(worst_m: np.ndarray, best_m: np.ndarray, target_m: float) -> MarginEfficiency:
    """Per sample ``worst margin / min(m*, margin target)`` over the samples where that is
    positive, and the samples where it is not.

    Args: worst_m, best_m: (N,) a schedule's worst margin and m* [m]. target_m: the margin target [m].
    """
    ref = np.minimum(best_m, target_m)
    ok = ref > 0
    ratio = worst_m[ok] / ref[ok]
    if not ratio.size:
        return MarginEfficiency(min=0.0, p5=0.0, median=0.0, share_95=0.0, excluded_samples=len(ref))
    return MarginEfficiency(min=float(ratio.min()), p5=float(np.percentile(ratio, 5)), median=float(np.median(ratio)),
                            share_95=float(np.mean(ratio >= EFFICIENCY_SHARE)),
                            excluded_samples=int(np.count_nonzero(~ok)))


# --------------------------------------------------------------------------- grid


def spline_basis(n: int, step: int) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Uniform quadratic B-spline with a knot every ``step`` samples: ``(J, Jd)``, each
    (n, m + 2) for m = ⌈(n − 1)/step⌉ segments, mapping the control points to the value at every
    sample and to its derivative per knot step (divide by the knot spacing for a rate).

    On segment j at ``u ∈ [0, 1)``: ``x = c_j (1 − u)²/2 + c_{j+1} (1 + 2u − 2u²)/2 + c_{j+2} u²/2``.
    """
    tau = np.arange(n) / step
    m = max(1, int(np.ceil((n - 1) / step)))
    j = np.minimum(np.floor(tau).astype(int), m - 1)
    u = tau - j
    rows = np.repeat(np.arange(n), 3)
    cols = (j[:, None] + np.arange(3)).ravel()
    vals = np.column_stack([(1 - u) ** 2 / 2, (1 + 2 * u - 2 * u**2) / 2, u**2 / 2]).ravel()
    dvals = np.column_stack([-(1 - u), 1 - 2 * u, u]).ravel()
    shape = (n, m + 2)
    return sp.csr_matrix((vals, (rows, cols)), shape=shape), sp.csr_matrix((dvals, (rows, cols)), shape=shape)


def reserved_rig(rig: Rig, settings: PlanSettings) -> Rig:
    """The rig the plan may use: travel less ``travel_reserve_m``, every speed and acceleration
    limit (winch and beam) less the ``limit_reserve`` share."""
    keep = 1.0 - settings.limit_reserve
    B = rig.slider_travel_m - settings.travel_reserve_m

    def scaled(lim: AxisLimits, travel: tuple[float, float] | None = None) -> AxisLimits:
        lo, hi = travel if travel is not None else (lim.travel_min_m, lim.travel_max_m)
        return AxisLimits(travel_min_m=lo, travel_max_m=hi, speed_max_m_s=lim.speed_max_m_s * keep,
                          accel_max_m_s2=lim.accel_max_m_s2 * keep)

    return dataclasses.replace(rig, slider_travel_m=B, beam=scaled(rig.beam), winch=scaled(rig.winch, (-B, B)))


# --------------------------------------------------------------------------- rows

@dataclass(frozen=True)
class _Rows:
    """Sparse rows ``G v ≤ h`` of one kind of constraint (so G and h cannot drift apart), which of
    them the first round of constraint generation takes (``first``; None: all), and by how much a
    row left out may be broken before it is added (``tol``, in the row's unit)."""

    G: sp.csr_matrix
    h: np.ndarray
    first: np.ndarray | None = None
    tol: float = LAZY_TOL_M

    def initial(self) -> np.ndarray:
        return np.ones(len(self.h), dtype=bool) if self.first is None else self.first.copy()


def _stack(rows: list[_Rows], nvar: int) -> _Rows:
    rows = [r for r in rows if r.G.shape[0]]
    if not rows:
        return _Rows(sp.csr_matrix((0, nvar)), np.zeros(0))
    return _Rows(sp.vstack([r.G for r in rows], format="csr"), np.concatenate([r.h for r in rows]))


def _chosen(families: list[_Rows], active: list[np.ndarray], nvar: int) -> _Rows:
    """The rows ``active`` (one mask per family) of every family, stacked: a round's QP rows."""
    return _stack([_select(f.G, f.h, a) for f, a in zip(families, active, strict=True)], nvar)


def _select(G: sp.spmatrix, h: np.ndarray, keep: np.ndarray, first: np.ndarray | None = None,
            tol: float = LAZY_TOL_M) -> _Rows:
    """The rows ``keep`` of ``G v ≤ h``; ``first`` (same length as h) marks the first round's;
    ``tol`` as :class:`_Rows`'s."""
    idx = np.flatnonzero(keep)
    return _Rows(sp.csr_matrix(G)[idx], h[idx], None if first is None else first[idx], tol)


class _Layout:
    """Variable layout ``[xb of each unit, left to right]`` (nk spline control points each), then
    ``extra`` columns."""

    def __init__(self, nk: int, extra: int = 0, units: int = 3) -> None:
        self.nk = nk
        self.units = units
        self.n = units * nk + extra

    def unit(self, i: int, M: sp.spmatrix) -> sp.csr_matrix:
        """``M`` (rows × nk) acting on unit i's control points, as rows over every variable."""
        M = sp.csr_matrix(M)
        blocks = [M if j == i else sp.csr_matrix(M.shape) for j in range(self.units)]
        if self.n > self.units * self.nk:
            blocks.append(sp.csr_matrix((M.shape[0], self.n - self.units * self.nk)))
        return sp.hstack(blocks, format="csr")

    def extra(self, M: sp.spmatrix, offset: int) -> sp.csr_matrix:
        """``M`` acting on the extra columns from ``offset`` on."""
        M = sp.csr_matrix(M)
        left = sp.csr_matrix((M.shape[0], self.units * self.nk + offset))
        right = sp.csr_matrix((M.shape[0], self.n - self.units * self.nk - offset - M.shape[1]))
        return sp.hstack([left, M, right], format="csr")


@dataclass(frozen=True)
class _Grid:
    """The plan's quadratic B-spline and the operators on its control points.

    ``J``: (N, nk) value at every sample; ``rate``: (N, nk) derivative at every sample [1/s];
    ``h``: knot spacing [s]; ``speed``: (nk − 1, nk) the derivative at the knots (its extremes:
    the derivative is linear on each segment) [1/s]; ``accel``: (nk − 2, nk) the second derivative
    on each segment (constant there) [1/s²]. ``anchor``: (N,) the first control point
    in each sample's support. ``step``: samples per knot.
    """

    step: int
    J: sp.csr_matrix
    rate: sp.csr_matrix
    h: float
    speed: sp.csr_matrix
    accel: sp.csr_matrix
    anchor: np.ndarray

    @classmethod
    def of(cls, n: int, step: int, period_s: float) -> _Grid:
        J, Jd = spline_basis(n, step)
        nk = J.shape[1]
        h = step * period_s
        D1 = sp.diags([-np.ones(nk - 1), np.ones(nk - 1)], [0, 1], shape=(nk - 1, nk), format="csr")
        D2 = sp.diags([np.ones(nk - 2), -2 * np.ones(nk - 2), np.ones(nk - 2)], [0, 1, 2], shape=(nk - 2, nk),
                      format="csr")
        anchor = np.minimum(np.floor(np.arange(n) / step).astype(int), nk - 3)
        return cls(step=step, J=J, rate=sp.csr_matrix(Jd / h), h=h, speed=sp.csr_matrix(D1 / h),
                   accel=sp.csr_matrix(D2 / h**2), anchor=anchor)

    @property
    def nk(self) -> int:
        return self.J.shape[1]


def _window(values: np.ndarray, centre: np.ndarray, half: int) -> tuple[np.ndarray, np.ndarray]:
    """Min and max of ``values`` (N,) over ``[centre − half, centre + half]`` (clipped to the samples),
    for each of ``centre`` (M,) (the edge samples repeated: scipy.ndimage's ``mode="nearest"``
    filters, without importing scipy.ndimage, which took 0.45 s)."""
    c = np.clip(centre, 0, len(values) - 1)
    padded = np.concatenate([np.full(half, values[0]), values, np.full(half, values[-1])])
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)[c]
    return windows.min(axis=1), windows.max(axis=1)


def _braking_rows(lay: _Layout, grid: _Grid, rig: Rig, full: Rig) -> list[_Rows]:
    """The winches inside the MPC's braking envelope: ``|xb + H ẋb| ≤ B`` at every sample, with
    ``H = v_max / (BRAKE_ACCEL_SHARE · a) + τ + T`` of the unreserved winch (``full``: the MPC's
    rows are on its commands, which lead the positions by τ, and on per-period steps).

    On a segment ``xb + H ẋb`` is quadratic in the segment's parameter with second derivative
    ``ẍb h²``, so it exceeds its value at the knots by at most ``a h²/8`` (a the plan's acceleration
    limit): the rows at the knots, held that far inside, hold at every sample."""
    w = full.winch
    H = w.speed_max_m_s / (BRAKE_ACCEL_SHARE * w.accel_max_m_s2) + full.delay_s + full.period_s
    n = grid.J.shape[0]
    at = np.unique(np.append(np.arange(0, n, grid.step), n - 1))
    M = sp.csr_matrix(grid.J[at] + H * grid.rate[at])
    room = np.full(len(at), rig.winch.travel_max_m - rig.winch.accel_max_m_s2 * grid.h**2 / 8)
    return [_Rows(lay.unit(i, sign * M), room) for i in range(lay.units) for sign in (1.0, -1.0)]


def _limit_rows(lay: _Layout, grid: _Grid, xc: np.ndarray, rig: Rig, near: np.ndarray | None = None
                ) -> list[_Rows]:
    """The winches' and the beams' travel, speed and acceleration (``rig`` already reserved), as
    bounds on the spline's control points ``c_j``, knot derivatives ``(c_{j+1} − c_j)/h`` and
    segment second derivatives ``(c_{j+2} − 2c_{j+1} + c_j)/h²``.

    The winch's own limits are exact there (the spline stays in the convex hull of its control
    points, its derivative is linear on each segment, its second derivative constant). A beam sits
    at ``xa = x − xb`` with x the unit's reference; every per-sample value, difference over T and
    second difference over T² of the spline is a convex combination of the control points, knot
    derivatives or segment second derivatives whose support it touches, so bounding each of those by
    the beam's limit against the reference's extreme over its neighbourhood keeps the beam within its
    limits at every sample (conservative by the reference's variation over about two knots).
    ``near`` (N,): the winches' speed near a small margin [m/s] (module docstring; None: the limit),
    the least over each knot's segments."""
    T = rig.period_s
    nk, step = grid.nk, grid.step
    w: AxisLimits = rig.winch
    beam = rig.beam
    j = np.arange(nk)
    out: list[_Rows] = []
    for i in range(xc.shape[1]):
        x = xc[:, i]
        v, a = np.diff(x) / T, np.diff(x, 2) / T**2
        # control point j spans segments j−2 … j: samples (j − 2)·step … (j + 1)·step
        lo_x, hi_x = _window(x, (j - 2) * step + (3 * step) // 2, (3 * step) // 2 + 1)
        lo_v, hi_v = _window(v, j[:-1] * step, step + 1)                  # knot j: segments j−1, j
        lo_a, hi_a = _window(a, j[:-2] * step + step // 2, step // 2 + 2)  # segment j and its edges
        cap = w.speed_max_m_s if near is None else np.minimum(w.speed_max_m_s,
                                                              _window(near, j[:-1] * step, step + 1)[0])
        for G, upper, lower in ((sp.identity(nk, format="csr"),
                                 np.minimum(w.travel_max_m, lo_x - beam.travel_min_m),
                                 np.maximum(w.travel_min_m, hi_x - beam.travel_max_m)),
                                (grid.speed, np.minimum(cap, lo_v + beam.speed_max_m_s),
                                 np.maximum(-cap, hi_v - beam.speed_max_m_s)),
                                (grid.accel, np.minimum(w.accel_max_m_s2, lo_a + beam.accel_max_m_s2),
                                 np.maximum(-w.accel_max_m_s2, hi_a - beam.accel_max_m_s2))):
            out.append(_Rows(lay.unit(i, G), upper))
            out.append(_Rows(lay.unit(i, -G), -lower))
    return out


def near_speed(best_m: np.ndarray, rig: Rig, supervisor: SupervisorSettings) -> np.ndarray:
    """(N,) v_near: the winches' speed near a small margin (module docstring) [m/s], for m* (N,)
    [m] on the reserved ``rig`` and the interlock's ``[supervisor]`` settings."""
    a, L = rig.winch.accel_max_m_s2, supervisor.delay_max_s
    room = np.maximum(best_m - supervisor.floor_m, 0.0)
    v = -a * L + np.sqrt((a * L) ** 2 + a * room)
    return np.maximum(v, SLOW_SPEED_SHARE * rig.winch.speed_max_m_s)


def _margin_rows(lay: _Layout, grid: _Grid, d: np.ndarray, bound: np.ndarray, B: float, first: np.ndarray,
                 units: UnitLayout, slack: tuple[sp.spmatrix, ...] | None = None) -> list[_Rows]:
    """``margin ≥ bound`` at every sample, as ``−Σ_u G_mu J xb_u (− J e_pair) ≤ d_pair − bound`` with
    ``(pair, G)`` the layout's :meth:`~gravcomp.pipeline.axes.UnitLayout.margin_offset_maps` and
    ``d`` (N, U−1) the gaps.

    Rows that hold whatever the offsets within ±B are left out; the first round of constraint
    generation takes the rows at the knots and where ``first`` (N,) is set."""
    J = grid.J
    first = first.copy()
    first[:: grid.step] = True
    out = []
    pairs, gains = units.margin_offset_maps()
    for pair, gain in zip(pairs, gains, strict=True):
        G = sp.csr_matrix((J.shape[0], lay.n))
        for u in np.flatnonzero(gain):
            G = G + lay.unit(int(u), -gain[u] * J)
        if slack is not None:
            G = G - slack[pair]
        h = d[:, pair] - bound - SAMPLING_ALLOWANCE_M
        lowest = h - B * np.abs(gain).sum()   # the row's slack at its worst offsets
        # and every sample where the row's bound moves fast (a slider pass): the knots miss it
        fast = np.abs(np.gradient(h)) > FAST_ROW_M
        # a row left out is added only where the margin itself falls below its bound: the
        # allowance is there to spare that second round, not to cause it (on ten times the default
        # campaign 102 rows broke their allowance by less than 1e-6 m, and a second round doubled
        # the plan's 22 s)
        out.append(_select(G, h, lowest < 0, first | fast, tol=SAMPLING_ALLOWANCE_M))
    return out


def _balance_map(lay: _Layout, J: sp.csr_matrix, d: np.ndarray, units: UnitLayout
                 ) -> list[tuple[sp.csr_matrix, np.ndarray]]:
    """Each balance state as ``(M, c)``: (N, nvar) the map of the offsets and (N,) the constant,
    ``state = M v + c`` (three units: ``s10 = c + xb1 − 2 xb3 + xb5``, ``s11 = c + xb1 + xb5``,
    ``c = d31 − d53``)."""
    pairs, gains = units.margin_offset_maps()
    out = []
    for a, b in units.balance_pairs():
        gain = gains[a] - gains[b]
        first, *rest = (int(u) for u in np.flatnonzero(gain))
        M = gain[first] * lay.unit(first, J)
        for u in rest:
            M = M + gain[u] * lay.unit(u, J)
        out.append((M, d[:, pairs[a]] - d[:, pairs[b]]))
    return out


def _solve(P: sp.spmatrix, q: np.ndarray, G: sp.spmatrix, h: np.ndarray) -> Solution:
    """``min ½ vᵀ P v + qᵀ v  s.t.  G v ≤ h`` by Clarabel without its equilibration (half the
    iterations on these QPs, whose rows are in metres already) and without iterative refinement
    (the same iterations in 55 % of the time on the default campaign's QP); with refinement, then
    with equilibration, when that fails short of an infeasibility certificate (an "almost"
    infeasible verdict without refinement is solved again with it).

    Without refinement the default campaign's plan moves by 5.4e-4 m in ``xb1 − xb5``, the one
    direction its cost hardly sees (the module docstring), and by 2.5e-6 and 1e-6 m in the
    balance's ``xb1 + xb5`` and ``xb3``; Clarabel's own tolerance leaves either solution 5.3e-3 m
    and 5.7e-5 m from a 1e-11-tolerance solve in those (``bench/plan_solver.py``)."""
    problem = Problem(P=P, q=q, G=G, h=h)
    try:
        return solve_problem(problem, equilibrate=False, refine=False)
    except SolverError as exc:
        if exc.status == INFEASIBLE[0]:       # a certificate; an "almost" one is looked at again, refined
            raise
    try:
        return solve_problem(problem, equilibrate=False)
    except SolverError as exc:
        if exc.status in INFEASIBLE:
            raise
    return solve_problem(problem, equilibrate=True)


def _solve_lazy(P: sp.spmatrix, q: np.ndarray, families: list[_Rows], nvar: int,
                on_solve: Callable[[], None] | None = None) -> tuple[np.ndarray, int, int, int, float]:
    """Constraint generation: solve with the first rows of each family, add the rows the solution
    breaks (with :data:`LAZY_WINDOW` neighbours), until it breaks none; the result is then the
    optimum of the whole problem, but for the rows left out, which may break it by their own
    tolerance (:attr:`_Rows.tol`: a margin row its sampling allowance, never its bound).
    ``on_solve()`` is called before each solve, once the rows are assembled. Returns ``(x, rows,
    rounds, iterations, solve_time_s)``.

    Raises:
        SolverError: Clarabel failed (``PrimalInfeasible``: the rows admit no solution).
    """
    iterations, solve_time = 0, 0.0
    P = sp.csc_matrix(P)
    active = [f.initial() for f in families]
    for rounds in range(1, LAZY_ROUNDS + 1):
        con = _chosen(families, active, nvar)
        G = sp.csc_matrix(con.G)
        if on_solve is not None:
            on_solve()
        sol = _solve(P, q, G, con.h)
        iterations += sol.iterations
        solve_time += sol.solve_time_s
        grown = False
        for f, a in zip(families, active, strict=True):
            broken = (f.G @ sol.x - f.h > f.tol) & ~a
            if broken.any():
                grown = True
                a |= within(broken, LAZY_WINDOW)
        if not grown:
            return sol.x, con.G.shape[0], rounds, iterations, solve_time
    raise SolverError("clarabel", f"NotConvergedIn{LAZY_ROUNDS}Rounds", iterations)


# --------------------------------------------------------------------------- the plan


def _windows(t_s: np.ndarray, short: np.ndarray) -> tuple[PlanWindow, ...]:
    bad = short > SHORTFALL_TOL_M
    if not bad.any():
        return ()
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(np.int8), [0]])))
    return tuple(PlanWindow(float(t_s[a]), float(t_s[b - 1]), float(short[a:b].max()))
                 for a, b in zip(edges[0::2], edges[1::2], strict=True))


def _plan_qp(grid: _Grid, xc: np.ndarray, d: np.ndarray, target: np.ndarray, floor: np.ndarray,
             tight: np.ndarray, rig: Rig, full: Rig, settings: PlanSettings, soft: bool, units: UnitLayout,
             near: np.ndarray | None = None, on_solve: Callable[[], None] | None = None
             ) -> tuple[np.ndarray, int, int, int, float]:
    """The plan's QP (:func:`_plan_rows`) solved by constraint generation (:func:`_solve_lazy`)."""
    return _solve_lazy(*_plan_rows(grid, xc, d, target, floor, tight, rig, full, settings, soft, units, near),
                       on_solve=on_solve)


def _plan_rows(grid: _Grid, xc: np.ndarray, d: np.ndarray, target: np.ndarray, floor: np.ndarray,
               tight: np.ndarray, rig: Rig, full: Rig, settings: PlanSettings, soft: bool, units: UnitLayout,
               near: np.ndarray | None = None) -> tuple[sp.spmatrix, np.ndarray, list[_Rows], int]:
    """The plan's QP ``(P, q, row families, variables)``; ``soft``: the margin target may fall
    short (down to the floor), at a price.

    Soft: a shortfall ``e_pair ≥ 0`` on the same spline (``J e`` at the samples), each control point
    at most ``target − floor`` over the samples in its support, so that ``margin + J e ≥ target``
    implies ``margin ≥ floor`` (no floor rows are needed).
    The offsets are the first ``U nk`` entries of the variables.
    """
    nk, J, n = grid.nk, grid.J, grid.J.shape[0]
    B = rig.slider_travel_m
    pairs = units.n_units - 1
    lay = _Layout(nk, extra=pairs * nk if soft else 0, units=units.n_units)
    families = _limit_rows(lay, grid, xc, rig, near) + _braking_rows(lay, grid, rig, full)
    q_extra = np.zeros(0)
    if soft:
        cap = np.full(nk, np.inf)
        for k in range(3):   # every control point in each sample's support
            np.minimum.at(cap, grid.anchor + k, target - floor)
        e = lay.extra(sp.identity(pairs * nk), 0)
        slack = tuple(lay.extra(J, p * nk) for p in range(pairs))
        families += _margin_rows(lay, grid, d, target, B, tight, units, slack)
        families += [_Rows(e, np.concatenate([cap] * pairs)), _Rows(-e, np.zeros(pairs * nk))]
        q_extra = np.full(pairs * nk, TARGET_PENALTY / nk)
    else:
        families += _margin_rows(lay, grid, d, target, B, tight, units)
    # cost: w_b mean(Σ balance²) + w_m mean(knot speed²) (+ penalty · mean(e))
    balance = _balance_map(lay, J, d, units)
    wb = settings.balance_weight / n
    P = sp.csr_matrix((lay.n, lay.n))
    q = np.zeros(lay.n)
    if balance:
        P = 2.0 * wb * sum((M.T @ M for M, _ in balance[1:]), balance[0][0].T @ balance[0][0])
        q = 2.0 * wb * sum((M.T @ c for M, c in balance[1:]), balance[0][0].T @ balance[0][1])
    for i in range(units.n_units):
        Di = lay.unit(i, grid.speed)
        P = P + 2.0 * settings.motion_weight_s2 / (nk - 1) * (Di.T @ Di)
    q = q + np.concatenate([np.zeros(units.n_units * nk), q_extra])
    return P, q, families, lay.n


def _plan_targets(grid: _Grid, xc: np.ndarray, d: np.ndarray, target: np.ndarray, floor: np.ndarray,
                  tight: np.ndarray, rr: Rig, rig: Rig, settings: PlanSettings, units: UnitLayout,
                  near: np.ndarray | None, on_solve: Callable[[], None] | None = None
                  ) -> tuple[np.ndarray, int, int, int, float]:
    """The plan's QP with the target held hard (the usual case, and the smaller QP), else soft."""
    try:
        return _plan_qp(grid, xc, d, target, floor, tight, rr, rig, settings, soft=False, units=units, near=near,
                        on_solve=on_solve)
    except SolverError as exc:
        if exc.status not in INFEASIBLE:
            raise
        return _plan_qp(grid, xc, d, target, floor, tight, rr, rig, settings, soft=True, units=units, near=near,
                        on_solve=on_solve)


class _PlanInputs(NamedTuple):
    """What the plan's QP is built from (:func:`_plan_inputs`)."""

    reserved: Rig
    """The rig less the plan's reserves (:func:`reserved_rig`)."""
    grid: _Grid
    d: np.ndarray
    """(N, U−1) the pairs' gaps [m]."""
    best_m: np.ndarray
    """(N,) m*, the best worst margin [m]."""
    floor_m: np.ndarray
    """(N,) the hard floor of every margin [m]."""
    target_m: np.ndarray
    """(N,) the margin target [m]."""
    tight: np.ndarray
    """(N,) where the target is m* less the back-off (those rows bind)."""
    near: np.ndarray | None
    """(N,) the winches' speed near a small margin [m/s] (None: the limit everywhere)."""


def _plan_inputs(xc: np.ndarray, f: np.ndarray, rig: Rig, settings: PlanSettings, clearance_m: float,
                 units: UnitLayout, supervisor: SupervisorSettings | None) -> _PlanInputs:
    """What the plan's QP is built from (arguments as :func:`plan_offsets`'s)."""
    rr = reserved_rig(rig, settings)
    grid = _Grid.of(len(xc), max(1, round(settings.knot_step_s / rig.period_s)), rig.period_s)
    d = units.gaps(xc, f)
    best = units.best_margin(xc, f, rr.slider_travel_m)
    # the clearance (held FLOOR_TOL_M above), or just below m* where m* itself is below it
    floor = np.minimum(clearance_m + FLOOR_TOL_M, best - FLOOR_TOL_M)
    target = np.maximum(floor, np.minimum(best - settings.backoff_m, settings.margin_target_m))
    tight = target < settings.margin_target_m   # the target is m* − backoff there: those rows bind
    near = None if supervisor is None else near_speed(best, rr, supervisor)
    if near is not None and near.min() >= rr.winch.speed_max_m_s:
        near = None   # no margin small enough: the limit's rows, to the bit
    return _PlanInputs(rr, grid, d, best, floor, target, tight, near)


def plan_problem(xc: np.ndarray, f: np.ndarray, rig: Rig, settings: PlanSettings, clearance_m: float,
                 units: UnitLayout = THREE_UNITS, supervisor: SupervisorSettings | None = None) -> Problem:
    """The first QP :func:`plan_offsets` solves (arguments as its): the margin target held hard,
    the first round's rows of constraint generation. Where the target can be met and that round
    breaks no other row (the default campaign) it is the plan's one QP; for measuring the solver
    on it (``bench/plan_solver.py``). Its first ``U nk`` variables are the offsets' control points."""
    rr, grid, d, _, floor, target, tight, near = _plan_inputs(xc, f, rig, settings, clearance_m, units, supervisor)
    P, q, families, nvar = _plan_rows(grid, xc, d, target, floor, tight, rr, rig, settings, soft=False,
                                      units=units, near=near)
    rows = _chosen(families, [fam.initial() for fam in families], nvar)
    return Problem(P=sp.csc_matrix(P), q=q, G=sp.csc_matrix(rows.G), h=rows.h)


def plan_offsets(t_s: np.ndarray, xc: np.ndarray, f: np.ndarray, rig: Rig, settings: PlanSettings,
                 clearance_m: float, bound: bool = True, units: UnitLayout = THREE_UNITS,
                 supervisor: SupervisorSettings | None = None, on_solve: Callable[[], None] | None = None) -> Plan:
    """The offset plan (see the module docstring), for any number of units.

    Args:
        t_s: (N,) sample times at the rig period [s]. xc: (N, U) units' global x [m].
        f: (N, U−1) the collision boundaries of the pairs, left to right (three units: f31, f53)
            [m]. rig: the rig (the plan reserves its share).
        settings: the campaign's ``[plan]``. clearance_m: the hard margin floor [m].
        bound: also solve the balance-bound LP (three units; False or other units: ``balance_bound_m``
            is −inf, no bound).
        units: the units (:class:`gravcomp.pipeline.axes.UnitLayout`).
        supervisor: the interlock's ``[supervisor]``: the winches slow near a small margin (module
            docstring; None: not).
        on_solve: called once, as the first QP is handed to Clarabel (which releases the GIL
            while it solves): where a caller starts work of its own in threads, so that it overlaps
            the solve and not the assembly (the bound's LP starts there too). Not called when the
            plan fails before any solve.

    Raises:
        SolverError: no schedule keeps the hard floor within the reserved limits
            (``PrimalInfeasible``), or Clarabel failed.
    """
    start = time.perf_counter()
    n = len(t_s)
    rr, grid, d, best, floor, target, tight, near = _plan_inputs(xc, f, rig, settings, clearance_m, units,
                                                                  supervisor)
    nk, J = grid.nk, grid.J
    solve_bound = bound and units == THREE_UNITS
    # the bound's LP beside the QP as its solve starts (Clarabel releases the GIL): its own problem, the
    # same result; after it on a long campaign, where the two solvers' memory would add up
    lp_beside = solve_bound and n <= BESIDE_MAX_SAMPLES
    with ThreadPoolExecutor(max_workers=1) as pool:
        lp: list[Future[tuple[float, float]]] = []
        started = False

        def solving() -> None:   # the first QP is assembled: the LP and the caller's work beside its solve
            nonlocal started
            if started:
                return
            started = True
            if lp_beside:
                lp.append(pool.submit(balance_bound, d[:, 0] - d[:, 1], grid, rr))
            if on_solve is not None:
                on_solve()

        try:
            v, rows, rounds, iterations, solve_time = _plan_targets(grid, xc, d, target, floor, tight, rr, rig,
                                                                    settings, units, near, solving)
        except SolverError as exc:
            if near is None or exc.status not in INFEASIBLE:
                raise
            v, rows, rounds, iterations, solve_time = _plan_targets(grid, xc, d, target, floor, tight, rr, rig,
                                                                    settings, units, None, solving)
        U = units.n_units
        xb_k = v[:U * nk].reshape(U, nk).T
        xb = np.asarray(J @ xb_k)
        rate = np.asarray(grid.rate @ xb_k)
        xa = xc - xb
        m = units.margins(xa, xb, f)
        balance = np.column_stack([m[:, a] - m[:, b] for a, b in units.balance_pairs()]) if U > 2 \
            else np.zeros((n, 0))
        wall = time.perf_counter() - start
        if lp:
            least, bound_time = lp[0].result()
        elif solve_bound:
            least, bound_time = balance_bound(d[:, 0] - d[:, 1], grid, rr)
        else:
            least, bound_time = -np.inf, 0.0
    return Plan(t_s=t_s, xb=xb, xb_rate=rate, xa=xa, margins=m, best_m=best, target_m=target, floor_m=floor,
                balance=balance, shortfall_windows=_windows(t_s, target - m.min(axis=1)), balance_bound_m=least,
                margin_target_m=settings.margin_target_m, knot_step_s=grid.h, variables=U * nk,
                rows=rows, rounds=rounds, iterations=iterations, solve_time_s=solve_time,
                bound_time_s=bound_time, wall_time_s=wall, units=units.units)


def balance_bound(c: np.ndarray, grid: _Grid, rig: Rig) -> tuple[float, float]:
    """A lower bound on ``max_t max(|s10|, |s11|)`` for any schedule within the winches' limits.

    ``s11 = c + y`` with ``y = xb1 + xb5`` and ``s10 = s11 − 2 xb3`` (c = d31 − d53). The sums of two
    signals each within ``(B, v, a)`` (travel, speed, acceleration) are exactly the signals within
    ``(2B, 2v, 2a)`` (split any such y in halves), and ``xb3 = 0`` makes ``|s10| = |s11|``; so
    ``min t  s.t.  |c + J y| ≤ t at every sample, y within (2B, 2v, 2a) on the knots`` is the least
    balance any schedule can hold under the winch limits alone: one small LP. Dropping the margins
    and the beam limits can only lower it, so no schedule that also keeps those can do better.
    Returns ``(bound [m], Clarabel's time [s])``.

    Raises:
        SolverError: Clarabel failed.
    """
    nk, J, n = grid.nk, grid.J, grid.J.shape[0]
    w = rig.winch
    ones = sp.csr_matrix(np.ones((n, 1)))
    zero_k = [sp.csr_matrix((m, 1)) for m in (nk, nk - 1, nk - 2)]
    rows, rhs = [], []
    for M, lim, z in ((sp.identity(nk, format="csr"), 2 * w.travel_max_m, zero_k[0]),
                      (grid.speed, 2 * w.speed_max_m_s, zero_k[1]), (grid.accel, 2 * w.accel_max_m_s2, zero_k[2])):
        for sign in (1.0, -1.0):
            rows.append(sp.hstack([sign * M, z]))
            rhs.append(np.full(M.shape[0], lim))
    rows += [sp.hstack([J, -ones]), sp.hstack([-J, -ones])]     # c + J y ≤ t,  −c − J y ≤ t
    rhs += [-c, c]
    q = np.zeros(nk + 1)
    q[-1] = 1.0
    sol = _solve(sp.csc_matrix((nk + 1, nk + 1)), q, sp.vstack(rows, format="csc"), np.concatenate(rhs))
    return float(sol.x[-1]), sol.solve_time_s
