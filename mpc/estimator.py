"""The one estimator every controller shares: where the axes are when some do not report, and
(for the MPC) how far the rig's axes sit from where its nominal model puts them.

The rig's nominal response is a pure delay of ``D = ⌈τ/T⌉`` periods (at least one): the command
issued D periods ago is where a delayed, unit-gain axis is now (D + e for a rig that shows e
periods more, below). The estimator keeps the last ``D + ⌈DELAY_EXTRA_MAX_PERIODS⌉ + 1`` commands
sent.

- **Dropouts.** A measurement may lack axes (:class:`gravcomp.mpc.interface.Measurement`
  ``valid``); they are filled with the nominal response plus the bias below.
- **Input bias** (offset-free MPC). The measured position ``y_k`` of an axis less its nominal
  response ``c_{k−D}`` is the bias ``b_k`` the model does not know: a gain error (``b = (g − 1)``
  times the distance commanded so far), a servo lag (``−v λ``), a longer delay than modelled
  (``−v (D' − D) T``), an axis that is stuck or slowed. It is estimated by the first-order filter

      b̂_k = b̂_{k−1} + α (y_k − c_{k−D−e} − b̂_{k−1}),

  on the axes that reported, α the campaign's ``controller.tracking_gain`` [per period]. The MPC
  predicts with the nominal model from ``y − b̂`` and adds ``b̂`` to what it predicts (held over the
  horizon), so its margins, offsets and tracking are those of the true axes. With the modelled
  delay, ``y_k − c_{k−D}`` does not depend on the commands at all, so the estimate feeds nothing
  back: the filter is stable for every α in (0, 1]. With a delay m periods longer than modelled
  the loop through the tracking correction has the characteristic polynomial
  ``z^{m+1} − z^m + α`` (:func:`gravcomp.mpc.condensed.tracking_gain_is_stable`).
- **Gain and delay** (:class:`ResponseEstimate`). A gain error makes the bias grow with every move
  (``(g − 1)`` times the distance), so it changes as fast as the offsets swing and a bias held over
  the horizon mispredicts the margins. The gain each axis shows is learnt from its moves, ``ĝ = Σ
  Δc Δy / Σ Δc²`` over about :data:`GAIN_WINDOW_S`, ``Δc`` the commands' moves over
  :data:`GAIN_STRIDE` periods and ``Δy`` the measured ones d periods later (a stride long against
  the servo lag, so a lagging response is not taken for a gain), and the controller sends ``Δc =
  Δu / ĝ`` for the increment ``Δu`` it wants: the rig then moves as the model says, and the bias
  is what is left. The delay d is learnt with it: the same sums are kept for every candidate ``d
  = D + e``, e from 0 to :data:`DELAY_EXTRA_MAX_PERIODS` in steps of :data:`DELAY_STEP_PERIODS`
  (fractional delays interpolated as the plant's drive interpolates its setpoints,
  :func:`delayed`), and d is the candidate whose fit leaves the least residual ``Σ Δy² − (Σ Δc
  Δy)² / Σ Δc²`` over the axes. A rig e periods later than the model is then controlled as one of
  the model's delay e periods ahead: the bias is taken against ``c_{k−D−e}``, the MPC predicts
  from the measured positions plus the moves still in flight (``c_{k−D} − c_{k−D−e}``,
  :attr:`Estimator.in_flight`: where the axes will be e periods from now) and reads its reference
  e periods further along. Without it, a delay the model does not know was a bias ``−v e T`` that
  changes with every acceleration: the tracking correction chased it through a delay it could not
  see (71 mm at 1.64 T, 6.5 mm at 2 T on the default campaign).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from gravcomp.mpc.interface import Measurement
from gravcomp.pipeline.campaign import WHOLE_PERIODS_TOL

GAIN_WINDOW_S = 1.0
"""Time constant of the sums the gain and the delay are learnt from [s]."""

GAIN_RANGE = (0.7, 1.4)
"""The gain an axis may be learnt to show [-]; a sample whose ratio ``Δy / Δc`` falls outside it
(a stuck, slowed or saturated axis, an axis on its hard stop) teaches nothing."""

GAIN_LEARN_STEP_M = 1e-4
"""A command move teaches the gain only above this [m per period] on average (10 mm/s at 10 ms)."""

GAIN_STRIDE = 10
"""The moves the gain is learnt from span this many periods."""

GAIN_DEADBAND = 0.005
"""A gain learnt within this of 1 is taken as 1 [-]: so small an error is the bias estimate's, and
a rig without one is commanded exactly as the plan says."""

GAIN_LIMIT_SHARE = 0.9
"""A stride in which an axis moved faster than this share of its speed limit (measured, or as its
drive makes the command: the gain times the command's move) teaches neither gain nor delay [-]: a
drive at its limit trails its commands because it cannot go faster, and a gain learnt from that
(below 1) would ask it for more still. (Near the acceleration limit the default campaign's moves
run too often for that to be excluded as well: the ±15 % gain case then learnt its gains too late
and trailed by 2.6 mm.)"""

DELAY_STEP_PERIODS = 0.25
"""The candidate delays the rig may show are the model's plus whole multiples of this [periods]."""

DELAY_EXTRA_MAX_PERIODS = 4.0
"""The longest delay the rig may be learnt to show beyond the model's [periods] (the wide sweep box's
4 T against a 1 T model is 3)."""

DELAY_SWITCH_SHARE = 0.3
"""A candidate delay replaces the one in use when its residual is this share below the one in use's
[-] (hysteresis: a servo lag fits neighbouring delays almost equally, and a delay that flipped
between them would jolt the reference the controller reads)."""


def delayed(ring: np.ndarray, oldest: int, periods: np.ndarray | float) -> np.ndarray:
    """The command sent ``periods`` (≥ 1, fractional) periods ago from a ring of the last ``L``
    commands (``ring[oldest]`` sent L periods ago, the newest just before it), interpolated as the
    plant's drive interpolates its setpoints (:mod:`gravcomp.mpc.plant`): ``(1 − φ) c_{−m} + φ
    c_{−m−1}`` for ``periods = m + φ``. ``periods`` scalar: (3n,); (c,): (c, 3n)."""
    return delayed_at(ring, oldest, *whole_and_fraction(periods))


def whole_and_fraction(periods: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """``(m, φ)`` of ``periods = m + φ`` as :func:`delayed` splits them (whole periods as the plant
    counts them), φ shaped to weigh rows of a ring: what :func:`delayed_at` takes, computed once for
    delays that do not change."""
    p = np.asarray(periods, dtype=float)
    m = np.floor(p + WHOLE_PERIODS_TOL).astype(int)    # as the plant counts whole periods
    return m, ((p - m)[..., None] if p.ndim else p - m)


def delayed_at(ring: np.ndarray, oldest: int, m: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """:func:`delayed` with its periods split already (:func:`whole_and_fraction`)."""
    L = len(ring)
    return (1.0 - phi) * ring[(oldest - m) % L] + phi * ring[(oldest - m - 1) % L]


class Estimator:
    """Command history, dropout handling and the input-bias estimate for one controller.

    Args:
        delay_steps: the rig's delay D [periods]. positions_m: (3n,) the rig at rest [m] (the
            commands "sent" before the first). bias_gain: α of the bias filter [per period]
            (0: no bias is estimated, :attr:`bias` stays zero).
    """

    def __init__(self, delay_steps: int, positions_m: np.ndarray, bias_gain: float = 0.0) -> None:
        if not 0.0 <= bias_gain <= 1.0:
            raise ValueError(f"bias_gain must be in [0, 1], got {bias_gain}")
        self.delay_steps = max(delay_steps, 1)
        self.bias_gain = bias_gain
        self.reset(positions_m)

    def reset(self, positions_m: np.ndarray) -> None:
        """Forget the history: the rig at rest at ``positions_m`` (3n,) [m], no bias, the model's delay."""
        length = self.delay_steps + int(np.ceil(DELAY_EXTRA_MAX_PERIODS)) + 1
        self._sent = np.tile(np.asarray(positions_m, dtype=float).reshape(-1), (length, 1))
        self._oldest = 0
        self.extra_periods = 0.0
        """The delay the rig shows beyond the model's [periods] (:class:`ResponseEstimate`)."""
        self._split_of = 0.0                          # the extra delay self._split is of
        m, phi = whole_and_fraction(float(self.delay_steps))
        self._split = self._model_split = int(m), float(phi)
        self.bias = np.zeros(self._sent.shape[1])
        """(3n,) the estimated input bias b̂ [m] (module docstring)."""
        self._all_valid = np.ones(self._sent.shape[1], dtype=bool)   # a measurement with every axis reporting

    def sent(self, command: np.ndarray) -> None:
        """Record the command (3n,) [m] sent this period."""
        self._sent[self._oldest] = command
        self._oldest = (self._oldest + 1) % len(self._sent)

    def _response(self) -> np.ndarray:
        """(3n,) the nominal response now: the command sent D + :attr:`extra_periods` ago [m]."""
        return _delayed_one(self._sent, self._oldest, *self._split_now())

    def _split_now(self) -> tuple[int, float]:
        """``(m, φ)`` of the delay D + :attr:`extra_periods` (:func:`whole_and_fraction`), split once
        for each delay the rig is learnt to show."""
        if self._split_of != self.extra_periods:
            self._split_of = self.extra_periods
            m, phi = whole_and_fraction(self.delay_steps + self.extra_periods)
            self._split = int(m), float(phi)
        return self._split

    @property
    def estimate(self) -> np.ndarray:
        """(3n,) where the axes are now by the nominal response plus the bias [m]: the command sent
        D (+ the extra delay learnt) periods ago, plus :attr:`bias`."""
        return self._response() + self.bias

    @property
    def in_flight(self) -> np.ndarray:
        """(3n,) how far the commands already sent will still move the axes beyond the model's
        delay [m]: ``c_{k−D} − c_{k−D−e}`` for the extra delay e the rig shows. The measured
        positions plus this are where the model puts the axes now (the axes reach them e
        periods later), the positions the MPC predicts from."""
        if self.extra_periods == 0.0:
            return np.zeros(self._sent.shape[1])
        return _in_flight(self._sent, self._oldest, *self._model_split, *self._split_now())

    def warm_up(self) -> None:
        """Load the compiled kernels (the controller's warm-up): each called once on the command
        history at the delay in use; nothing changes."""
        _delayed_one(self._sent, self._oldest, *self._split_now())
        _in_flight(self._sent, self._oldest, *self._model_split, *self._split_now())
        _bias_step(self.bias.copy(), self._sent[0].copy(), self._all_valid, self._sent, self._oldest,
                   *self._split_now(), self.bias_gain)

    def positions(self, measurement: Measurement) -> tuple[np.ndarray, bool]:
        """(3n,) the positions [m], the axes that did not report replaced by :attr:`estimate`; and
        whether any was (the controller then runs on its estimate and says so)."""
        positions = np.asarray(measurement.positions_m, dtype=float)
        valid = measurement.valid
        if valid is None or bool(np.all(valid)):
            return positions, False
        return np.where(valid, positions, self.estimate), True

    def observe(self, measurement: Measurement, extra_periods: float = 0.0) -> None:
        """Update :attr:`bias` from this period's measurement (before the period's command is
        recorded with :meth:`sent`), on the axes that reported; ``extra_periods`` the delay the rig
        shows beyond the model's (:class:`ResponseEstimate`)."""
        self.extra_periods = float(extra_periods)
        if self.bias_gain == 0.0:
            return
        positions = np.ascontiguousarray(measurement.positions_m, dtype=float)
        if positions.shape != self.bias.shape:   # a plant of one's own that reads other axes
            raise ValueError(f"the measurement has shape {positions.shape}, the rig's axes {self.bias.shape}")
        valid = self._all_valid if measurement.valid is None else np.ascontiguousarray(measurement.valid, dtype=bool)
        _bias_step(self.bias, positions, valid, self._sent, self._oldest, *self._split_now(), self.bias_gain)


class ResponseEstimate:
    """The response the rig's axes show to the commands sent: the gain of each axis and the delay
    of the rig (module docstring).

    For every candidate delay ``d = D + j · DELAY_STEP_PERIODS`` up to ``D +
    DELAY_EXTRA_MAX_PERIODS`` it keeps the least-squares sums of the axes' moves against the
    commands' moves d earlier; the delay in use is the candidate whose fit leaves the least
    residual (switching only when one leaves :data:`DELAY_SWITCH_SHARE` less), the gains are that
    fit's. At a steady speed every candidate fits alike and nothing is switched; the delay shows
    where the axes accelerate.

    Args:
        delay_steps: the model's delay D [periods]. period_s: T [s]. positions_m: (3n,) the rig at
            rest [m]. speed_m_s: (3n,) the axes' speed limits [m/s] (None: no limit).
    """

    def __init__(self, delay_steps: int, period_s: float, positions_m: np.ndarray,
                 speed_m_s: np.ndarray | None = None) -> None:
        n = np.asarray(positions_m).size
        self._step_max = GAIN_LIMIT_SHARE * period_s * (np.full(n, np.inf) if speed_m_s is None
                                                        else np.asarray(speed_m_s, dtype=float))
        self.delay_steps = max(delay_steps, 1)
        self.beta = float(np.exp(-period_s / GAIN_WINDOW_S))
        self.stride = GAIN_STRIDE
        steps = round(DELAY_EXTRA_MAX_PERIODS / DELAY_STEP_PERIODS)
        self.candidates = DELAY_STEP_PERIODS * np.arange(steps + 1)
        """(c,) the extra delays considered [periods]."""
        periods = self.delay_steps + self.candidates
        self._now = whole_and_fraction(periods)             # each candidate's c_{k−d} …
        self._back = whole_and_fraction(periods + self.stride)   # … and a stride before
        self._before_m, before_phi = whole_and_fraction(periods + 1.0)   # a period before, per candidate
        self._before_phi = before_phi[:, 0]
        self.reset(positions_m)

    def reset(self, positions_m: np.ndarray) -> None:
        """The rig at rest at ``positions_m`` (3n,) [m], unit gain, the model's delay."""
        p = np.asarray(positions_m, dtype=float).reshape(-1)
        length = self.delay_steps + int(np.ceil(DELAY_EXTRA_MAX_PERIODS)) + self.stride + 1
        self._sent = np.tile(p, (length, 1))                  # the last commands sent (a ring)
        self._oldest = 0
        self._y = np.tile(p, (self.stride, 1))                 # the last W measurements (a ring)
        self._y_oldest = 0
        c = len(self.candidates)
        self._s_cc = np.zeros((c, len(p)))
        self._s_cy = np.zeros((c, len(p)))
        self._s_yy = np.zeros(len(p))
        self._in_use = 0
        self._calm = np.zeros(len(p), dtype=int)     # periods since the axis's move was near a limit
        self.gain = np.ones(len(p))
        """(3n,) the gain learnt [-] (1 until an axis has moved enough)."""

    @property
    def extra_periods(self) -> float:
        """The delay the rig shows beyond the model's [periods] (0 until learnt)."""
        return float(self.candidates[self._in_use])

    def observe(self, positions_m: np.ndarray) -> None:
        """Learn from this period's measured positions (3n,) [m], before its command is recorded."""
        self._in_use, self._y_oldest = _learn(
            np.asarray(positions_m, dtype=float), self._sent, self._oldest, self._y, self._y_oldest,
            self._s_cc, self._s_cy, self._s_yy, self._calm, self.gain, self._step_max, self.beta,
            self._now[0], self._now[1][:, 0], self._back[0], self._back[1][:, 0], self._before_m,
            self._before_phi, self._in_use)

    def sent(self, command: np.ndarray) -> None:
        """Record the command (3n,) [m] sent this period."""
        self._sent[self._oldest] = command
        self._oldest = (self._oldest + 1) % len(self._sent)


@njit(cache=True, error_model="numpy")
def _learn(y: np.ndarray, sent: np.ndarray, oldest: int, ys: np.ndarray, y_oldest: int, s_cc: np.ndarray,
           s_cy: np.ndarray, s_yy: np.ndarray, calm: np.ndarray, gain: np.ndarray, step_max: np.ndarray,
           beta: float, now_m: np.ndarray, now_phi: np.ndarray, back_m: np.ndarray, back_phi: np.ndarray,
           before_m: np.ndarray, before_phi: np.ndarray, in_use: int) -> tuple[int, int]:
    """One period of :meth:`ResponseEstimate.observe` (compiled, numba): updates the rings ``ys``
    (W, 3n), the sums ``s_cc``, ``s_cy`` (c, 3n) and ``s_yy`` (3n,), ``calm`` and ``gain`` (3n,)
    in place; returns the candidate in use and the measurement ring's oldest row. Element by
    element by the sums of the class docstring: per candidate i and axis j, ``Δc = (c_{k−d_i} −
    c_{k−d_i−W}) / W``, ``Δy = (y − y_{k−W}) / W``; an axis teaches when its commanded move (at the
    delay in use) exceeds :data:`GAIN_LEARN_STEP_M`, its ratio lies within :data:`GAIN_RANGE` and it
    was calm over the stride; the delay in use switches to the candidate of least residual when
    that is :data:`DELAY_SWITCH_SHARE` below the one in use's."""
    W = ys.shape[0]
    c, n = s_cc.shape
    lo, hi = GAIN_RANGE
    known_sum = GAIN_LEARN_STEP_M**2 / (1.0 - beta)   # about a window's worth of moves
    y_prev = (y_oldest - 1) % W
    now, back = np.empty((c, n)), np.empty((c, n))     # each candidate's c_{k−d} and a stride before
    for i in range(c):
        now[i] = _delayed_one(sent, oldest, now_m[i], now_phi[i])
        back[i] = _delayed_one(sent, oldest, back_m[i], back_phi[i])
    before = _delayed_one(sent, oldest, before_m[in_use], before_phi[in_use])   # a period before, in use
    any_known = False
    for j in range(n):
        dy = (y[j] - ys[y_oldest, j]) / W
        c0 = now[in_use, j]
        used = (c0 - back[in_use, j]) / W
        # the axis's speed now, as its drive makes it (the commands d ago, times the gain) and measured
        near = gain[j] * abs(c0 - before[j]) > step_max[j] or abs(y[j] - ys[y_prev, j]) > step_max[j]
        calm[j] = 0 if near else calm[j] + 1
        ratio = dy / used
        taught = abs(used) > GAIN_LEARN_STEP_M and ratio > lo and ratio < hi and calm[j] > W
        for i in range(c):
            s_cc[i, j] *= beta
            s_cy[i, j] *= beta
            if taught:
                dc = (now[i, j] - back[i, j]) / W
                s_cc[i, j] += dc * dc
                s_cy[i, j] += dc * dy
        s_yy[j] *= beta
        if taught:
            s_yy[j] += dy * dy
        any_known = any_known or s_cc[in_use, j] > known_sum
    for j in range(n):
        ys[y_oldest, j] = y[j]
    y_oldest = (y_oldest + 1) % W
    if any_known:
        best, least, own = 0, np.inf, 0.0
        for i in range(c):
            residual = 0.0
            for j in range(n):
                if s_cc[in_use, j] > known_sum:
                    fit = s_cy[i, j] ** 2 / s_cc[i, j] if s_cc[i, j] > 0.0 else 0.0
                    residual += s_yy[j] - fit
            if residual < least:
                best, least = i, residual
            if i == in_use:
                own = residual
        if least < (1.0 - DELAY_SWITCH_SHARE) * own:
            in_use = best
    for j in range(n):
        if s_cc[in_use, j] > known_sum:
            learnt = min(max(s_cy[in_use, j] / s_cc[in_use, j], lo), hi)
            gain[j] = 1.0 if abs(learnt - 1.0) <= GAIN_DEADBAND else learnt
    return in_use, y_oldest


@njit(cache=True)
def _delayed_one(ring: np.ndarray, oldest: int, m: int, phi: float) -> np.ndarray:
    """(3n,) :func:`delayed_at` for one delay ``m + φ`` (compiled, numba; the same sums)."""
    L, n = ring.shape
    out = np.empty(n)
    a, b = (oldest - m) % L, (oldest - m - 1) % L
    for j in range(n):
        out[j] = (1.0 - phi) * ring[a, j] + phi * ring[b, j]
    return out


@njit(cache=True)
def _bias_step(bias: np.ndarray, y: np.ndarray, valid: np.ndarray, ring: np.ndarray, oldest: int, m: int,
               phi: float, gain: float) -> None:
    """:meth:`Estimator.observe` (compiled, numba; numpy's sums): ``bias`` (3n,) [m] moves by ``gain``
    times the residual ``y − c_{k−m−φ} − bias`` on the axes that reported (``valid`` (3n,)), by
    ``gain · 0`` on the others (``y`` (3n,) the measured positions [m], ``ring`` the commands sent),
    in place."""
    response = _delayed_one(ring, oldest, m, phi)
    for j in range(bias.shape[0]):
        bias[j] += gain * (((y[j] - response[j]) - bias[j]) if valid[j] else 0.0)


@njit(cache=True)
def _in_flight(ring: np.ndarray, oldest: int, m_model: int, phi_model: float, m: int, phi: float) -> np.ndarray:
    """(3n,) :attr:`Estimator.in_flight`: the command sent the model's delay ago less the one sent the
    delay the rig shows ago (compiled, numba; the same sums)."""
    return _delayed_one(ring, oldest, m_model, phi_model) - _delayed_one(ring, oldest, m, phi)

