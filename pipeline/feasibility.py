"""Pre-campaign feasibility: can the rig follow a reference without its mechanisms colliding?

Given a reference (each unit's global x ``xc_i`` and the sliders' z ``zc_i``, which the rig must
follow exactly), the free quantities are the winch offsets ``xb_i``; beam i sits at
``xa_i = xc_i − xb_i``. With ``d31 = xc3 − xc1 − f31`` and ``d53 = xc5 − xc3 − f53`` the margins of
:mod:`gravcomp.pipeline.collision` become

    a1 = d31 + xb1 − xb3     a2 = d53 + xb3 − xb5     b1 = d31 + xb1     b2 = d53 − xb5

**Closed form.** Over offsets within the slider travel ``|xb_i| ≤ B`` the best worst margin is

    m* = B + min(d31, d53),   at  xb1 = +B, xb3 = 0, xb5 = −B,

because ``min(a1, b1) = d31 + xb1 − max(xb3, 0)`` and ``min(a2, b2) = d53 − xb5 + min(xb3, 0)``:
both rise with ``xb1 = B`` and ``xb5 = −B``, and any ``xb3 ≠ 0`` lowers one without raising the
other. A sample is avoidable iff ``m* ≥ 0``, i.e. ``xc3 − xc1 ≥ f31 − B`` and ``xc5 − xc3 ≥ f53 − B``.

**Balance.** The paper's optimal state ``a1 = a2, b1 = b2, xb3 = 0`` needs
``xb1 + xb5 = d53 − d31``, reachable iff ``|d53 − d31| ≤ 2B``; the deficit is
``max(0, |d53 − d31| − 2B)``. Where it is positive the paper's weights trade tracking for balance.

**Plan.** The offsets the rig follows come from :mod:`gravcomp.pipeline.plan`: margins as large as the rig
allows first, then balance, within every limit less a reserve. A campaign is FEASIBLE when that plan
exists with every margin ≥ the controller's clearance; where the best achievable margin is below the
clearance, or the limits admit no plan, it is NOT FEASIBLE, and the minimum-offset schedule below
locates the windows.

**Schedule.** One sparse QP (Clarabel) over the whole campaign finds offsets that keep every
margin ≥ 0 and respect the winches' travel, speed and acceleration and the beams' travel, speed and
acceleration (rates as per-period differences), while keeping the offsets small and smooth. Since
``b1`` and ``b2`` bind ``xb1`` and ``xb5`` whatever ``xb3`` is, ``xb3 = 0`` is optimal unless beam 3
alone breaks a limit; then ``xb3`` is a variable too. Rows that cannot bind are left out and
the rest are added where the current solution breaks them (constraint generation), until the
solution keeps every row at every sample; it is then the optimum of the full QP. If no schedule
exists, an elastic QP (penalised slack on the margin and beam rows) locates the windows.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TypeVar

import numpy as np
import scipy.sparse as sp

from gravcomp.pipeline.axes import AXES_BY_KIND, UNITS
from gravcomp.pipeline.campaign import AxisLimits, Campaign, PlanSettings, Rig, SupervisorSettings
from gravcomp.pipeline.collision import Boundaries, boundaries, gaps, margins, pair_boundaries
from gravcomp.pipeline.errors import InputError, SolverError
from gravcomp.pipeline.followable import Followed, follow, rate_excess
from gravcomp.pipeline.plan import Plan, plan_offsets, within
from gravcomp.pipeline.qp import Problem, Solution, solve_problem

if TYPE_CHECKING:
    from concurrent.futures import Future

    from gravcomp.pipeline.reference import Reference
    from gravcomp.pipeline.tension import TensionPlan

SCHEDULE_CLEARANCE_M = 1e-6
"""The schedule keeps each margin at least this far above zero, so that the solver's tolerance
cannot leave one negative [m]."""

RATE_WEIGHT_S2 = 0.01
"""Weight of the offsets' speed in the schedule cost, relative to their size [s²]."""

ACCEL_WEIGHT_S4 = 1e-6
"""Weight of the offsets' acceleration in the schedule cost, relative to their size [s⁴]."""

LAZY_TOL_M = 1e-9
"""A row left out of the QP is added when the solution breaks it by more than this [m]."""

LAZY_WINDOW = 100
"""Samples on each side of a broken row that are added with it."""

LAZY_ROUNDS = 12
"""Most constraint-generation rounds."""

ELASTIC_PENALTY = 1e3
"""Cost of one metre of slack on one row of the elastic QP (per sample) [1/m]."""

WINDOW_TOL_M = 1e-6
"""Slack or shortfall below this does not open a window [m]."""

LIMIT_BACKOFF = 1e-6
"""The schedule QP uses every travel, speed and acceleration limit reduced by this fraction, so
that the solver's tolerance cannot put the schedule over a limit [-]."""


# --------------------------------------------------------------------------- closed form


@dataclass(frozen=True)
class Pointwise:
    """Per-sample feasibility of a reference.

    Attributes:
        best_margin_m: (N,) best achievable worst margin over offsets within travel [m].
        limiting_pair: (N,) 0 where the pair 31 (a1/b1) limits, 1 where the pair 53 (a2/b2) does.
        zero_offset_margins_m: (N, 4) margins ``[a1, a2, b1, b2]`` with every offset at 0 [m].
        balance_deficit_m: (N,) how far the balanced state is out of reach [m].
        d31_m, d53_m: (N,) ``xc3 − xc1 − f31`` and ``xc5 − xc3 − f53`` [m].
    """

    best_margin_m: np.ndarray
    limiting_pair: np.ndarray
    zero_offset_margins_m: np.ndarray
    balance_deficit_m: np.ndarray
    d31_m: np.ndarray
    d53_m: np.ndarray


