"""The supervisor: the rig's interlock, independent of every controller and of the model.

Every period it reads the interlock's own measurement of the nine axes (positions ``y_k``, velocities
``v_k = (y_k − y_{k−1}) / T``) and decides whether the rig must stop now. A stop (the plant's
:meth:`~gravcomp.mpc.plant.Plant.brake`) reaches the drives after the rig's lag; until then an axis may
still accelerate at its limit ``a`` either way (the commands in flight), then it brakes at ``a`` to
rest. The lag ``L`` is counted from a command to the position it makes (one period at
least: the command sent at k is the position at k + 1 at the earliest), so a stop issued at k + 1,
with ``y_k`` measured, starts braking at most ``L`` after ``y_k``. From ``(y, v)`` each axis's
position at time t of the stop lies in ``[lo(t), hi(t)]``: hi accelerates at +a (speed capped at
``v_max``, reached after ``t₁ = min(L, (v_max − v) / a)``) until L, then brakes at a from
``v₁ = v + a t₁`` to rest,

    hi(t) = y + v t_a + ½ a t_a² + v₁ t_c + v₁ t_b − ½ a sign(v₁) t_b² + ½ a T (min(t, t_r) + T)
    t_a = min(t, t₁),  t_c = clip(t − t₁, 0, L − t₁),  t_b = min(max(t − L, 0), |v₁| / a),  t_r = L + |v₁| / a

(any admissible motion stays below it at every t: a braking path is increasing in its initial
position and speed; the last term covers the sampled plant, whose velocity changes by ``a T`` per
period and whose position moves by the new velocity: it runs up to ``½ a T t`` ahead of the
continuous path), ``lo`` the mirror image, both clipped to the axis's travel. An axis that can
reach a hard stop while still free can come back from it at rest: from the earliest time ``t_h``
its ``hi`` reaches the upper stop, ``lo`` is also kept below ``upper − ½ a (t − t_h)(t − t_h + T)``
until the lag ends (the sampled plant, from rest at the stop, moves back ``a T² (1 + 2 + … + n)``
in n periods), ``upper − a (L − t_h)²`` after it (the same free run and its braking, ``a T² n²`` in
all), each less a further ``½ a T²``, and the mirror image at the lower stop. Every margin is
linear in the axis positions with coefficients ±1 (:func:`gravcomp.pipeline.collision.margins`), so its
worst value at t is the sum of each axis's worst side at t, less the largest f over the next sample
(the arm is halted with the rig); the supervisor takes the least over t, sampled every period
until every axis is at rest. The
supervisor stops now when a margin's worst value for a stop issued *one period later* is below
``floor_m``: the check of the period before guaranteed the stop issued now, so the margins stay ≥
``floor_m`` ≥ 0 through the braking whenever the lag and the limits hold. The plant's stop acts in
the drives after the transport delay (:meth:`gravcomp.mpc.plant.Plant.brake`); the servo lag the learnt
``L`` also holds makes it conservative.

The lag: ``[supervisor] delay_max_s`` (the prior), or the worst lag the rig has shown when that is
longer — never less than the prior, so a rig whose delay is within the prior is covered whatever
its servo lag and gain (the plant's stop bypasses the position loop; neither changes its latency).
The lag shown is learnt from the residual between the last command sent and the measured position,
per axis while it moves: in steady motion an axis of delay ``D``, servo lag ``λ`` and gain ``g``
trails its newest command by ``r = c0 (1 − g) + (1 − g) y / g + v (D + λ − T)``-like terms: a
constant, a part proportional to where the axis is (a gain error grows with the distance moved)
and the lag's part proportional to its speed. ``L̂ − T`` is the speed's coefficient in a
least-squares fit ``r ≈ α + β v + γ y`` over about :data:`LAG_WINDOW_S` (so neither a steady offset
nor a gain error is taken for latency: with the speed alone, a gain error of 5 % during an
acceleration of 0.05 m/s² looked like 0.3 s of lag); a window in which speed and position are
nearly collinear (|corr| above :data:`LAG_COLLINEAR`, a steady acceleration) cannot tell them
apart and teaches nothing. Only samples below :data:`SATURATED_SHARE` of the axis's speed and
acceleration limits count: a saturated axis trails its commands because it cannot go faster, not
because it is late. A late or sluggish rig (a delay beyond the prior, a large servo lag) shows a larger L̂; the
supervisor then brakes earlier. Beyond the prior it is only as good as what the rig has shown.

The measurement: each margin's bound is lowered by :data:`NOISE_SIGMAS` of the interlock sensors'
noise and resolution in position, and the measured speeds are taken that much less favourably.

It also stops at once when the controller reports that it has no safe command, when a command is
not finite, or when the interlock's sensors stop reporting (fail-safe).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from gravcomp.mpc.interface import Measurement
from gravcomp.pipeline.axes import THREE_UNITS, AxisArrays, UnitLayout
from gravcomp.pipeline.campaign import WHOLE_PERIODS_TOL, Rig, SupervisorSettings

LAG_WINDOW_S = 0.2
"""Time constant of the residual and speed sums the lag is learnt from [s]."""

LEARN_SPEED_M_S = 0.01
"""An axis counts as moving, and teaches the lag, above this measured speed [m/s]."""

LEARN_EVERY = 5
"""The lag shown is updated every this many periods (the sums every period)."""

LAG_COLLINEAR = 0.999
"""A window whose speed and position are correlated beyond this [-] teaches no lag."""

SATURATED_SHARE = 0.9
"""An axis above this share of its speed or acceleration limit is saturated [-] and teaches no lag."""

NOISE_SIGMAS = 3.0
"""How many standard deviations of the sensors' noise (plus their resolution) the bound allows for,
in position and in speed [-]."""


def stop_paths(y: np.ndarray, v: np.ndarray, lag_s: float, limits: AxisArrays,
               period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(J, 9), (J, 9) the least and largest position [m] each axis at ``y`` [m] moving at ``v``
    [m/s] can be at, at ``t_j = j T`` from now until it is at rest, when its brake starts ``lag_s``
    [s] from now (module docstring): J covers the longest stop. The envelopes as arrays: the
    definition whose margins the supervisor bounds compiled, sample by sample (:func:`_through_stop`,
    tested against this), and what the tests hold the plant's stops to."""
    a, vmax = limits.accel, limits.speed

    def furthest(y: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t1 = np.clip((vmax - v) / a, 0.0, lag_s)        # accelerating, then at v_max until the lag ends
        v1 = v + a * t1
        return t1, v1

    t1, v1 = furthest(y, v)
    s1, w1 = furthest(-y, -v)
    longest = lag_s + max(float(np.max(np.abs(v1) / a)), float(np.max(np.abs(w1) / a)))
    t = period_s * np.arange(int(np.ceil(longest / period_s)) + 2)[:, None]

    def path(y: np.ndarray, v: np.ndarray, t1: np.ndarray, v1: np.ndarray) -> np.ndarray:
        ta = np.minimum(t, t1)
        tc = np.clip(t - t1, 0.0, lag_s - t1)
        tb = np.minimum(np.maximum(t - lag_s, 0.0), np.abs(v1) / a)
        rest = lag_s + np.abs(v1) / a                    # the axis is at rest from here on
        return (y + v * ta + 0.5 * a * ta**2 + v1 * tc + v1 * tb - 0.5 * a * np.sign(v1) * tb**2
                + 0.5 * a * period_s * (np.minimum(t, rest) + period_s))

    hi = path(y, v, t1, v1)
    lo = -path(-y, -v, s1, w1)

    def rebound(reach: np.ndarray, limit: np.ndarray, toward: float) -> np.ndarray:
        """How far back from ``limit`` an axis can be at t after hitting its hard stop there (at
        rest) while still free, at the earliest time ``reach`` gets there: ``½ a (t − t_h)(t − t_h + T)``
        until the lag ends (sampled: ``a T² n (n + 1) / 2`` after n periods), then at most
        ``a (L − t_h)²`` through its braking; both plus ``½ a T²``."""
        hit = toward * (reach - limit) >= 0.0
        first = np.where(hit.any(axis=0), hit.argmax(axis=0), len(t))
        t_h = np.where(first < len(t), t[np.minimum(first, len(t) - 1), 0], np.inf)
        free = np.clip(t - t_h, 0.0, max(lag_s, 0.0))
        back = np.where(t <= lag_s, 0.5 * a * free * (free + period_s), a * np.clip(lag_s - t_h, 0.0, None) ** 2)
        return np.where(np.isfinite(t_h) & (t_h <= lag_s), back + 0.5 * a * period_s**2, 0.0)

    up, down = rebound(hi, limits.upper, 1.0), rebound(lo, limits.lower, -1.0)
    lo = np.minimum(lo, np.where(up > 0, limits.upper - up, lo))
    hi = np.maximum(hi, np.where(down > 0, limits.lower + down, hi))
    return np.clip(lo, limits.lower, limits.upper), np.clip(hi, limits.lower, limits.upper)


@dataclass(frozen=True)
class StopDecision:
    """Why the supervisor stopped the rig.

    Attributes: k: sample of the stop; t_s [s]; reason: one line; margin: the margin concerned
    (a name of :attr:`~gravcomp.pipeline.axes.UnitLayout.margin_names`, ``a1`` … ``b2`` for three
    units, or empty); predicted_m: its worst value over a stop one period later [m]
    (nan when the stop was for another reason); lag_s: the lag the braking distance used [s].
    """

    k: int
    t_s: float
    reason: str
    margin: str
    predicted_m: float
    lag_s: float


class Supervisor:
    """The interlock (module docstring).

    Args: rig; settings: ``[supervisor]``; f: (K, N−1) the reference's boundaries of the pairs
    [m] (f31, f53 for three units); initial_m: (3N,) the axes at rest at the start [m];
    sensor_noise_m, sensor_resolution_m: the interlock sensors' noise standard deviation and
    resolution [m] (their spec: each margin's bound is lowered by :data:`NOISE_SIGMAS` of them, in
    position and in the speed differenced from them); layout: the units (their margins).
    """

    def __init__(self, rig: Rig, settings: SupervisorSettings, f: np.ndarray, initial_m: np.ndarray,
                 sensor_noise_m: float = 0.0, sensor_resolution_m: float = 0.0,
                 layout: UnitLayout = THREE_UNITS) -> None:
        self.settings = settings
        self.T = rig.period_s
        self.layout = layout
        self.limits = AxisArrays.of(rig, layout)
        self.M = layout.margin_maps()[0]           # (3N−5, 3N): margins = M y − f of each margin's pair
        self.M_pos = np.maximum(self.M, 0.0).T      # (3N, 3N−5)
        self.M_neg = np.minimum(self.M, 0.0).T
        self.M_abs = np.abs(self.M)
        self.f = np.asarray(f, dtype=float).reshape(-1, layout.n_units - 1)[:, layout.pair_of_margins()]
        self.prev = np.asarray(initial_m, dtype=float).copy()
        self.prev_v = np.zeros(layout.n_axes)
        self.beta = float(np.exp(-self.T / LAG_WINDOW_S))
        self.sums = np.zeros((9, layout.n_axes))
        self.learnt = 0
        self.lag_shown_s = 0.0
        # the interlock sensors' noise and resolution: position and speed uncertainty [m], [m/s]
        sensed = sensor_noise_m + sensor_resolution_m
        self.dv = NOISE_SIGMAS * math.sqrt(2.0) * sensed / self.T
        self.noise_margin = self.M_abs.sum(axis=1) * NOISE_SIGMAS * sensed   # (3N−5,) [m], per margin
        self.lag_max_used_s = 0.0
        # the period's kernels loaded now (numba: from __pycache__, or compiled the first time: 1 s)
        # with the types the checks call them with, not in the period whose crude bound first fails;
        # pure calls on copies of the state at rest
        if len(self.f):
            rest, lim, lag = self.prev.copy(), self.limits, float(self.lag_s)
            _through_stop(rest, self.prev_v.copy(), lag, lim.lower, lim.upper, lim.speed, lim.accel, self.T,
                          self.M_pos, self.M_neg, self.noise_margin)
            self.worst_margins(rest, self.prev_v.copy(), 0, lag)
            self.crude_lowest(rest, rest, 0, lag)
            self._period(rest, rest.copy(), self.prev_v.copy(), rest, rest, False, self.sums.copy(), 0, 0.0, 0)

    @property
    def lag_s(self) -> float:
        """The lag the braking distance uses now [s]: the prior, or the worst the rig has shown
        when that is longer (never less than the prior: a rig within it is covered whatever its
        gain or servo lag make the residual look like)."""
        return max(self.settings.delay_max_s, self.lag_shown_s, self.T)

    def _boundaries(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(3N−5,), (3N−5,) each margin's boundary at sample ``k`` and at the next (the last sample's
        beyond the reference) [m]: the arm moves on for a period before a stop holds it."""
        last_k = len(self.f) - 1
        return self.f[min(k, last_k)], self.f[min(k + 1, last_k)]

    def worst_margins(self, y: np.ndarray, v: np.ndarray, k: int, lag_s: float) -> np.ndarray:
        """(3N−5,) each margin's worst value [m] at any time of a stop whose brake starts ``lag_s``
        [s] after the measurement ``y`` at sample ``k``: the crude bound where it clears the floor,
        else the least over the axes' envelopes (:func:`_worst`)."""
        lim = self.limits
        return _worst(y, v, *self._boundaries(k), self.noise_margin, self.dv, lim.lower, lim.upper, lim.speed,
                      lim.accel, lag_s, self.T, self.M, self.M_abs, self.M_pos, self.M_neg,
                      float(self.settings.floor_m))

    def crude_lowest(self, y: np.ndarray, last: np.ndarray, k: int, lag_s: float) -> float:
        """The least margin [m] of the crude bound alone (:meth:`worst_margins`' first test: where
        it clears the floor it is the bound) for the axes at ``y`` (3N,) [m], moved from ``last``
        (3N,) [m] in the period before, at sample ``k``, a stop's brake ``lag_s`` [s] later (NaN when
        any margin is); compiled, numba (:func:`_crude_lowest`)."""
        return _crude_lowest(y, last, self.T, *self._boundaries(k), self.noise_margin, self.dv, self.limits.accel,
                             lag_s, self.M, self.M_abs)

    def failed(self, k: int, measurement: Measurement, reason: str) -> StopDecision:
        """The stop when the rig has no command it can trust at ``k`` (the controller raised, or
        the rig has lost the arm it follows): ``reason``."""
        return StopDecision(k, measurement.t_s, reason, "", float("nan"), self.lag_s)

    def check(self, k: int, measurement: Measurement, last_command: np.ndarray,
              command: np.ndarray, controller_unsafe: bool = False) -> StopDecision | None:
        """Whether to stop at sample ``k``, before ``command`` (3N,) is sent; ``measurement`` is the
        interlock's, ``last_command`` (3N,) the command sent at k − 1. The period's sums, the lag's
        update and the bounds in one compiled call (:func:`_period`)."""
        t = measurement.t_s
        if measurement.valid is not None and not np.all(measurement.valid):
            return StopDecision(k, t, "the interlock's sensors stopped reporting", "", float("nan"), self.lag_s)
        y = np.ascontiguousarray(measurement.positions_m, dtype=float)
        if y.shape != self.prev.shape:   # a plant of one's own that reads other axes: a caller's mistake
            raise ValueError(f"the interlock's reading has shape {y.shape}, the rig's axes {self.prev.shape}")
        code, self.learnt, self.lag_shown_s, lag, i, worst = self._period(
            y, self.prev, self.prev_v, np.ascontiguousarray(last_command, dtype=float),
            np.ascontiguousarray(command, dtype=float), controller_unsafe, self.sums, self.learnt, self.lag_shown_s, k)
        if code == _SENSORS_NOT_FINITE:
            return StopDecision(k, t, "the interlock's sensors report a value that is not finite", "",
                                float("nan"), lag)
        self.lag_max_used_s = max(self.lag_max_used_s, lag)
        if code == _CONTROLLER_UNSAFE:
            return StopDecision(k, t, "the controller has no safe command (its safety layer could not keep every "
                                "margin ≥ 0)", "", float("nan"), lag)
        if code == _COMMAND_NOT_FINITE:
            return StopDecision(k, t, "the controller's command is not finite", "", float("nan"), lag)
        if code == _MARGIN_BELOW_FLOOR:
            name = self.layout.margin_names[i]
            return StopDecision(k, t, f"{name} could fall to {1e3 * worst:.1f} mm within the braking "
                                f"distance (floor {1e3 * self.settings.floor_m:g} mm, lag {1e3 * lag:.0f} ms)",
                                name, worst, lag)
        return None

    def _period(self, y: np.ndarray, prev: np.ndarray, prev_v: np.ndarray, last_command: np.ndarray,
                command: np.ndarray, unsafe: bool, sums: np.ndarray, learnt: int, lag_shown_s: float,
                k: int) -> tuple[int, int, float, float, int, float]:
        """:func:`_period` with this supervisor's settings, limits and maps at sample ``k``."""
        lim, s = self.limits, self.settings
        return _period(y, prev, prev_v, last_command, command, unsafe, sums, self.beta, s.learn, learnt, lag_shown_s,
                       float(s.delay_max_s), self.T, WHOLE_PERIODS_TOL, lim.lower, lim.upper, lim.speed, lim.accel,
                       *self._boundaries(k), self.noise_margin, self.dv, self.M, self.M_abs, self.M_pos, self.M_neg,
                       float(s.floor_m))


_CLEAR, _SENSORS_NOT_FINITE, _CONTROLLER_UNSAFE, _COMMAND_NOT_FINITE, _MARGIN_BELOW_FLOOR = range(5)
"""What :func:`_period` found, in the order :meth:`Supervisor.check` looks."""


@njit(cache=True)
def _period(y: np.ndarray, prev: np.ndarray, prev_v: np.ndarray, last_command: np.ndarray, command: np.ndarray,
            unsafe: bool, sums: np.ndarray, beta: float, learn: bool, learnt: int, lag_shown_s: float,
            prior_s: float, T: float, whole_tol: float, lower: np.ndarray, upper: np.ndarray, speed: np.ndarray,
            accel: np.ndarray, f_now: np.ndarray, f_next: np.ndarray, noise_margin: np.ndarray, dv: float,
            M: np.ndarray, M_abs: np.ndarray, M_pos: np.ndarray, M_neg: np.ndarray,
            floor_m: float) -> tuple[int, int, float, float, int, float]:
    """One period of :meth:`Supervisor.check` after the sensors' validity (compiled, numba): the
    interlock's reading ``y`` (3N,) [m] finite; its speeds ``(y − prev) / T`` (``prev`` becomes y);
    with ``learn``, the lag's sums (:func:`_lag_sums`, ``prev_v`` becomes the speeds) and every
    :data:`LEARN_EVERY` periods the lag shown (:func:`_lag_fit`); ``unsafe`` (the controller's
    safety layer gave up); the command finite; each margin's worst value through a stop one period
    later, the crude bound (:func:`_crude_bound`) or where it falls below ``floor_m`` the envelopes'
    (:func:`_through_stop`), with the lag ``max(prior, shown, T)`` in whole periods (less
    ``whole_tol``, :data:`~gravcomp.pipeline.campaign.WHOLE_PERIODS_TOL`: passed, since numba's cache
    would keep another module's constant as it was compiled).

    Returns ``(what, learnt, lag shown [s], lag [s], the least margin's index, its worst value [m])``,
    ``what`` one of ``_CLEAR`` … ``_MARGIN_BELOW_FLOOR`` (the index −1 and the value NaN where the
    margins were not bounded)."""
    if not all_finite(y):
        return _SENSORS_NOT_FINITE, learnt, lag_shown_s, max(prior_s, lag_shown_s, T), -1, np.nan
    n = y.shape[0]
    v = np.empty(n)
    for j in range(n):
        v[j] = (y[j] - prev[j]) / T
        prev[j] = y[j]
    if learn:
        _lag_sums(y, v, last_command, prev_v, sums, beta, speed, accel, T)
        for j in range(n):
            prev_v[j] = v[j]
        learnt += 1
        if learnt % LEARN_EVERY == 0:
            fitted = _lag_fit(sums, T)
            if fitted > -np.inf:   # an axis taught it
                lag_shown_s = max(lag_shown_s, T + fitted)
    lag = max(prior_s, lag_shown_s, T)
    if unsafe:
        return _CONTROLLER_UNSAFE, learnt, lag_shown_s, lag, -1, np.nan
    if not all_finite(command):
        return _COMMAND_NOT_FINITE, learnt, lag_shown_s, lag, -1, np.nan
    # the plant acts on whole periods: a stop issued at k + 1 brakes from the sample after k + 1 + ⌈D/T⌉ − 1
    lag_stop = T * math.ceil(lag / T - whole_tol)
    worst = _worst(y, v, f_now, f_next, noise_margin, dv, lower, upper, speed, accel, lag_stop, T, M, M_abs, M_pos,
                   M_neg, floor_m)
    i, value = least(worst)
    return (_CLEAR if value >= floor_m else _MARGIN_BELOW_FLOOR), learnt, lag_shown_s, lag, i, value


@njit(cache=True)
def _worst(y: np.ndarray, v: np.ndarray, f_now: np.ndarray, f_next: np.ndarray, noise_margin: np.ndarray, dv: float,
           lower: np.ndarray, upper: np.ndarray, speed: np.ndarray, accel: np.ndarray, lag_s: float, T: float,
           M: np.ndarray, M_abs: np.ndarray, M_pos: np.ndarray, M_neg: np.ndarray, floor_m: float) -> np.ndarray:
    """:meth:`Supervisor.worst_margins` (compiled, numba; :func:`_period`'s too): first the crude bound,
    every axis as far as it can get either way, all at once (:func:`_crude_bound`); where it does not
    clear ``floor_m`` [m], the least over the axes' envelopes (:func:`_through_stop`)."""
    crude, lowest, f, speeds = _crude_bound(y, v, f_now, f_next, noise_margin, dv, accel, lag_s, T, M, M_abs)
    if lowest >= floor_m:
        return crude
    return _through_stop(y, speeds, lag_s, lower, upper, speed, accel, T, M_pos, M_neg, f)


@njit(cache=True)
def _path(y: float, v: float, t1: float, v1: float, t: float, lag_s: float, a: float, T: float) -> float:
    """:func:`stop_paths`' ``path`` at one time ``t`` [s] of one axis (``hi``; ``lo`` is its mirror)."""
    ta = min(t, t1)
    tc = min(max(t - t1, 0.0), lag_s - t1)
    tb = min(max(t - lag_s, 0.0), abs(v1) / a)
    rest = lag_s + abs(v1) / a
    sign = 1.0 if v1 > 0.0 else (-1.0 if v1 < 0.0 else 0.0)
    return (y + v * ta + 0.5 * a * ta**2 + v1 * tc + v1 * tb - 0.5 * a * sign * tb**2
            + 0.5 * a * T * (min(t, rest) + T))


@njit(cache=True)
def _back(t: float, t_h: float, lag_s: float, a: float, T: float) -> float:
    """:func:`stop_paths`' ``rebound`` at one time ``t`` [s]: how far back from its hard stop an
    axis that reached it at ``t_h`` [s] (inf: never) can be."""
    if not (t_h <= lag_s):      # never within the lag (inf included)
        return 0.0
    free = min(max(t - t_h, 0.0), max(lag_s, 0.0))
    back = 0.5 * a * free * (free + T) if t <= lag_s else a * max(lag_s - t_h, 0.0) ** 2
    return back + 0.5 * a * T**2


@njit(cache=True)
def _through_stop(y: np.ndarray, v: np.ndarray, lag_s: float, lower: np.ndarray, upper: np.ndarray,
                  speed: np.ndarray, accel: np.ndarray, T: float, M_pos: np.ndarray, M_neg: np.ndarray,
                  f: np.ndarray) -> np.ndarray:
    """(3N−5,) each margin's least value [m] over :func:`stop_paths`' envelopes of the axes at
    ``y`` (3N,) [m] moving at ``v`` [m/s], sampled every period until at rest: ``min_j (lo_j M₊ +
    hi_j M₋) − f`` (compiled, numba: the same envelopes axis by axis and sample by sample, without
    their (J, 3N) arrays; ``M_pos``, ``M_neg`` (3N, 3N−5) the margin map's positive and negative
    parts, ``f`` (3N−5,) [m] the boundaries with the sensors' allowance)."""
    n, nm = y.shape[0], M_pos.shape[1]
    if not (all_finite(y) and all_finite(v)):   # a bound that is not a number is never taken for a safe one
        return np.full(nm, np.nan)
    t1, v1, s1, w1 = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    longest = 0.0
    for i in range(n):
        a = accel[i]
        t1[i] = min(max((speed[i] - v[i]) / a, 0.0), lag_s)     # accelerating, then at v_max until the lag ends
        v1[i] = v[i] + a * t1[i]
        s1[i] = min(max((speed[i] + v[i]) / a, 0.0), lag_s)     # the same, the other way
        w1[i] = -v[i] + a * s1[i]
        longest = max(longest, abs(v1[i]) / a, abs(w1[i]) / a)
    J = math.ceil((lag_s + longest) / T) + 2
    # the first sample at which each axis's hi reaches its upper stop, and its lo the lower one
    t_up, t_down = np.full(n, np.inf), np.full(n, np.inf)
    for i in range(n):
        a = accel[i]
        for j in range(J):
            if _path(y[i], v[i], t1[i], v1[i], T * j, lag_s, a, T) - upper[i] >= 0.0:
                t_up[i] = T * j
                break
        for j in range(J):
            if -_path(-y[i], -v[i], s1[i], w1[i], T * j, lag_s, a, T) - lower[i] <= 0.0:
                t_down[i] = T * j
                break
    worst = np.full(nm, np.inf)
    lo, hi = np.empty(n), np.empty(n)
    for j in range(J):
        t = T * j
        for i in range(n):
            a = accel[i]
            h = _path(y[i], v[i], t1[i], v1[i], t, lag_s, a, T)
            low = -_path(-y[i], -v[i], s1[i], w1[i], t, lag_s, a, T)
            up, down = _back(t, t_up[i], lag_s, a, T), _back(t, t_down[i], lag_s, a, T)
            if up > 0:
                low = min(low, upper[i] - up)
            if down > 0:
                h = max(h, lower[i] + down)
            lo[i] = min(max(low, lower[i]), upper[i])
            hi[i] = min(max(h, lower[i]), upper[i])
        for m in range(nm):
            s_lo, s_hi = 0.0, 0.0
            for i in range(n):
                s_lo += lo[i] * M_pos[i, m]
            for i in range(n):
                s_hi += hi[i] * M_neg[i, m]
            worst[m] = min(worst[m], s_lo + s_hi)
    return worst - f


@njit(cache=True)
def _lag_sums(y: np.ndarray, v: np.ndarray, last_command: np.ndarray, prev_v: np.ndarray, sums: np.ndarray,
              beta: float, speed: np.ndarray, accel: np.ndarray, T: float) -> None:
    """One period of the lag's windowed sums (:func:`_period`; compiled, numba), ``sums`` (9, 3N)
    in place: ``sums ← β sums + w · [1, v, y, r, v², v y, y², v r, y r]`` per axis, ``r = c_{k−1} −
    y_k`` [m], ``v`` [m/s], ``w`` 1 for a moving axis below :data:`SATURATED_SHARE` of its speed and
    acceleration limits (an axis at a limit trails its commands because it saturates, not because
    it is late: it teaches nothing), else 0."""
    for j in range(y.shape[0]):
        r = last_command[j] - y[j]
        a = (v[j] - prev_v[j]) / T
        free = abs(v[j]) < SATURATED_SHARE * speed[j] and abs(a) < SATURATED_SHARE * accel[j]
        w = 1.0 if abs(v[j]) > LEARN_SPEED_M_S and free else 0.0
        wv, wy = w * v[j], w * y[j]
        terms = (w, wv, wy, w * r, wv * v[j], wv * y[j], wy * y[j], wv * r, wy * r)
        for i in range(9):
            sums[i, j] = sums[i, j] * beta + terms[i]


@njit(cache=True)
def _crude_bound(y: np.ndarray, v: np.ndarray, f_now: np.ndarray, f_next: np.ndarray, noise_margin: np.ndarray,
                 dv: float, a: np.ndarray, lag_s: float, T: float, M: np.ndarray,
                 M_abs: np.ndarray) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """:meth:`Supervisor.worst_margins`' crude bound (compiled, numba): every axis at ``y`` (3N,)
    [m] moving at ``v`` [m/s] as far as it can get either way within the lag and its braking, all at
    once: ``M y − |M| reach − f`` (3N−5,) [m], with ``f`` the margins' boundaries now or next
    (whichever is larger) plus the sensors' allowance, and the speed made less favourable by its
    noise ``dv``. Returns the bound, its least entry (NaN when any is), ``f`` and that speed (the
    exact paths' inputs)."""
    n, nm = y.shape[0], M.shape[0]
    speed = np.empty(n)
    reach = np.empty(n)
    for j in range(n):
        s = abs(v[j]) + dv
        speed[j] = s if v[j] > 0.0 else (-s if v[j] < 0.0 else 0.0)   # as np.sign: none at exactly 0
        s = abs(speed[j])
        fastest = s + a[j] * lag_s
        reach[j] = s * lag_s + a[j] * lag_s**2 + fastest**2 / (2 * a[j]) \
            + 0.5 * a[j] * T * (lag_s + fastest / a[j] + 2 * T)
    f = np.empty(nm)
    crude = np.empty(nm)
    for i in range(nm):
        f[i] = max(f_now[i], f_next[i]) + noise_margin[i]
        total = 0.0
        for j in range(n):
            total += M[i, j] * y[j]
        away = 0.0
        for j in range(n):
            away += M_abs[i, j] * reach[j]
        crude[i] = total - away - f[i]
    return crude, least(crude)[1], f, speed


@njit(cache=True)
def _crude_lowest(y: np.ndarray, last: np.ndarray, T: float, f_now: np.ndarray, f_next: np.ndarray,
                  noise_margin: np.ndarray, dv: float, a: np.ndarray, lag_s: float, M: np.ndarray,
                  M_abs: np.ndarray) -> float:
    """:func:`_crude_bound`'s least entry for the axes at ``y`` moving at ``(y − last) / T`` (3N,),
    the speeds differenced here as numpy would (compiled, numba)."""
    v = np.empty(y.shape[0])
    for j in range(y.shape[0]):
        v[j] = (y[j] - last[j]) / T
    return _crude_bound(y, v, f_now, f_next, noise_margin, dv, a, lag_s, T, M, M_abs)[1]


@njit(cache=True)
def _lag_fit(sums: np.ndarray, T: float) -> float:
    """The largest coefficient of v [s] over the axes that teach the lag, from the windowed sums
    (9, 3N) of :func:`_lag_sums` (−∞ when none does; compiled, numba): per axis the means and
    covariances of v, y and r, and ``β = (c_vr c_yy − c_yr c_vy) / det``. An axis teaches it once
    its window holds enough samples spread over enough speeds, with speed and position not
    collinear (else the fit cannot tell lag from gain)."""
    best = -np.inf
    for j in range(sums.shape[1]):
        s_w, s_v, s_y, s_r, s_vv = sums[0, j], sums[1, j], sums[2, j], sums[3, j], sums[4, j]
        s_vy, s_yy, s_vr, s_yr = sums[5, j], sums[6, j], sums[7, j], sums[8, j]
        n = s_w if s_w > 0 else 1.0
        mv, my, mr = s_v / n, s_y / n, s_r / n
        c_vv, c_vy, c_yy = s_vv / n - mv * mv, s_vy / n - mv * my, s_yy / n - my * my
        c_vr, c_yr = s_vr / n - mv * mr, s_yr / n - my * mr
        det = c_vv * c_yy - c_vy * c_vy
        spread = s_w * T > LAG_WINDOW_S / 2 and c_vv > LEARN_SPEED_M_S**2 and c_yy > 0
        if spread and det > (1.0 - LAG_COLLINEAR**2) * c_vv * (c_yy if c_yy > 0 else 0.0):
            best = max(best, (c_vr * c_yy - c_yr * c_vy) / det)
    return best


@njit(cache=True)
def all_finite(a: np.ndarray) -> bool:
    """Whether every entry of the vector ``a`` is finite (``np.all(np.isfinite(a))``, without its
    two array passes on a few entries)."""
    for x in a:  # noqa: SIM110 - numba compiles no generator into all()
        if not np.isfinite(x):
            return False
    return True


@njit(cache=True)
def least(a: np.ndarray) -> tuple[int, float]:
    """The index and value of the least entry of the vector ``a`` (the first of equals), a NaN
    counting as the least (the first NaN): a margin that is not a number is never taken for a safe one."""
    if a.shape[0] == 0:
        raise ValueError("the least entry of an empty vector")
    best, value = 0, np.inf
    for i in range(a.shape[0]):
        x = a[i]
        if np.isnan(x):
            return i, x
        if x < value:
            best, value = i, x
    return best, a[best]
