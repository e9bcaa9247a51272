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
  ``z^{m+1} − z^m + α`` (:func:`gravcomp.mpc.controller.tracking_gain_is_stable`).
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

from gravcomp.mpc.interface import Measurement, clip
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
        self.bias = np.zeros(self._sent.shape[1])
        """(3n,) the estimated input bias b̂ [m] (module docstring)."""

    def sent(self, command: np.ndarray) -> None:
        """Record the command (3n,) [m] sent this period."""
        self._sent[self._oldest] = command
        self._oldest = (self._oldest + 1) % len(self._sent)

    def _response(self) -> np.ndarray:
        """(3n,) the nominal response now: the command sent D + :attr:`extra_periods` ago [m]."""
        return delayed(self._sent, self._oldest, self.delay_steps + self.extra_periods)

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
        return delayed(self._sent, self._oldest, float(self.delay_steps)) - self._response()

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
        residual = np.asarray(measurement.positions_m, dtype=float) - self._response() - self.bias
        if measurement.valid is not None:
            residual = np.where(measurement.valid, residual, 0.0)
        self.bias += self.bias_gain * residual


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
        self._before = [whole_and_fraction(d + 1.0) for d in periods]   # a period before, per candidate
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
        y = np.asarray(positions_m, dtype=float)
        W = self.stride
        now = delayed_at(self._sent, self._oldest, *self._now)         # (c, 3n) each candidate's c_{k−d}
        dc = (now - delayed_at(self._sent, self._oldest, *self._back)) / W
        dy = (y - self._y[self._y_oldest]) / W
        used = dc[self._in_use]
        # the axis's speed now, as its drive makes it (the commands d ago, times the gain) and measured
        c0, c1 = now[self._in_use], delayed_at(self._sent, self._oldest, *self._before[self._in_use])
        y1 = self._y[(self._y_oldest - 1) % W]                 # measured a period ago
        near = (self.gain * np.abs(c0 - c1) > self._step_max) | (np.abs(y - y1) > self._step_max)
        self._calm = np.where(near, 0, self._calm + 1)
        self._y[self._y_oldest] = y
        self._y_oldest = (self._y_oldest + 1) % W
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = dy / used
        taught = ((np.abs(used) > GAIN_LEARN_STEP_M) & (ratio > GAIN_RANGE[0]) & (ratio < GAIN_RANGE[1])
                  & (self._calm > W))                      # no move near a limit over the stride
        self._s_cc *= self.beta
        self._s_cy *= self.beta
        self._s_yy *= self.beta
        self._s_cc += np.where(taught, dc * dc, 0.0)
        self._s_cy += np.where(taught, dc * dy, 0.0)
        self._s_yy += np.where(taught, dy * dy, 0.0)
        known = self._s_cc[self._in_use] > GAIN_LEARN_STEP_M**2 / (1.0 - self.beta)   # about a window's worth of moves
        if np.any(known):
            with np.errstate(divide="ignore", invalid="ignore"):
                fit = np.where(self._s_cc > 0.0, self._s_cy**2 / self._s_cc, 0.0)
            residual = np.sum(np.where(known, self._s_yy - fit, 0.0), axis=1)
            best = int(np.argmin(residual))
            if residual[best] < (1.0 - DELAY_SWITCH_SHARE) * residual[self._in_use]:
                self._in_use = best
                known = self._s_cc[best] > GAIN_LEARN_STEP_M**2 / (1.0 - self.beta)
        s_cc = self._s_cc[self._in_use]
        learnt = clip(self._s_cy[self._in_use] / np.where(known, s_cc, 1.0), *GAIN_RANGE)
        learnt = np.where(np.abs(learnt - 1.0) <= GAIN_DEADBAND, 1.0, learnt)
        self.gain = np.where(known, learnt, self.gain)

    def sent(self, command: np.ndarray) -> None:
        """Record the command (3n,) [m] sent this period."""
        self._sent[self._oldest] = command
        self._oldest = (self._oldest + 1) % len(self._sent)

    def scaled(self, last_sent: np.ndarray, increment: np.ndarray) -> np.ndarray:
        """(3n,) the command to send [m]: the last one sent plus the wanted ``increment`` (3n,)
        [m] divided by the gain each axis shows."""
        return last_sent + increment / self.gain