def pointwise(xc: np.ndarray, bounds: Boundaries, travel_m: float) -> Pointwise:
    """Closed-form feasibility at every sample (see the module docstring).

    Args:
        xc: (N, 3) units' global x [m]. bounds: f31, f53. travel_m: slider travel B [m].
    """
    d31, d53 = gaps(xc, bounds.f31, bounds.f53)
    best = travel_m + np.minimum(d31, d53)
    return Pointwise(best_margin_m=best, limiting_pair=(d53 < d31).astype(int),
                     zero_offset_margins_m=np.column_stack([d31, d53, d31, d53]),
                     balance_deficit_m=np.maximum(0.0, np.abs(d53 - d31) - 2.0 * travel_m),
                     d31_m=d31, d53_m=d53)


def best_margin_lp(xc: np.ndarray, f31: float, f53: float, travel_m: float) -> tuple[float, np.ndarray]:
    """The best worst margin at one sample as an LP (Clarabel), for cross-checking the closed form.

    ``max t  s.t.  t ≤ a1, a2, b1, b2;  |xb_i| ≤ B``. Returns ``(t, xb)``.
    """
    d31, d53 = map(float, gaps(xc, f31, f53))
    # variables [xb1, xb3, xb5, t]; rows: t − margin ≤ 0, ±xb ≤ B
    A = np.array([[-1.0, 1.0, 0.0, 1.0],    # t ≤ d31 + xb1 − xb3
                  [0.0, -1.0, 1.0, 1.0],    # t ≤ d53 + xb3 − xb5
                  [-1.0, 0.0, 0.0, 1.0],    # t ≤ d31 + xb1
                  [0.0, 0.0, 1.0, 1.0]])    # t ≤ d53 − xb5
    b = np.array([d31, d53, d31, d53])
    box = np.hstack([np.vstack([np.eye(3), -np.eye(3)]), np.zeros((6, 1))])
    sol = solve_problem(Problem(P=sp.csc_matrix((4, 4)), q=np.array([0.0, 0.0, 0.0, -1.0]),
                                G=sp.csc_matrix(np.vstack([A, box])), h=np.concatenate([b, np.full(6, travel_m)])))
    return float(sol.x[3]), sol.x[:3]


# --------------------------------------------------------------------------- windows


@dataclass(frozen=True)
class Window:
    """A time window where a constraint cannot be kept.

    Attributes:
        start_s, end_s: first and last sample time [s].
        constraint: ``a1/b1``, ``a2/b2`` (no offsets within travel avoid it), ``a1`` … ``b2``,
            ``xa1_travel`` … (the schedule had to break it), ``za3_speed`` … (the reference itself
            exceeds a slider limit) or ``balance`` (the balanced state is out of reach).
        shortfall_m: the worst shortfall in the window [m]; for speed and acceleration rows, the
            excess of the per-period difference (``speed · T``, ``accel · T²``) [m].
        excess: the worst excess in the constraint's own unit (see ``excess_unit``).
        excess_unit: ``m``, ``m/s`` or ``m/s^2``.
    """

    start_s: float
    end_s: float
    constraint: str
    shortfall_m: float
    excess: float
    excess_unit: str

    def as_dict(self) -> dict:
        return {"start_s": self.start_s, "end_s": self.end_s, "constraint": self.constraint,
                "shortfall_m": self.shortfall_m, "excess": self.excess, "excess_unit": self.excess_unit}


def windows_of(t_s: np.ndarray, shortfall: np.ndarray, constraint: str, scale: float = 1.0,
               unit: str = "m") -> list[Window]:
    """Contiguous runs where ``shortfall > WINDOW_TOL_M``; ``excess = shortfall / scale``."""
    bad = shortfall > WINDOW_TOL_M
    if not bad.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(np.int8), [0]])))
    out = []
    for a, b in zip(edges[0::2], edges[1::2], strict=True):
        worst = float(shortfall[a:b].max())
        out.append(Window(float(t_s[a]), float(t_s[min(b, len(t_s)) - 1]), constraint, worst,
                          worst / scale, unit))
    return out


# --------------------------------------------------------------------------- schedule QP


@dataclass(frozen=True)
class _Family:
    """Rows ``Σ coef · (Δ^order xb_unit)[k] ≤ rhs[k]``, k = 0 … N − 1 − order."""

    name: str
    terms: tuple[tuple[int, float], ...]
    order: int
    rhs: np.ndarray
    soft: bool
    scale: float = 1.0
    unit: str = "m"

    def values(self, xb: np.ndarray) -> np.ndarray:
        # np.asarray: without terms, the sum is the int 0 (a 0-d array here)
        return np.asarray(sum(coef * np.diff(xb[:, u], self.order) for u, coef in self.terms))


_STENCIL = {0: (1.0,), 1: (-1.0, 1.0), 2: (1.0, -2.0, 1.0)}


