"""The reference as the rig can follow it: where a unit's own x motion breaks the limits of the
beam that must carry it, the rig follows at its limits and rejoins the reference as soon as it can.

Each unit's global x ``xc = xa + xb`` is the beam's to carry (the winch offset is the plan's, and a
plan that must hold margins cannot be asked to make up a beam that cannot keep up). A reference
whose x motion breaks the beam's own speed or acceleration limit (``|Δr| > v T`` or
``|Δ²r| > a T²``, within ``RATE_TOL``) cannot be followed as given: a step, a ``reference-jump``
fault, a retimed segment too fast for the rig. There the rig cannot be where the reference is;
what it can do is reach it as fast as its limits allow, and so that is what the plan is planned on
and the controllers track, and it holds the margins the plan holds. The tracking error is still
measured against the reference (the arm as it moves).

**The follower.** From the last sample before the break (the rig at rest where that is the
first), the coordinate moves by increments ``d_k`` with ``|d_k − d_{k−1}| ≤ A = a' T²`` and
``|d_k| ≤ V = v' T`` (or slowing toward V by A a period, where the reference had the rig faster
when it broke), ``v', a'`` the beam's limits less the plan's ``limit_reserve`` share, times
:data:`FOLLOW_SHARE` (headroom for the plan's offsets and the MPC's correction, which move on the
same beam). With the error ``ε = r_{k−1} − y_{k−1}`` and the reference's own increment
``δ_k = r_k − r_{k−1}``, the follower asks for the relative increment ``u`` that it can still brake
from without passing the reference,

    u(ε) = sign(ε) · min(|ε|, A (√(1/4 + 2|ε|/A) − 1/2))      (u + (u − A) + … ≤ |ε|),

    d_k = clip(δ_k + u(ε), d_{k−1} − A, d_{k−1} + A, −V, V),   y_k = y_{k−1} + d_k,

and rejoins the reference at the first ``k`` where ``y_k = r_k`` is within the beam's speed and
``A`` of ``d_{k−1}``, and the reference's next increment within the beam's speed and acceleration
of it; from there it is the reference again, to the bit, until the next break. It passes the
reference by at most ``A`` (the braking curve above is the continuous one: 8.5 µm on a 0.3 m step,
A = 76 µm at the default rig). The follower is causal: the rig does not leave the arm before the
arm leaves the rig's reach. Its velocity is the central difference of its positions (the
reference's own outside the departures and their edges).

A reference the rig can follow is returned as it is (:func:`follow` gives None), so nothing
changes on one: the default campaign's interfaces move at ≤ 0.30 m/s and 0.11 m/s² against the
1 m/s and 1 m/s² of the beams.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gravcomp.pipeline.campaign import AxisLimits, Rig

if TYPE_CHECKING:
    from gravcomp.pipeline.reference import Reference

FOLLOW_SHARE = 0.8
"""The share of each axis's reserved speed and acceleration the follower uses [-]: the rest is
the plan's, to move the winch offsets on the same beam, and the MPC's correction's."""

RATE_TOL = 1e-9
"""Relative allowance on a rate limit for rounding (the check's own) [-]."""

X = 0
"""The coordinate the follower limits, x, in a reference's (N, U, 3) positions. A z the slider
cannot follow is reported (windows ``za3_speed`` …) and not followed: the interlock judges the
boundaries ``f`` of the arm's z, so a followed z would give the plan and the MPC another f than the
interlock's."""


@dataclass(frozen=True)
class Departure:
    """Where the rig's reference leaves the given one.

    Attributes: ``coordinate``: ``xc3``, … (the unit's x); ``start_s``, ``end_s``: the
    first and last sample where they differ [s]; ``max_m``: the largest distance [m];
    ``rejoined``: whether the follower rejoined the reference before its end.
    """

    coordinate: str
    start_s: float
    end_s: float
    max_m: float
    rejoined: bool

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Followed:
    """The reference as the rig can follow it (module docstring).

    Attributes:
        position: (N, U, 3) the interfaces the rig follows, in frame A [m]: the given ones where
            the rig can follow them; y and z unchanged.
        velocity: (N, U, 3) their velocities [m/s].
        departures: where they differ from the given ones, by coordinate in time order.
    """

    position: np.ndarray
    velocity: np.ndarray
    departures: tuple[Departure, ...]

    def __post_init__(self) -> None:
        if np.shape(self.position) != np.shape(self.velocity) or np.ndim(self.position) != 3:
            raise ValueError(f"followed: position and velocity (N, U, 3), got {np.shape(self.position)} and "
                             f"{np.shape(self.velocity)}")


def _limits(lim: AxisLimits, reserve: float, T: float) -> tuple[float, float]:
    """(V, A): the follower's increment and its change per period [m]."""
    keep = (1.0 - reserve) * FOLLOW_SHARE
    return lim.speed_max_m_s * keep * T, lim.accel_max_m_s2 * keep * T * T


def rate_excess(r: np.ndarray, lim: AxisLimits, T: float) -> tuple[np.ndarray, np.ndarray]:
    """How far one coordinate of a reference (N,) [m] breaks an axis's limits by itself: (N−1,) its
    increments beyond ``v T`` and (N−2,) their changes beyond ``a T²`` [m], each within
    ``RATE_TOL`` (≤ 0 where it keeps them)."""
    inc = np.diff(r)
    return (np.abs(inc) - lim.speed_max_m_s * T * (1 + RATE_TOL),
            np.abs(np.diff(inc)) - lim.accel_max_m_s2 * T * T * (1 + RATE_TOL))


