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

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from gravcomp.pipeline.campaign import Rig

UNITS: tuple[int, ...] = (1, 3, 5)
"""The suspension units, left to right in x: unit 1 on the left beam, 3 in the middle, 5 right."""

AXIS_KINDS: tuple[str, ...] = ("xa", "xb", "za")
"""Input order within one unit: beam x, winch offset, slider z."""

AXIS_NAMES: tuple[str, ...] = tuple(f"{a}{u}" for u in UNITS for a in AXIS_KINDS)
"""The axes in input order: ``xa1, xb1, za1, xa3, …``."""

AXES_BY_KIND: tuple[str, ...] = tuple(f"{a}{u}" for a in ("xa", "za", "xb") for u in UNITS)
"""The same axes grouped by kind, beams, sliders, then winches (the check's tables list them so)."""

N_UNITS = len(UNITS)
N_AXES = len(AXIS_NAMES)
"""Inputs of the model: three axes per unit."""

XA = np.arange(0, N_AXES, 3)
"""Input indices of the beams, left to right."""
XB = XA + 1
"""Input indices of the winch offsets."""
ZA = XA + 2
"""Input indices of the sliders."""
XA_ZA = np.sort(np.concatenate([XA, ZA]))
"""Input indices of the beams and sliders, unit by unit (``xa1, za1, xa3, za3, …``)."""

MARGINS: tuple[str, ...] = ("a1", "a2", "b1", "b2")
"""The collision margins: beam 1–3 and beam 3–5 (a), unit 3 against beams 1 and 5 (b)."""

BALANCE_STATES: tuple[str, ...] = ("s10", "s11")
"""The balance states: a1 − a2 and b1 − b2."""

N_STATES = 2 * N_UNITS + N_UNITS + len(BALANCE_STATES)
"""States of the extended model: global x and z of each unit, the offsets, the balance states."""

STATE_NAMES: tuple[str, ...] = (*(f"{c}{u}" for u in UNITS for c in ("X", "Z")), *(f"xb{u}" for u in UNITS),
                                *BALANCE_STATES)
"""The extended model's states in order (the paper's states 1–11)."""


@dataclass(frozen=True)
class AxisArrays:
    """Per-axis limits in input order, each (9,): travel [m], speed [m/s], acceleration [m/s²]."""

    lower: np.ndarray
    upper: np.ndarray
    speed: np.ndarray
    accel: np.ndarray

    @classmethod
    def of(cls, rig: Rig) -> AxisArrays:
        """The rig's limits of each axis kind, spread over the units."""
        arr = {k: np.zeros(N_AXES) for k in ("lower", "upper", "speed", "accel")}
        for axes, lim in ((XA, rig.beam), (XB, rig.winch), (ZA, rig.slider)):
            arr["lower"][axes] = lim.travel_min_m
            arr["upper"][axes] = lim.travel_max_m
            arr["speed"][axes] = lim.speed_max_m_s
            arr["accel"][axes] = lim.accel_max_m_s2
        return cls(**arr)


def global_x(positions: np.ndarray) -> np.ndarray:
    """(…, 3) each unit's global x ``xa + xb`` [m] from axis positions (…, 9) [m]."""
    return positions[..., XA] + positions[..., XB]