def _families(xc: np.ndarray, point: Pointwise, rig: Rig, free: tuple[int, ...]) -> list[_Family]:
    """Every row family of the schedule QP, for the free units (indices into (1, 3, 5))."""
    T = rig.period_s * (1.0 - LIMIT_BACKOFF)  # per-period steps slightly inside the limits
    c = SCHEDULE_CLEARANCE_M
    d31, d53 = point.d31_m, point.d53_m
    shrink = 1.0 - LIMIT_BACKOFF

    def terms(*pairs: tuple[int, float]) -> tuple[tuple[int, float], ...]:
        return tuple(p for p in pairs if p[0] in free)

    fams = [_Family("b1", terms((0, -1.0)), 0, d31 - c, True),
            _Family("b2", terms((2, 1.0)), 0, d53 - c, True)]
    if 1 in free:  # with xb3 = 0, a1 ≡ b1 and a2 ≡ b2
        fams += [_Family("a1", terms((0, -1.0), (1, 1.0)), 0, d31 - c, True),
                 _Family("a2", terms((1, -1.0), (2, 1.0)), 0, d53 - c, True)]
    n = len(xc)
    for u in free:
        name = f"xb{UNITS[u]}"
        w: AxisLimits = rig.winch
        fams += [_Family(f"{name}_travel", ((u, 1.0),), 0, np.full(n, w.travel_max_m * shrink), False),
                 _Family(f"{name}_travel", ((u, -1.0),), 0, np.full(n, -w.travel_min_m * shrink), False),
                 _Family(f"{name}_speed", ((u, 1.0),), 1, np.full(n - 1, w.speed_max_m_s * T), False, T, "m/s"),
                 _Family(f"{name}_speed", ((u, -1.0),), 1, np.full(n - 1, w.speed_max_m_s * T), False, T, "m/s"),
                 _Family(f"{name}_accel", ((u, 1.0),), 2, np.full(n - 2, w.accel_max_m_s2 * T * T), False,
                         T * T, "m/s^2"),
                 _Family(f"{name}_accel", ((u, -1.0),), 2, np.full(n - 2, w.accel_max_m_s2 * T * T), False,
                         T * T, "m/s^2")]
        beam = rig.beam
        x = xc[:, u]
        name = f"xa{UNITS[u]}"
        dx, ddx = np.diff(x), np.diff(x, 2)
        # xa = xc − xb within the beam's travel, speed and acceleration limits
        lo, hi = beam.travel_min_m, beam.travel_max_m
        lo, hi = lo + LIMIT_BACKOFF * (hi - lo), hi - LIMIT_BACKOFF * (hi - lo)
        fams += [_Family(f"{name}_travel", ((u, -1.0),), 0, hi - x, True),
                 _Family(f"{name}_travel", ((u, 1.0),), 0, x - lo, True),
                 _Family(f"{name}_speed", ((u, 1.0),), 1, beam.speed_max_m_s * T + dx, True, T, "m/s"),
                 _Family(f"{name}_speed", ((u, -1.0),), 1, beam.speed_max_m_s * T - dx, True, T, "m/s"),
                 _Family(f"{name}_accel", ((u, 1.0),), 2, beam.accel_max_m_s2 * T * T + ddx, True, T * T,
                         "m/s^2"),
                 _Family(f"{name}_accel", ((u, -1.0),), 2, beam.accel_max_m_s2 * T * T - ddx, True, T * T,
                         "m/s^2")]
    return fams


def _initial_mask(fam: _Family, B: float) -> np.ndarray:
    """Rows of the family that could bind within the travel box (the rest are implied)."""
    reach = sum(abs(coef) for _, coef in fam.terms) * B * (2.0 ** fam.order)
    if fam.order == 0 and fam.name[0] in "ab":
        return fam.rhs < reach
    return np.zeros(len(fam.rhs), dtype=bool)


@dataclass(frozen=True)
class Schedule:
    """An offset schedule over the whole campaign.

    Attributes:
        xb: (N, 3) winch offsets [m] (units 1, 3, 5). xa: (N, 3) beam x [m].
        margins: (N, 4) ``[a1, a2, b1, b2]`` along the schedule [m].
        found: True when every constraint is kept (no slack was needed).
        windows: where the elastic schedule needed slack (empty when found).
        free_units: units whose offset was a variable.
        rounds: constraint-generation rounds. rows: rows in the last QP. variables: its size.
        iterations: Clarabel iterations summed over rounds. solve_time_s: Clarabel time [s].
        wall_time_s: schedule time including assembly [s].
        worst_violation: largest excess of any row over its bound in the final schedule [m].
    """

    xb: np.ndarray
    xa: np.ndarray
    margins: np.ndarray
    found: bool
    windows: list[Window]
    free_units: tuple[int, ...]
    rounds: int
    rows: int
    variables: int
    iterations: int
    solve_time_s: float
    wall_time_s: float
    worst_violation: float


