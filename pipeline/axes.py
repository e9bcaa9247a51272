"""The rig's vocabulary: its suspension units, their axes, the state and margin names, and the
axes' limits in input order. Every other module takes these from here.

Each unit ``u`` (ids :data:`UNITS`, left to right in x) has three axes: the beam's x ``xa{u}``
(frame A), the winch's offset ``xb{u}`` along its slider (the unit's global x is ``xa + xb``) and
the slider's z ``za{u}`` (frame A). The input vector (the model's ``u``) orders them unit by unit,
``[xa1, xb1, za1, xa3, xb3, za3, xa5, xb5, za5]`` [m]; :data:`XA`, :data:`XB` and :data:`ZA` are the
index arrays of each kind in it, so that ``u[XA]`` is the beams' x of every unit, left to right.

The model's state (:mod:`gravcomp.mpc.model`) is ``[X1, Z1, X3, Z3, X5, Z5, xb1, xb3, xb5, s10,
s11]``: each unit's global x and z, the offsets, and the two balance states; the collision margins
are ``a1, a2`` (beam against beam) and ``b1, b2`` (unit 3 against beams 1 and 5).
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from gravcomp.pipeline.campaign import Rig

AXIS_KINDS: tuple[str, ...] = ("xa", "xb", "za")
"""Input order within one unit: beam x, winch offset, slider z."""

@dataclass(frozen=True)
class UnitLayout:
    """N suspension units, left to right in x by id, and what follows from N alone: their axes,
    the collision margins, the balance states and the model's state vector.

    With 0-based unit positions j = 0 … N−1 (ids ``units[j]``), the pair (j, j+1) has the
    collision boundary ``f_j`` and, with each unit's global x ``X = xa + xb`` fixed, the gap
    ``D_j = X_{j+1} − X_j − f_j``. The margins (a collision when one is negative):

        a_j        = xa_{j+1} − xa_j − f_j                  = D_j + xb_j − xb_{j+1}    j = 0 … N−2
        left_i     = xa_i + xb_i − xa_{i−1} − f_{i−1}       = D_{i−1} + xb_{i−1}       i = 1 … N−2
        right_i    = xa_{i+1} − xa_i − xb_i − f_i           = D_i − xb_{i+1}           i = 1 … N−2

    (beam against beam; each inner unit against its neighbours' beams: the paper checks the middle
    unit of three against beams 1 and 5 only, and so do we for any N). They are named ``a1 …
    a{N−1}`` and, inner unit by inner unit, left then right, ``b1 … b{2(N−2)}``: for N = 3 the
    paper's ``a1, a2, b1, b2``. The balance states are the differences of neighbouring beam
    margins ``a_j − a_{j+1}`` (j = 0 … N−3), then each inner unit's ``left_i − right_i`` (its
    centring); they are the model's last ``2N − 4`` states, numbered after the ``3N`` unit states
    (``s{3N+1} … s{5N−4}``: ``s10, s11`` for N = 3).
    """

    units: tuple[int, ...]

    def __post_init__(self) -> None:
        ok = (len(self.units) >= 2 and all(isinstance(u, int) and u > 0 for u in self.units)
              and list(self.units) == sorted(set(self.units)))
        if not ok:
            raise ValueError(f"unit ids: at least two distinct positive integers in increasing order, got {self.units}")

    @property
    def n_units(self) -> int:
        return len(self.units)

    @property
    def n_axes(self) -> int:
        """Inputs of the model: three axes per unit."""
        return 3 * self.n_units

    @property
    def xa(self) -> np.ndarray:
        """Input indices of the beams, left to right."""
        return np.arange(0, self.n_axes, 3)

    @property
    def xb(self) -> np.ndarray:
        """Input indices of the winch offsets."""
        return self.xa + 1

    @property
    def za(self) -> np.ndarray:
        """Input indices of the sliders."""
        return self.xa + 2

    @property
    def xa_za(self) -> np.ndarray:
        """Input indices of the beams and sliders, unit by unit (``xa1, za1, xa3, za3, …``)."""
        return np.sort(np.concatenate([self.xa, self.za]))

    @property
    def axis_names(self) -> tuple[str, ...]:
        """The axes in input order: ``xa{u}, xb{u}, za{u}`` unit by unit."""
        return tuple(f"{a}{u}" for u in self.units for a in AXIS_KINDS)

    @property
    def pair_names(self) -> tuple[str, ...]:
        """Each neighbouring pair by its ids, right then left: ``31, 53`` for units 1, 3, 5."""
        return tuple(f"{right}{left}" for left, right in itertools.pairwise(self.units))

    @property
    def n_margins(self) -> int:
        """``N − 1`` beam margins and two per inner unit: ``3N − 5``."""
        return 3 * self.n_units - 5

    @property
    def margin_names(self) -> tuple[str, ...]:
        n = self.n_units
        return (*(f"a{j + 1}" for j in range(n - 1)), *(f"b{j + 1}" for j in range(2 * (n - 2))))

    @property
    def n_states(self) -> int:
        """``2N`` unit positions, ``N`` offsets, ``2N − 4`` balance states: ``5N − 4``."""
        return 5 * self.n_units - 4

    @property
    def balance_names(self) -> tuple[str, ...]:
        first = 3 * self.n_units + 1
        return tuple(f"s{first + j}" for j in range(2 * self.n_units - 4))

    @property
    def state_names(self) -> tuple[str, ...]:
        """``X{u}, Z{u}`` unit by unit, ``xb{u}``, then the balance states."""
        return (*(f"{c}{u}" for u in self.units for c in ("X", "Z")), *(f"xb{u}" for u in self.units),
                *self.balance_names)

    @property
    def offset_state_names(self) -> tuple[str, ...]:
        """The states after the units' positions, offsets then balance, as the logs and metrics
        number them: ``s{2N+1} … s{5N−4}`` (``s7 … s11`` for N = 3)."""
        first = 2 * self.n_units + 1
        return tuple(f"s{first + j}" for j in range(3 * self.n_units - 4))

    def pair_of_margins(self) -> np.ndarray:
        """(3N−5,) the pair (its boundary's column of f) each margin is taken against."""
        return np.asarray(self.margin_offset_maps()[0], dtype=int)

    # ----------------------------------------------------------------- linear maps

    def margin_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """``(M, P)``, (3N−5, 3N) and (3N−5, N−1): margins ``= M u − P f`` for the inputs u in
        input order and the boundaries f of the pairs."""
        n = self.n_units
        xa, xb = self.xa, self.xb
        M = np.zeros((self.n_margins, self.n_axes))
        P = np.zeros((self.n_margins, n - 1))
        for j in range(n - 1):                       # a_j
            M[j, xa[j + 1]], M[j, xa[j]], P[j, j] = 1.0, -1.0, 1.0
        for m, i in enumerate(range(1, n - 1)):      # left_i, right_i
            left, right = n - 1 + 2 * m, n + 2 * m
            M[left, [xa[i], xb[i], xa[i - 1]]] = [1.0, 1.0, -1.0]
            P[left, i - 1] = 1.0
            M[right, [xa[i + 1], xa[i], xb[i]]] = [1.0, -1.0, -1.0]
            P[right, i] = 1.0
        return M, P

    def balance_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """``(L, Q)``, (2N−4, 3N) and (2N−4, N−1): balance states ``= L u − Q f`` (differences of
        the margins' rows, as the class docstring defines them)."""
        M, P = self.margin_maps()
        n = self.n_units
        rows = self.balance_pairs()
        L = np.array([M[a] - M[b] for a, b in rows]).reshape(len(rows), self.n_axes)
        Q = np.array([P[a] - P[b] for a, b in rows]).reshape(len(rows), n - 1)
        return L, Q

    def margin_offset_maps(self) -> tuple[tuple[int, ...], np.ndarray]:
        """``(pair, G)``: with the units' global x fixed, margin m is ``D[pair[m]] + G[m] · xb``
        (G (3N−5, N); for three units :data:`gravcomp.pipeline.collision.MARGIN_PAIR` and
        ``MARGIN_OFFSET_GAIN``)."""
        n = self.n_units
        pair = [*range(n - 1)]
        G = np.zeros((self.n_margins, n))
        for j in range(n - 1):                       # a_j = D_j + xb_j − xb_{j+1}
            G[j, j], G[j, j + 1] = 1.0, -1.0
        for m, i in enumerate(range(1, n - 1)):      # left_i = D_{i−1} + xb_{i−1}, right_i = D_i − xb_{i+1}
            pair += [i - 1, i]
            G[n - 1 + 2 * m, i - 1] = 1.0
            G[n + 2 * m, i + 1] = -1.0
        return tuple(pair), G

    def balance_pairs(self) -> tuple[tuple[int, int], ...]:
        """Each balance state as the difference of two margins (their indices): ``a_j − a_{j+1}``,
        then each inner unit's ``left_i − right_i``."""
        n = self.n_units
        return (*((j, j + 1) for j in range(n - 2)), *((n - 1 + 2 * m, n + 2 * m) for m in range(n - 2)))

    def margins(self, xa: np.ndarray, xb: np.ndarray, f: np.ndarray) -> np.ndarray:
        """(…, 3N−5) the margins [m] from beam x (…, N), offsets (…, N) and boundaries (…, N−1),
        by their definitions (class docstring): the one place the margins are formed."""
        xa, xb, f = (np.asarray(a, dtype=float) for a in (xa, xb, f))
        if xa.ndim == 1 and xb.ndim == 1 and f.ndim == 1:    # one sample (every control step): the same sums
            plus, minus, pair, inner, adds, takes = self._margin_terms
            b = xb[inner]
            return xa[plus] + adds * b - xa[minus] - takes * b - f[pair]
        n = self.n_units
        out = [xa[..., j + 1] - xa[..., j] - f[..., j] for j in range(n - 1)]
        for i in range(1, n - 1):
            out.append(xa[..., i] + xb[..., i] - xa[..., i - 1] - f[..., i - 1])
            out.append(xa[..., i + 1] - xa[..., i] - xb[..., i] - f[..., i])
        return np.stack(out, axis=-1)

    @functools.cached_property
    def _margin_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`margins` of one sample as ``xa[plus] + adds · xb[inner] − xa[minus] − takes ·
        xb[inner] − f[pair]``, term for term in the order the definitions add them (``adds``,
        ``takes`` (3N−5,) are 1 where a margin adds or takes away its inner unit's offset, else 0:
        exact zeros added)."""
        n, nm = self.n_units, self.n_margins
        plus, minus, pair, inner = (np.zeros(nm, dtype=int) for _ in range(4))
        adds, takes = np.zeros(nm), np.zeros(nm)
        for j in range(n - 1):
            plus[j], minus[j], pair[j] = j + 1, j, j
        for m, i in enumerate(range(1, n - 1)):
            left, right = n - 1 + 2 * m, n + 2 * m
            plus[left], minus[left], pair[left], inner[left], adds[left] = i, i - 1, i - 1, i, 1.0
            plus[right], minus[right], pair[right], inner[right], takes[right] = i + 1, i, i, i, 1.0
        return plus, minus, pair, inner, adds, takes

    def gaps(self, xc: np.ndarray, f: np.ndarray) -> np.ndarray:
        """(…, N−1) ``D_j = X_{j+1} − X_j − f_j`` [m] from the units' global x (…, N) and f (…, N−1)."""
        xc = np.asarray(xc, dtype=float)
        return np.diff(xc, axis=-1) - f

    def best_margin(self, xc: np.ndarray, f: np.ndarray, travel_m: float) -> np.ndarray:
        """(…,) the best worst margin [m] any offsets within ``±travel_m`` give, the units' global x
        (…, N) and the boundaries (…, N−1) fixed.

        With t the worst margin, the margins are difference constraints in the offsets x (class
        docstring): ``x_{j+1} − x_j ≤ D_j − t``, ``x_k ≥ lb_k = max(−B, t − D_k)`` (k ≤ N−3, else
        −B) and ``x_k ≤ ub_k = min(B, D_{k−1} − t)`` (k ≥ 2, else B). The constraint graph's only
        cycles run from the origin up to some x_i, along the chain to x_k and back, so t is
        feasible iff ``ub_i − lb_k + Σ_{j=i}^{k−1} (D_j − t) ≥ 0`` for all i ≤ k; each is the
        least of four linear functions of t (the branches of ub and lb), and the largest t is the
        least of their roots. For N = 3: ``B + min(D_0, D_1)``, the paper's closed form.
        """
        D = self.gaps(xc, f) if np.shape(f)[-1:] == (self.n_units - 1,) and np.shape(xc)[-1:] == (self.n_units,) \
            else None
        if D is None:
            raise ValueError(f"xc (…, {self.n_units}) and f (…, {self.n_units - 1}) expected")
        n, B = self.n_units, float(travel_m)
        best = np.full(D.shape[:-1], np.inf)
        cum = np.concatenate([np.zeros((*D.shape[:-1], 1)), np.cumsum(D, axis=-1)], axis=-1)
        for i in range(n):
            for k in range(i, n):
                s = cum[..., k] - cum[..., i]       # Σ_{j=i}^{k−1} D_j
                steps = k - i
                ub = [(B, 0)] + ([(D[..., i - 1], 1)] if i >= 2 else [])
                lb = [(B, 0)] + ([(D[..., k], 1)] if k <= n - 3 else [])
                for c_u, n_u in ub:
                    for c_l, n_l in lb:
                        slope = steps + n_u + n_l
                        if slope:
                            best = np.minimum(best, (c_u + c_l + s) / slope)
        return best

    def best_offsets(self, xc: np.ndarray, f: np.ndarray, travel_m: float) -> tuple[np.ndarray, np.ndarray]:
        """The best worst margin (…,) [m] (:meth:`best_margin`) and offsets (…, N) [m] that reach
        it: the largest solution of the difference constraints at that margin, the shortest paths
        from the origin of their graph, ``x_0 = ub_0``, ``x_k = min(ub_k, x_{k−1} + D_{k−1} − t)``."""
        t = self.best_margin(xc, f, travel_m)
        D = self.gaps(xc, f)
        n, B = self.n_units, float(travel_m)
        x = np.empty((*t.shape, n))
        for k in range(n):
            ub = np.minimum(B, D[..., k - 1] - t) if k >= 2 else np.full(t.shape, B)
            x[..., k] = ub if k == 0 else np.minimum(ub, x[..., k - 1] + D[..., k - 1] - t)
        return t, x


THREE_UNITS = UnitLayout((1, 3, 5))
"""The paper's rig: unit 1 on the left beam, 3 in the middle, 5 on the right: the default of every
layer that takes a layout, and the one the names below are of (the three-unit check's too)."""

UNITS: tuple[int, ...] = THREE_UNITS.units
"""The suspension units, left to right in x."""

AXIS_NAMES: tuple[str, ...] = THREE_UNITS.axis_names
"""The axes in input order: ``xa1, xb1, za1, xa3, …``."""

AXES_BY_KIND: tuple[str, ...] = tuple(f"{a}{u}" for a in ("xa", "za", "xb") for u in UNITS)
"""The same axes grouped by kind, beams, sliders, then winches (the check's tables list them so)."""

N_UNITS = THREE_UNITS.n_units
N_AXES = THREE_UNITS.n_axes
"""Inputs of the model: three axes per unit."""

XA = THREE_UNITS.xa
"""Input indices of the beams, left to right."""
XB = THREE_UNITS.xb
"""Input indices of the winch offsets."""
ZA = THREE_UNITS.za
"""Input indices of the sliders."""
XA_ZA = THREE_UNITS.xa_za
"""Input indices of the beams and sliders, unit by unit (``xa1, za1, xa3, za3, …``)."""

MARGINS: tuple[str, ...] = THREE_UNITS.margin_names
"""The collision margins: beam 1–3 and beam 3–5 (a), unit 3 against beams 1 and 5 (b)."""

BALANCE_STATES: tuple[str, ...] = THREE_UNITS.balance_names
"""The balance states: ``s10 = a1 − a2`` and ``s11 = b1 − b2``."""

N_STATES = THREE_UNITS.n_states
"""States of the extended model: global x and z of each unit, the offsets, the balance states."""

STATE_NAMES: tuple[str, ...] = THREE_UNITS.state_names
"""The extended model's states in order (the paper's states 1–11)."""


BRAKE_ACCEL_SHARE = 0.95
"""Share of an axis's acceleration limit the MPC's braking rows count on (:mod:`gravcomp.mpc.condensed`:
``u + (v_max / a_b) · Δu/T`` within travel, ``a_b`` this share of the limit) [-]: the share the
plan's default ``limit_reserve`` leaves. The plan keeps its winches inside the same envelope, so
that the MPC can follow it up to the travel limits (with 0.8 the MPC could not follow the plan in
1,483 steps of the default campaign, and the plan's balance rose from 635 to 680 mm)."""


@dataclass(frozen=True)
class AxisArrays:
    """Per-axis limits in input order, each (3N,): travel [m], speed [m/s], acceleration [m/s²]."""

    lower: np.ndarray
    upper: np.ndarray
    speed: np.ndarray
    accel: np.ndarray

    @classmethod
    def of(cls, rig: Rig, layout: UnitLayout = THREE_UNITS) -> AxisArrays:
        """The rig's limits of each axis kind, spread over the layout's units (3N each)."""
        arr = {k: np.zeros(layout.n_axes) for k in ("lower", "upper", "speed", "accel")}
        for axes, lim in ((layout.xa, rig.beam), (layout.xb, rig.winch), (layout.za, rig.slider)):
            arr["lower"][axes] = lim.travel_min_m
            arr["upper"][axes] = lim.travel_max_m
            arr["speed"][axes] = lim.speed_max_m_s
            arr["accel"][axes] = lim.accel_max_m_s2
        return cls(**arr)

    def brake_gain(self, period_s: float) -> np.ndarray:
        """(3N,) ``v_max / (a_b T)`` [-] of each axis, ``a_b`` :data:`BRAKE_ACCEL_SHARE` of its
        acceleration limit and T ``period_s`` [s]: the braking rows' weight on an increment
        (``u + g_b Δu`` within travel)."""
        return self.speed / (BRAKE_ACCEL_SHARE * self.accel * period_s)


def global_x(positions: np.ndarray) -> np.ndarray:
    """(…, N) each unit's global x ``xa + xb`` [m] from axis positions (…, 3N) [m] (unit by unit,
    :data:`AXIS_KINDS` within each)."""
    return positions[..., 0::3] + positions[..., 1::3]


def tracked(positions: np.ndarray) -> np.ndarray:
    """(…, 2N) what the rig tracks at axis positions (…, 3N) [m]: each unit's global x ``xa + xb``
    and its slider's z, unit by unit ``[X1, Z1, X2, Z2, …]`` [m] (the order of the reference's
    first 2N states)."""
    p = np.asarray(positions)
    out = np.empty((*p.shape[:-1], 2 * (p.shape[-1] // 3)))
    out[..., 0::2] = global_x(p)
    out[..., 1::2] = p[..., 2::3]
    return out