def _breaks(r: np.ndarray, lim: AxisLimits, T: float) -> np.ndarray:
    """(N,) bool: the samples whose increment from the one before breaks the axis's speed, or
    whose change of increment breaks its acceleration (sample 0 never: the rig starts on it; sample
    1's acceleration is not judged: the reference's speed before it is not known)."""
    bad = np.zeros(len(r), dtype=bool)
    if len(r) < 2:
        return bad
    speed, accel = rate_excess(r, lim, T)
    bad[1:] = speed > 0
    bad[2:] |= accel > 0
    return bad


def _step_toward(eps: float, A: float) -> float:
    """u(ε): the relative increment from which the follower can still brake without passing [m]."""
    a = abs(eps)
    return math.copysign(min(a, A * (math.sqrt(0.25 + 2.0 * a / A) - 0.5)), eps)


def follow_coordinate(r: np.ndarray, lim: AxisLimits, reserve: float, T: float
                      ) -> tuple[np.ndarray, list[tuple[int, int, bool]]]:
    """One coordinate's follower (module docstring).

    Args: r: (N,) the reference [m]; lim: the axis carrying it; reserve: the plan's
    ``limit_reserve`` [-]; T: the period [s].

    Returns: y (N,) [m] (``r`` itself, not a copy, where nothing breaks), and the departures as
    ``(first, end, rejoined)`` sample ranges ``[first, end)``.
    """
    bad = _breaks(r, lim, T)
    if not bad.any():
        return r, []
    V, A = _limits(lim, reserve, T)
    speed = lim.speed_max_m_s * T * (1 + RATE_TOL)
    accel = lim.accel_max_m_s2 * T * T * (1 + RATE_TOL)
    y = r.astype(float, copy=True)
    n = len(r)
    out: list[tuple[int, int, bool]] = []
    k = int(np.argmax(bad))
    while True:
        first = k
        d_prev = y[k - 1] - y[k - 2] if k >= 2 else 0.0   # the rig starts at rest
        joined = False
        while k < n:
            e = r[k] - y[k - 1]
            if k > first and abs(e) <= speed and abs(e - d_prev) <= A * (1 + RATE_TOL):
                nxt = r[k + 1] - r[k] if k + 1 < n else e
                if abs(nxt) <= speed and abs(nxt - e) <= accel:   # the reference from here is the rig's
                    joined = True
                    break
            d = (r[k] - r[k - 1]) + _step_toward(r[k - 1] - y[k - 1], A)
            # within A of the last increment first; then within V, or slowing toward it by A a period
            # where the reference had the rig faster than V when it broke
            cap = max(V, abs(d_prev) - A)
            d = min(max(d, d_prev - A, -cap), d_prev + A, cap)
            y[k] = y[k - 1] + d
            d_prev = d
            k += 1
        out.append((first, k, joined))
        if not joined:
            return y, out
        later = np.flatnonzero(bad[k + 2:])   # k + 1 was judged from the joined increment
        if not len(later):
            return y, out
        k = k + 2 + int(later[0])


def follow(t_s: np.ndarray, position: np.ndarray, velocity: np.ndarray, rig: Rig, reserve: float,
           units: tuple[int, ...]) -> Followed | None:
    """The reference as the rig can follow it (module docstring), or None where it can as given.

    Args: t_s: (N,) [s]; position, velocity: (N, U, 3) the interfaces in frame A [m], [m/s];
    reserve: the plan's ``limit_reserve`` [-]; units: their ids, left to right.
    """
    T = rig.period_s
    pos, vel = position, velocity
    departures: list[Departure] = []
    for i, u in enumerate(units):
        r = position[:, i, X]
        y, spans = follow_coordinate(r, rig.beam, reserve, T)
        if not spans:
            continue
        if pos is position:
            pos, vel = position.astype(float, copy=True), velocity.astype(float, copy=True)
        pos[:, i, X] = y
        n = len(y)
        for first, end, rejoined in spans:
            # the central differences the departure [first, end) changes: first − 1 … end
            lo, hi = max(first - 1, 1), min(end + 1, n - 1)
            vel[lo:hi, i, X] = (y[lo + 1:hi + 1] - y[lo - 1:hi - 1]) / (2 * T)
            if end >= n - 1:   # the last sample's, backward
                vel[-1, i, X] = (y[-1] - y[-2]) / T
            if first == 1:     # the first's, forward: the rig starts there
                vel[0, i, X] = (y[1] - y[0]) / T
            gap = np.abs(y[first:end] - r[first:end])
            departures.append(Departure(f"xc{u}", float(t_s[first]), float(t_s[end - 1]), float(gap.max()),
                                        rejoined))
    if not departures:
        return None
    departures.sort(key=lambda d: (d.start_s, d.coordinate))
    return Followed(position=pos, velocity=vel, departures=tuple(departures))


def departures_of(followed: Followed | None) -> list[dict]:
    """The departures as ``report.json`` lists them (none where the rig follows the reference)."""
    return [] if followed is None else [d.as_dict() for d in followed.departures]


def followed_reference(reference: Reference, followed: Followed | None) -> Reference:
    """``reference`` with the followed interfaces (itself where ``followed`` is None).

    Raises:
        ValueError: ``followed`` is not of this reference (another shape, or other y or z).
    """
    if followed is None:
        return reference
    if (np.shape(followed.position) != np.shape(reference.position)
            or not np.array_equal(followed.position[:, :, 1:], reference.position[:, :, 1:])):
        raise ValueError("followed_reference: the followed interfaces are not this reference's (another shape, "
                         "or another y or z)")
    return dataclasses.replace(reference, position=followed.position, velocity=followed.velocity)