def _assemble(fams: list[_Family], masks: list[np.ndarray], free: tuple[int, ...], n: int,
              elastic: bool) -> tuple[sp.csc_matrix, np.ndarray, list[tuple[int, np.ndarray]]]:
    """Stack the active rows; in elastic mode, one slack column per active soft row."""
    col = {u: j * n for j, u in enumerate(free)}
    rows, cols, vals, rhs = [], [], [], []
    soft_rows: list[tuple[int, np.ndarray, int]] = []  # (family index, its active k, their first row)
    r0 = 0
    for fi, (fam, mask) in enumerate(zip(fams, masks, strict=True)):
        ks = np.flatnonzero(mask)
        if ks.size == 0 or not fam.terms:
            continue
        m = ks.size
        for u, coef in fam.terms:
            for offset, s in enumerate(_STENCIL[fam.order]):
                rows.append(r0 + np.arange(m))
                cols.append(col[u] + ks + offset)
                vals.append(np.full(m, coef * s))
        rhs.append(fam.rhs[ks])
        if elastic and fam.soft:
            soft_rows.append((fi, ks, r0))
        r0 += m
    nvar = len(free) * n
    if not rows:
        return sp.csc_matrix((0, nvar)), np.zeros(0), []
    A = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(r0, nvar))
    b = np.concatenate(rhs)
    if soft_rows:
        ns = sum(ks.size for _, ks, _ in soft_rows)
        srow = np.concatenate([r + np.arange(ks.size) for _, ks, r in soft_rows])
        S = sp.csc_matrix((-np.ones(ns), (srow, np.arange(ns))), shape=(r0, ns))
        A = sp.vstack([sp.hstack([A, S]), sp.hstack([sp.csc_matrix((ns, nvar)), -sp.identity(ns)])], format="csc")
        b = np.concatenate([b, np.zeros(ns)])
    return A, b, [(fi, ks) for fi, ks, _ in soft_rows]


def _cost(n: int, count: int, T: float) -> sp.csc_matrix:
    """P of ``Σ xb² + w_v Σ (Δxb/T)² + w_a Σ (Δ²xb/T²)²`` for ``count`` unit blocks of n samples."""
    d1 = sp.diags([-np.ones(n - 1), np.ones(n - 1)], [0, 1], shape=(n - 1, n))
    d2 = sp.diags([np.ones(n - 2), -2 * np.ones(n - 2), np.ones(n - 2)], [0, 1, 2], shape=(n - 2, n))
    block = 2.0 * (sp.identity(n) + RATE_WEIGHT_S2 / T**2 * (d1.T @ d1) + ACCEL_WEIGHT_S4 / T**4 * (d2.T @ d2))
    return sp.block_diag([block] * count, format="csc")


def _extract(x: np.ndarray, free: tuple[int, ...], n: int) -> np.ndarray:
    """(N, 3) offsets from the QP's variables (units not free stay at 0)."""
    xb = np.zeros((n, 3))
    for j, u in enumerate(free):
        xb[:, u] = x[j * n:(j + 1) * n]
    return xb


def _generate(fams: list[_Family], free: tuple[int, ...], n: int, rig: Rig, elastic: bool):
    """Constraint generation: solve, add the rows the solution breaks, until it breaks none.

    Returns ``(solution, offsets, masks, soft rows, shape of A, rounds, iterations, solve_time_s)``.

    Raises:
        SolverError: Clarabel failed (``PrimalInfeasible`` when the hard rows admit no schedule).
    """
    masks = [_initial_mask(f, rig.slider_travel_m) for f in fams]
    P0 = _cost(n, len(free), rig.period_s)
    iterations, solve_time = 0, 0.0
    for rounds in range(1, LAZY_ROUNDS + 1):  # noqa: B007 (returned)
        A, b, soft = _assemble(fams, masks, free, n, elastic)
        ns = A.shape[1] - P0.shape[0]
        P = sp.block_diag([P0, sp.csc_matrix((ns, ns))], format="csc") if ns else P0
        q = np.concatenate([np.zeros(P0.shape[0]), np.full(ns, ELASTIC_PENALTY)])
        if A.shape[0] == 0:  # nothing can bind: the smallest offsets are none at all
            sol = Solution(x=np.zeros(P.shape[0]), z=np.zeros(0), found=True, status="Solved", iterations=0,
                           solve_time_s=0.0, objective=0.0)
        else:
            sol = solve_problem(Problem(P=P, q=q, G=A, h=b))
        iterations += sol.iterations
        solve_time += sol.solve_time_s
        xb = _extract(sol.x, free, n)
        grown = False
        for fam, mask in zip(fams, masks, strict=True):
            broken = (fam.values(xb) - fam.rhs > LAZY_TOL_M) & ~mask
            if broken.any():
                grown = True
                mask |= within(broken, LAZY_WINDOW)
        if not grown:
            break
    return sol, xb, masks, soft, A.shape, rounds, iterations, solve_time


def offset_schedule(t_s: np.ndarray, xc: np.ndarray, point: Pointwise, rig: Rig) -> Schedule:
    """The offset schedule QP (see the module docstring).

    Args:
        t_s: (N,) sample times [s]. xc: (N, 3) units' global x [m]. point: the closed form.
    """
    start = time.perf_counter()
    n = len(xc)
    zero = np.zeros((n, 3))
    beam3 = [f for f in _families(xc, point, rig, (1,)) if f.name.startswith("xa3")]
    free = (0, 1, 2) if any(np.any(f.values(zero) > f.rhs + LAZY_TOL_M) for f in beam3) else (0, 2)
    fams = _families(xc, point, rig, free)
    elastic = bool(np.any(point.best_margin_m < SCHEDULE_CLEARANCE_M))
    try:
        result = _generate(fams, free, n, rig, elastic)
    except SolverError as exc:
        if elastic or exc.status not in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
            raise
        elastic = True
        result = _generate(fams, free, n, rig, elastic)
    sol, xb, masks, soft, shape, rounds, iterations, solve_time = result

    # what the schedule breaks: slack on the soft rows of the elastic QP, any row left broken
    shortfall: dict[str, np.ndarray] = {}
    units: dict[str, tuple[float, str]] = {}
    worst = 0.0
    slack = sol.x[len(free) * n:]
    pos = 0
    for fi, ks in soft:
        fam = fams[fi]
        full = shortfall.setdefault(fam.name, np.zeros(n))
        full[ks] = np.maximum(full[ks], slack[pos:pos + ks.size])
        units[fam.name] = (fam.scale, fam.unit)
        pos += ks.size
    for fi, fam in enumerate(fams):
        excess = fam.values(xb) - fam.rhs
        if elastic and fam.soft:
            excess = np.where(masks[fi], 0.0, excess)  # covered by slack
        worst = max(worst, float(excess.max(initial=0.0)))
        if np.any(excess > WINDOW_TOL_M):
            full = shortfall.setdefault(fam.name, np.zeros(n))
            full[: len(excess)] = np.maximum(full[: len(excess)], excess)
            units[fam.name] = (fam.scale, fam.unit)
    windows = [w for name, values in shortfall.items() for w in windows_of(t_s, values, name, *units[name])]
    windows.sort(key=lambda w: (w.start_s, w.constraint))
    xa = xc - xb
    return Schedule(xb=xb, xa=xa, margins=margins(xa, xb, point_f31(point, xc), point_f53(point, xc)),
                    found=not windows, windows=windows, free_units=free, rounds=rounds, rows=shape[0],
                    variables=shape[1], iterations=iterations, solve_time_s=solve_time,
                    wall_time_s=time.perf_counter() - start, worst_violation=worst)


