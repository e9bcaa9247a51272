"""Collision boundary and safety margins of the rig (seed paper §2.1.2, signs as in the model notes).

Three assemblies i ∈ (1, 3, 5), left to right in x: beam at ``xa_i``, slider at ``za_i``, winch unit
at offset ``xb_i`` along its slider. For the neighbouring pairs 31 and 53:

    z31 = za3 − za1,   v_close31 = the speed at which |z31| shrinks (> 0 when approaching)
    k31 = max(1, v_x,max / max(v_close31, v_close,min))
    f31 = G · exp(−β k31² z31² / G²)

The paper leaves k → ∞ as v_close → 0 and sets k = 1 at the rig's maximum relative speed; here the
closing speed is clamped below by the rig's ``close_speed_min_m_s`` (so k is finite when the sliders
are still or separate) and k is clamped to ≥ 1 (f never wider than at full closing speed).

Margins (a collision when one is negative):

    a1 = (xa3 − xa1) − f31            a2 = (xa5 − xa3) − f53            (beam–beam)
    b1 = (xa3 + xb3 − xa1) − f31      b2 = (xa5 − xa3 − xb3) − f53      (unit 3 – neighbour beam)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gravcomp.pipeline.axes import THREE_UNITS
from gravcomp.pipeline.campaign import Rig

MARGIN_PAIR: tuple[int, ...] = (0, 1, 0, 1)
"""The gap each margin starts from, with the units' x fixed: d31 for a1 and b1, d53 for a2 and b2."""

MARGIN_OFFSET_GAIN = np.array([[1.0, -1.0, 0.0],    # a1 = d31 + xb1 − xb3
                               [0.0, 1.0, -1.0],    # a2 = d53 + xb3 − xb5
                               [1.0, 0.0, 0.0],     # b1 = d31 + xb1
                               [0.0, 0.0, -1.0]])   # b2 = d53 − xb5
"""(4, 3) margins ``[a1, a2, b1, b2] = gaps[MARGIN_PAIR] + G xb`` when each unit's global x
``xc = xa + xb`` is fixed (the same margins as :func:`margins` with ``xa = xc − xb``)."""


def closing_speed(dz: np.ndarray, dz_rate: np.ndarray) -> np.ndarray:
    """Speed at which two sliders ``dz`` apart in z approach [m/s] (> 0 approaching).

    ``−sign(dz) · d(dz)/dt``; at ``dz == 0`` the sliders are level and the speed is ``|d(dz)/dt|``
    (f is G there whatever k is).
    """
    dz = np.asarray(dz, dtype=float)
    dz_rate = np.asarray(dz_rate, dtype=float)
    return np.where(dz == 0.0, np.abs(dz_rate), -np.sign(dz) * dz_rate)


def k_factor(v_close: np.ndarray, rig: Rig) -> np.ndarray:
    """``k = max(1, v_x,max / max(v_close, v_close,min))`` [-]."""
    return np.maximum(1.0, rig.avoid_speed_max_m_s / np.maximum(v_close, rig.close_speed_min_m_s))


def boundary(dz: np.ndarray, k: np.ndarray, rig: Rig) -> np.ndarray:
    """``f(z, k) = G exp(−β k² z² / G²)`` [m]."""
    g = rig.collision_distance_m
    return g * np.exp(-rig.shape_factor * (np.asarray(k) * np.asarray(dz) / g) ** 2)


@dataclass(frozen=True)
class Boundaries:
    """Collision boundaries of the pairs 31 and 53 over time, from slider positions and rates.

    Attributes (each (N,)): ``z31, z53`` [m]; ``v31, v53`` closing speeds [m/s]; ``k31, k53`` [-];
    ``f31, f53`` [m].
    """

    z31: np.ndarray
    z53: np.ndarray
    v31: np.ndarray
    v53: np.ndarray
    k31: np.ndarray
    k53: np.ndarray
    f31: np.ndarray
    f53: np.ndarray


def boundaries(za: np.ndarray, za_rate: np.ndarray, rig: Rig) -> Boundaries:
    """f31 and f53 from slider z positions (N, 3) [m] and rates (N, 3) [m/s], units (1, 3, 5)."""
    za = np.atleast_2d(za)
    za_rate = np.atleast_2d(za_rate)
    z31, z53 = za[:, 1] - za[:, 0], za[:, 2] - za[:, 1]
    v31 = closing_speed(z31, za_rate[:, 1] - za_rate[:, 0])
    v53 = closing_speed(z53, za_rate[:, 2] - za_rate[:, 1])
    k31, k53 = k_factor(v31, rig), k_factor(v53, rig)
    return Boundaries(z31=z31, z53=z53, v31=v31, v53=v53, k31=k31, k53=k53,
                      f31=boundary(z31, k31, rig), f53=boundary(z53, k53, rig))


def pair_boundaries(za: np.ndarray, za_rate: np.ndarray, rig: Rig) -> np.ndarray:
    """(K, N−1) the collision boundary f [m] of each neighbouring pair, left to right, from slider
    z positions (K, N) [m] and rates (K, N) [m/s] of N units (for three units: f31, f53 of
    :func:`boundaries`)."""
    za, za_rate = np.atleast_2d(za), np.atleast_2d(za_rate)
    dz, dz_rate = np.diff(za, axis=1), np.diff(za_rate, axis=1)
    return boundary(dz, k_factor(closing_speed(dz, dz_rate), rig), rig)


def gaps(xc: np.ndarray, f31: np.ndarray | float, f53: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """``d31 = xc3 − xc1 − f31`` and ``d53 = xc5 − xc3 − f53`` [m] from the units' global x (…, 3)
    and f (…): the margins with every winch offset at zero. The one place the gaps are formed
    (the check, the plan, the safety layer, the reactive baseline and the rehearsal use it)."""
    xc = np.asarray(xc, dtype=float)
    return xc[..., 1] - xc[..., 0] - f31, xc[..., 2] - xc[..., 1] - f53


def margins(xa: np.ndarray, xb: np.ndarray, f31: np.ndarray | float, f53: np.ndarray | float) -> np.ndarray:
    """(…, 4) margins ``[a1, a2, b1, b2]`` [m] from beam x (…, 3), winch offsets (…, 3) and f (…)
    (one sample: (3,), (3,) and scalars give (4,)): the three units' case of
    :meth:`gravcomp.pipeline.axes.UnitLayout.margins`."""
    return THREE_UNITS.margins(xa, xb, np.stack(np.broadcast_arrays(f31, f53), axis=-1))


def margin_matrix() -> np.ndarray:
    """(4, 9) the margins ``[a1, a2, b1, b2]`` as a linear map of the axis positions (input order)
    plus ``−f``: read off :func:`margins` on unit vectors."""
    from gravcomp.pipeline.axes import N_AXES, XA, XB

    zero = margins(np.zeros(3), np.zeros(3), 0.0, 0.0)
    M = np.zeros((len(zero), N_AXES))
    for i in range(N_AXES):
        e = np.zeros(N_AXES)
        e[i] = 1.0
        M[:, i] = margins(e[XA], e[XB], 0.0, 0.0) - zero
    return M
