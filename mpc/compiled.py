"""The margins and the MPC's states of one sample, compiled (numba), for the control step's hot paths.

:meth:`gravcomp.pipeline.axes.UnitLayout.margins` is the one place the margins are defined; this
is its one-sample form term for term (``xa[plus] + adds · xb[inner] − xa[minus] − takes · xb[inner]
− f[pair]``, :attr:`~gravcomp.pipeline.axes.UnitLayout._margin_terms`), so both give the same
margins to the bit (tested), read straight from the axis vector ``q`` (3N,) ``[xa1, xb1, za1, …]``
[m] through the layout's index arrays, with no copies. The states
(:meth:`gravcomp.mpc.controller.MPCController.state`) are built from them here, in the same file:
a kernel calls only kernels of its own module, since numba's cache does not notice that a kernel
of another file has changed (numba issue 1833: the caller's cached code would keep the old one).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from gravcomp.pipeline.axes import UnitLayout

MarginTerms = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""``(XA, XB, plus, minus, pair, inner, adds, takes)``: what :func:`sample_margins` takes after ``q``, ``f``."""


def margin_terms(layout: UnitLayout) -> MarginTerms:
    """The index and weight arrays :func:`sample_margins` takes after ``q`` and ``f``, for ``layout``."""
    return (layout.xa, layout.xb, *layout._margin_terms)


@njit(cache=True)
def sample_margins(q: np.ndarray, f: np.ndarray, XA: np.ndarray, XB: np.ndarray, plus: np.ndarray,
                   minus: np.ndarray, pair: np.ndarray, inner: np.ndarray, adds: np.ndarray,
                   takes: np.ndarray) -> np.ndarray:
    """(3N−5,) the margins [m] of the axes at ``q`` (3N,) [m] with the pairs' boundaries ``f``
    (N−1,) [m] (module docstring; the arrays after ``f`` from :func:`margin_terms`)."""
    m = np.empty(plus.shape[0])
    for i in range(plus.shape[0]):
        b = q[XB[inner[i]]]
        m[i] = q[XA[plus[i]]] + adds[i] * b - q[XA[minus[i]]] - takes[i] * b - f[pair[i]]
    return m


@njit(cache=True)
def clear_of(q: np.ndarray, bias: np.ndarray, f: np.ndarray, XA: np.ndarray, XB: np.ndarray, plus: np.ndarray,
             minus: np.ndarray, pair: np.ndarray, inner: np.ndarray, adds: np.ndarray, takes: np.ndarray,
             low_first: float, high_last: float) -> bool:
    """Whether the axes at ``q + bias`` (3N,) [m] have every margin ≥ 0 with the boundaries ``f``,
    the first winch's offset at least ``low_first`` and the last's at most ``high_last`` [m]."""
    p = q + bias
    if p[XB[0]] < low_first or p[XB[XB.shape[0] - 1]] > high_last:
        return False
    return bool(sample_margins(p, f, XA, XB, plus, minus, pair, inner, adds, takes).min() >= 0.0)


@njit(cache=True)
def state(q: np.ndarray, f: np.ndarray, XA: np.ndarray, XB: np.ndarray, ZA: np.ndarray, plus: np.ndarray,
          minus: np.ndarray, pair: np.ndarray, inner: np.ndarray, adds: np.ndarray, takes: np.ndarray,
          bal_i: np.ndarray, bal_j: np.ndarray) -> np.ndarray:
    """:meth:`gravcomp.mpc.controller.MPCController.state` (5n−4,) at the axis positions ``q`` (3n,)
    [m]: the units' global x and z, the offsets, the balance states (differences of the margins,
    :func:`sample_margins`, with the boundaries ``f`` (n−1,) [m])."""
    nu, nb = XA.shape[0], bal_i.shape[0]
    x = np.empty(3 * nu + nb)
    for u in range(nu):
        x[2 * u] = q[XA[u]] + q[XB[u]]
        x[2 * u + 1] = q[ZA[u]]
        x[2 * nu + u] = q[XB[u]]
    m = sample_margins(q, f, XA, XB, plus, minus, pair, inner, adds, takes)
    for i in range(nb):
        x[3 * nu + i] = m[bal_i[i]] - m[bal_j[i]]
    return x


@njit(cache=True)
def state_pair(q: np.ndarray, bias: np.ndarray, f: np.ndarray, XA: np.ndarray, XB: np.ndarray, ZA: np.ndarray,
               plus: np.ndarray, minus: np.ndarray, pair: np.ndarray, inner: np.ndarray, adds: np.ndarray,
               takes: np.ndarray, bal_i: np.ndarray, bal_j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`state` at ``q`` and at ``q − bias`` (3n,) [m], in one call."""
    return (state(q, f, XA, XB, ZA, plus, minus, pair, inner, adds, takes, bal_i, bal_j),
            state(q - bias, f, XA, XB, ZA, plus, minus, pair, inner, adds, takes, bal_i, bal_j))