def point_f31(point: Pointwise, xc: np.ndarray) -> np.ndarray:
    """f31 recovered from the closed form: ``xc3 − xc1 − d31`` [m]."""
    return xc[:, 1] - xc[:, 0] - point.d31_m


def point_f53(point: Pointwise, xc: np.ndarray) -> np.ndarray:
    """f53 recovered from the closed form: ``xc5 − xc3 − d53`` [m]."""
    return xc[:, 2] - xc[:, 1] - point.d53_m


# --------------------------------------------------------------------------- the whole check

"""The nine rig axes: beams ``xa``, sliders ``za``, winches ``xb``, for units 1, 3, 5."""


def _axis_limits(rig: Rig, axis: str) -> AxisLimits:
    return {"xa": rig.beam, "za": rig.slider, "xb": rig.winch}[axis[:2]]


@dataclass(frozen=True)
class Feasibility:
    """The feasibility of a reference on a rig (what ``gravcomp check`` reports).

    Attributes:
        feasible: the plan keeps every margin ≥ ``clearance_m`` within every axis limit.
        t_s: (N,) sample times [s]. xc, zc: (N, 3) units' x and z [m]. bounds: f31, f53.
        point: the closed form per sample. schedule: the offsets the rig follows (the plan's when
            there is one, else the elastic minimum-offset schedule that locates the windows).
        plan: the optimal-avoidance plan (None when the limits admit none).
        clearance_m: the margin every sample must keep for FEASIBLE [m].
        windows: where the reference cannot be followed (closed form, schedule slack, or a
            slider limit broken by the reference itself).
        balance_windows: where the balanced state is out of reach (tracking would be traded).
        zero_offset_windows: where offsets held at zero would collide (avoidance is needed).
        peak_speed_m_s, peak_accel_m_s2: per axis along the schedule (per-period differences).
        gravity: the cables' tension plan (:mod:`gravcomp.pipeline.tension`; None: not computed,
            or the URDF has no inertias). ``feasible`` is the collision check's; the report is NOT
            FEASIBLE too where a tension leaves its limits (:attr:`gravity_feasible`).
        followed: the reference as the rig can follow it, where a unit's own x motion breaks its
            beam's limits (:mod:`gravcomp.pipeline.followable`; None: as given). The plan, its
            schedule and the peaks are along it; the margins and windows are the reference's.
    """

    feasible: bool
    t_s: np.ndarray
    xc: np.ndarray
    zc: np.ndarray
    bounds: Boundaries
    point: Pointwise
    schedule: Schedule
    windows: list[Window]
    balance_windows: list[Window]
    zero_offset_windows: list[Window]
    peak_speed_m_s: dict[str, float]
    peak_accel_m_s2: dict[str, float]
    limits: dict[str, AxisLimits]
    travel_used_m: dict[str, float]
    plan: Plan | None = None
    clearance_m: float = 0.0
    wall_time_s: float = field(default=0.0)
    gravity: TensionPlan | None = None
    followed: Followed | None = None

    @property
    def gravity_feasible(self) -> bool:
        """No tension at its upper limit nor faster than its rate limit (True without a plan)."""
        return self.gravity is None or not self.gravity.windows()

    @property
    def min_margin_m(self) -> float:
        return float(self.point.best_margin_m.min())

    @property
    def min_margin_index(self) -> int:
        return int(np.argmin(self.point.best_margin_m))

    @property
    def min_margin_constraint(self) -> str:
        return ("a1/b1", "a2/b2")[int(self.point.limiting_pair[self.min_margin_index])]

    @property
    def schedule_min_margin_m(self) -> float:
        return float(self.schedule.margins.min())

    @property
    def f_m(self) -> np.ndarray:
        """(K, 2) the boundaries ``[f31, f53]`` [m], as :attr:`UnitsCheck.f_m` has them."""
        return np.column_stack([self.bounds.f31, self.bounds.f53])

    @property
    def zero_offset_margins_m(self) -> np.ndarray:
        """(K, 4) the margins with every offset at zero [m]."""
        return self.point.zero_offset_margins_m

    @property
    def first_offsets_m(self) -> np.ndarray:
        """(3,) the offsets the schedule starts on [m] (where zero offsets would collide at once)."""
        return self.schedule.xb[0]


def axis_positions(xc: np.ndarray, zc: np.ndarray, xb: np.ndarray) -> dict[str, np.ndarray]:
    """(N,) position of every axis: beams ``xc − xb``, sliders ``zc``, winches ``xb`` [m]."""
    out = {}
    for i, u in enumerate(UNITS):
        out[f"xa{u}"] = xc[:, i] - xb[:, i]
        out[f"za{u}"] = zc[:, i]
        out[f"xb{u}"] = xb[:, i]
    return {name: out[name] for name in AXES_BY_KIND}


def _rate_windows(t_s: np.ndarray, r: np.ndarray, lim: AxisLimits, name: str, T: float) -> list[Window]:
    """Windows where one coordinate of the reference (N,) [m] breaks an axis's speed or
    acceleration limit by itself (``name_speed``, ``name_accel``; :func:`rate_excess`)."""
    speed, accel = rate_excess(r, lim, T)
    return (windows_of(t_s[1:], speed, f"{name}_speed", T, "m/s")
            + windows_of(t_s[1:-1], accel, f"{name}_accel", T * T, "m/s^2"))


def _slider_windows(t_s: np.ndarray, zc: np.ndarray, rig: Rig, units: tuple[int, ...] = UNITS) -> list[Window]:
    """Windows where the reference's own slider motion breaks a slider limit."""
    lim = rig.slider
    out: list[Window] = []
    for i, u in enumerate(units):
        z = zc[:, i]
        travel = np.maximum(z - lim.travel_max_m, lim.travel_min_m - z)
        out += windows_of(t_s, travel, f"za{u}_travel")
        out += _rate_windows(t_s, z, lim, f"za{u}", rig.period_s)
    return out


def _unit_windows(t_s: np.ndarray, xc: np.ndarray, rig: Rig, units: tuple[int, ...] = UNITS) -> list[Window]:
    """Windows where a unit's own x motion breaks its beam's speed or acceleration limit
    (``xc3_speed``, ``xc3_accel``): the rig follows it at its limits there
    (:mod:`gravcomp.pipeline.followable`)."""
    out: list[Window] = []
    for i, u in enumerate(units):
        out += _rate_windows(t_s, xc[:, i], rig.beam, f"xc{u}", rig.period_s)
    return out


def _plan_schedule(plan: Plan) -> Schedule:
    """The plan as the schedule the rig follows."""
    return Schedule(xb=plan.xb, xa=plan.xa, margins=plan.margins, found=True, windows=[], free_units=(0, 1, 2),
                    rounds=plan.rounds, rows=plan.rows, variables=plan.variables, iterations=plan.iterations,
                    solve_time_s=plan.solve_time_s, wall_time_s=plan.wall_time_s, worst_violation=0.0)


def check_feasibility(t_s: np.ndarray, position: np.ndarray, velocity: np.ndarray, rig: Rig,
                      plan: PlanSettings | None = None, clearance_m: float = 0.0,
                      supervisor: SupervisorSettings | None = None,
                      on_solve: Callable[[], None] | None = None) -> Feasibility:
    """Feasibility of a reference: closed form per sample, the plan, axis limits.

    Args:
        t_s: (N,) sample times [s], uniform at the rig period.
        position, velocity: (N, 3, 3) interface positions [m] and velocities [m/s] in frame A
            (units 1, 3, 5; x, y, z). The sliders follow z exactly, the units follow x exactly.
        plan: the campaign's ``[plan]`` (None: the defaults).
        clearance_m: every margin must be ≥ this for FEASIBLE (the controller's clearance) [m].
        supervisor: the interlock's ``[supervisor]`` (the plan's winches slow near a small margin,
            :func:`gravcomp.pipeline.plan.plan_offsets`; None: not).
        on_solve: called as the plan's QP starts solving (:func:`~gravcomp.pipeline.plan.plan_offsets`).
    """
    start = time.perf_counter()
    xc = position[:, :, 0]
    zc = position[:, :, 2]
    bounds = boundaries(zc, velocity[:, :, 2], rig)
    point = pointwise(xc, bounds, rig.slider_travel_m)
    settings = plan or PlanSettings()
    followed = follow(t_s, position, velocity, rig, settings.limit_reserve, UNITS)
    # the plan is the rig's: along the reference as the rig can follow it (x; z as given)
    x_rig = xc if followed is None else followed.position[:, :, 0]
    plan_status = "Solved"
    try:
        planned: Plan | None = plan_offsets(t_s, x_rig, np.column_stack([bounds.f31, bounds.f53]), rig,
                                            settings, clearance_m, supervisor=supervisor, on_solve=on_solve)
    except SolverError as exc:   # no plan: the elastic schedule locates the windows
        planned, plan_status = None, exc.status
    schedule = _plan_schedule(planned) if planned is not None else offset_schedule(t_s, xc, point, rig)
    windows = []
    for pair, name in ((0, "a1/b1"), (1, "a2/b2")):
        short = np.where(point.limiting_pair == pair, clearance_m - point.best_margin_m, 0.0)
        windows += windows_of(t_s, short, name)
    windows += schedule.windows + _slider_windows(t_s, zc, rig) + _unit_windows(t_s, xc, rig)
    if planned is None and not windows:   # the solver failed short of a reason: never FEASIBLE without a plan
        windows.append(Window(float(t_s[0]), float(t_s[-1]), f"plan ({plan_status})", 0.0, 0.0, "m"))
    windows.sort(key=lambda w: (w.start_s, w.constraint))
    zero_short = np.maximum(0.0, -point.zero_offset_margins_m.min(axis=1))
    positions = axis_positions(x_rig if planned is not None else xc, zc, schedule.xb)
    T = rig.period_s
    peak_speed = {a: float(np.abs(np.diff(p)).max() / T) for a, p in positions.items()}
    peak_accel = {a: float(np.abs(np.diff(p, 2)).max() / T**2) for a, p in positions.items()}
    return Feasibility(
        feasible=not windows, t_s=t_s, xc=xc, zc=zc, bounds=bounds, point=point, schedule=schedule,
        windows=windows, balance_windows=windows_of(t_s, point.balance_deficit_m, "balance"),
        zero_offset_windows=windows_of(t_s, zero_short, "zero offsets"),
        peak_speed_m_s=peak_speed, peak_accel_m_s2=peak_accel,
        limits={a: _axis_limits(rig, a) for a in AXES_BY_KIND},
        travel_used_m={f"xb{u}": float(np.abs(schedule.xb[:, i]).max()) for i, u in enumerate(UNITS)},
        plan=planned, clearance_m=clearance_m, wall_time_s=time.perf_counter() - start, followed=followed)


def check_campaign(campaign: Campaign, reference: Reference, beside: Sequence[Beside] = ()) -> Feasibility:
    """:func:`check_feasibility` of a campaign's reference with its ``[plan]`` and clearance, and
    its tension plan (computed beside the plan's QP, then each of ``beside`` called with it:
    :func:`_with_tensions`).

    Raises:
        InputError: the solver failed on the schedule even without the plan (naming the campaign's
            ``[plan]`` and ``[rig]`` tables, whose limits pose the problem, and the solver's status).
    """
    campaign.require_three_units("the feasibility check")

    def check(on_solve: Callable[[], None] | None) -> Feasibility:
        try:
            return check_feasibility(reference.t_s, reference.position, reference.velocity, campaign.rig,
                                     campaign.plan, campaign.controller.clearance_m, campaign.supervisor,
                                     on_solve=on_solve)
        except SolverError as exc:
            raise InputError(campaign.path, "[plan], [rig]", f"limits under which the offset schedule can be "
                             f"solved ({exc})") from None

    return _with_tensions(campaign, reference, check, beside)


_Check = TypeVar("_Check", "Feasibility", "UnitsCheck")

Beside = Callable[["TensionPlan | None"], object]
"""A caller's work beside the plan's QP, called with the reference's tension plan (None: no plan;
``gravcomp check`` draws the report's figures that do not depend on the plan there)."""


def _after(work: Beside, tensions: Future[TensionPlan | None]) -> object:
    """``work`` called with the tension plan ``tensions`` computes (done by then: the same one worker)."""
    return work(tensions.result())


def _with_tensions(campaign: Campaign, reference: Reference, check: Callable[[Callable[[], None] | None], _Check],
                   beside: Sequence[Beside]) -> _Check:
    """``check(on_solve)`` with the reference's tension plan as its ``gravity``; the tension plan
    and then each of ``beside`` called with it (a caller's own work: ``gravcomp check`` draws the
    report's figures that do not depend on the plan there) run in a thread started as the plan's
    QP starts solving (``on_solve``: Clarabel releases the GIL while it solves; started earlier,
    they slowed the QP's assembly by as much as they took), or after the check where no QP was
    solved or the campaign is longer than :data:`~gravcomp.pipeline.plan.BESIDE_MAX_SAMPLES` (the
    two memory peaks would add up). An exception of ``beside`` is raised here."""
    from concurrent.futures import ThreadPoolExecutor

    from gravcomp.pipeline.plan import BESIDE_MAX_SAMPLES
    from gravcomp.pipeline.reference import tension_plan

    # one thread, one item after the other, beside the QP's and the bound LP's (a thread each
    # slowed the QP by 0.3–0.6 s on two cores)
    with ThreadPoolExecutor(max_workers=1) as pool:
        gravity: list[Future[TensionPlan | None]] = []
        others: list[Future[object]] = []

        def start() -> None:
            if not gravity:
                gravity.append(pool.submit(tension_plan, reference, campaign))
                # the one worker runs them after the tension plan: its result is there
                others.extend(pool.submit(_after, w, gravity[0]) for w in beside)

        try:
            result = check(start if len(reference.t_s) <= BESIDE_MAX_SAMPLES else None)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)    # what has not started is dropped
            raise
        start()      # where no QP was solved, or on a long campaign: after it
        tensions = gravity[0].result()     # its error first (a bad rig is one line, exit 2)
        for f in others:
            f.result()
        return dataclasses.replace(result, gravity=tensions)


@dataclass(frozen=True)
class UnitsCheck:
    """The check of a reference for any number of units: per sample, what the rig allows at best,
    and the offset plan over the campaign (:func:`gravcomp.pipeline.plan.plan_offsets`).

    It is the N-unit counterpart of :class:`Feasibility` (which is written for three units and
    also carries the elastic schedule and the balance bound); where no plan exists the windows of
    the best margin below the clearance say where and by how much.

    Attributes:
        units: the unit ids. t_s: (K,) [s]. f_m: (K, N−1) the pairs' collision boundaries [m].
        best_margin_m: (K,) the best worst margin any offsets within the travel give [m].
        best_offsets_m: (K, N) offsets that reach it [m].
        zero_offset_margins_m: (K, 3N−5) the margins with every offset at zero [m], named by
            :attr:`gravcomp.pipeline.axes.UnitLayout.margin_names`.
        clearance_m: the margin asked for [m].
        plan: the offset plan (None: the limits admit none; ``plan_status`` says why).
        windows: where the best margin is below the clearance, or the reference breaks a slider
            limit (the plan's own shortfalls on its target are in ``plan.shortfall_windows``).
            feasible: a plan exists and there is no window.
        min_margin_m, min_margin_t_s: the least best margin and when.
        gravity: the cables' tension plan (as :attr:`Feasibility.gravity`).
        followed: the reference as the rig can follow it (as :attr:`Feasibility.followed`): the
            plan is along it.
    """

    units: tuple[int, ...]
    t_s: np.ndarray
    f_m: np.ndarray
    best_margin_m: np.ndarray
    best_offsets_m: np.ndarray
    zero_offset_margins_m: np.ndarray
    clearance_m: float
    plan: Plan | None
    plan_status: str
    windows: tuple[Window, ...]
    feasible: bool
    min_margin_m: float
    min_margin_t_s: float
    gravity: TensionPlan | None = None
    followed: Followed | None = None

    @property
    def gravity_feasible(self) -> bool:
        """No tension at its upper limit nor faster than its rate limit (True without a plan)."""
        return self.gravity is None or not self.gravity.windows()

    @property
    def first_offsets_m(self) -> np.ndarray:
        """(N,) the offsets the plan starts on, else the first sample's best ones [m]."""
        return self.plan.xb[0] if self.plan is not None else self.best_offsets_m[0]

    @property
    def needs_avoidance(self) -> bool:
        """Zero offsets collide somewhere."""
        return bool(self.zero_offset_margins_m.min() < 0)

    @property
    def zero_offset_windows(self) -> list[Window]:
        """Where zero offsets collide, and by how much."""
        return windows_of(self.t_s, np.maximum(0.0, -self.zero_offset_margins_m.min(axis=1)), "zero offsets")


def check_units(reference: Reference, rig: Rig, settings: PlanSettings | None = None, clearance_m: float = 0.0,
                plan: bool = True, supervisor: SupervisorSettings | None = None,
                on_solve: Callable[[], None] | None = None) -> UnitsCheck:
    """Per sample, the best worst margin over the winch offsets for the reference's units
    (:meth:`gravcomp.pipeline.axes.UnitLayout.best_offsets`), the offsets that reach it and the
    margins with every offset at zero; then (``plan``) the offset plan over the campaign, along the
    reference as the rig can follow it (``supervisor``, ``on_solve``: as :func:`check_feasibility`'s)."""
    lay = reference.layout
    xc = reference.position[:, :, 0]
    f = pair_boundaries(reference.position[:, :, 2], reference.velocity[:, :, 2], rig)
    best, offsets = lay.best_offsets(xc, f, rig.slider_travel_m)
    zero = lay.margins(xc, np.zeros_like(xc), f)
    k = int(np.argmin(best))
    settings = settings or PlanSettings()
    followed = follow(reference.t_s, reference.position, reference.velocity, rig, settings.limit_reserve, lay.units)
    # the plan is the rig's: along the reference as the rig can follow it (x; z as given)
    x_rig = xc if followed is None else followed.position[:, :, 0]
    planned, status = None, "not asked for"
    if plan:
        try:
            planned, status = plan_offsets(reference.t_s, x_rig, f, rig, settings, clearance_m,
                                           bound=False, units=lay, supervisor=supervisor, on_solve=on_solve), \
                "Solved"
        except SolverError as exc:
            status = exc.status
    windows = windows_of(reference.t_s, clearance_m - best, "best margin")
    windows += _slider_windows(reference.t_s, reference.position[:, :, 2], rig, lay.units)
    windows += _unit_windows(reference.t_s, xc, rig, lay.units)
    if planned is None and not windows:   # never FEASIBLE without a plan
        windows.append(Window(float(reference.t_s[0]), float(reference.t_s[-1]), f"plan ({status})", 0.0, 0.0, "m"))
    return UnitsCheck(units=lay.units, t_s=reference.t_s, f_m=f, best_margin_m=best, best_offsets_m=offsets,
                      zero_offset_margins_m=zero, clearance_m=clearance_m, plan=planned, plan_status=status,
                      windows=tuple(sorted(windows, key=lambda w: w.start_s)),
                      feasible=bool(planned is not None and not windows), min_margin_m=float(best[k]),
                      min_margin_t_s=float(reference.t_s[k]), followed=followed)


def check_campaign_units(campaign: Campaign, reference: Reference, beside: Sequence[Beside] = ()
                         ) -> UnitsCheck:
    """:func:`check_units` of a campaign's reference with its ``[plan]``, clearance and tension plan
    (``beside``: as :func:`check_campaign`'s)."""
    return _with_tensions(campaign, reference,
                          lambda on_solve: check_units(reference, campaign.rig, campaign.plan,
                                                       campaign.controller.clearance_m,
                                                       supervisor=campaign.supervisor, on_solve=on_solve), beside)


Check = Feasibility | UnitsCheck
"""What a rehearsal needs of a check: the boundaries ``f_m``, the ``plan``, the margins with zero
offsets and the offsets to start on where those collide. :class:`Feasibility` for the paper's three
units (with the elastic schedule and the balance bound), :class:`UnitsCheck` for any number."""
