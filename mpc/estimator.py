"""The one estimator every controller shares: where the axes are when some do not report, and
(for the MPC) how far the rig's axes sit from where its nominal model puts them.

The rig's nominal response is a pure delay of ``D = ⌈τ/T⌉`` periods (at least one): the command
issued D periods ago is where a delayed, unit-gain axis is now. The estimator keeps the last ``D``
commands sent.

- **Dropouts.** A measurement may lack axes (:class:`gravcomp.mpc.interface.Measurement`
  ``valid``); they are filled with the nominal response plus the bias below.
- **Input bias** (offset-free MPC). The measured position ``y_k`` of an axis less its nominal
  response ``c_{k−D}`` is the bias ``b_k`` the model does not know: a gain error (``b = (g − 1)``
  times the distance commanded so far), a servo lag (``−v λ``), a longer delay than modelled
  (``−v (D' − D) T``), an axis that is stuck or slowed. It is estimated by the first-order filter

      b̂_k = b̂_{k−1} + α (y_k − c_{k−D} − b̂_{k−1}),

  on the axes that reported, α the campaign's ``controller.tracking_gain`` [per period]. The MPC
  predicts with the nominal model from ``y − b̂`` and adds ``b̂`` to what it predicts (held over the
  horizon), so its margins, offsets and tracking are those of the true axes. With the modelled
  delay, ``y_k − c_{k−D}`` does not depend on the commands at all, so the estimate feeds nothing
  back: the filter is stable for every α in (0, 1]. With a delay m periods longer than modelled
  the loop through the tracking correction has the characteristic polynomial
  ``z^{m+1} − z^m + α`` (:func:`gravcomp.mpc.controller.tracking_gain_is_stable`).
- **Gain** (:class:`GainEstimate`). A gain error makes the bias grow with every move (``(g − 1)``
  times the distance), so it changes as fast as the offsets swing and a bias held over the horizon
  mispredicts the margins. The gain each axis shows is learnt from its moves, ``ĝ = Σ Δc Δy / Σ
  Δc²`` over about :data:`GAIN_WINDOW_S`, ``Δc`` the commands' moves over :data:`GAIN_STRIDE`
  periods and ``Δy`` the measured ones D periods later (a stride long against the servo lag, so a
  lagging response is not taken for a gain), and the controller sends ``Δc = Δu / ĝ`` for the
  increment ``Δu`` it wants: the rig then moves as the model says, and the bias is what is left.
"""

from __future__ import annotations

import numpy as np

from gravcomp.mpc.interface import Measurement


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
        self.delay_steps = delay_steps
        self.bias_gain = bias_gain
        self.reset(positions_m)

    def reset(self, positions_m: np.ndarray) -> None:
        """Forget the history: the rig at rest at ``positions_m`` (3n,) [m], no bias."""
        self._sent = np.tile(np.asarray(positions_m, dtype=float).reshape(-1), (max(self.delay_steps, 1), 1))
        self._oldest = 0
        self.bias = np.zeros(self._sent.shape[1])
        """(3n,) the estimated input bias b̂ [m] (module docstring)."""

    def sent(self, command: np.ndarray) -> None:
        """Record the command (3n,) [m] sent this period."""
        self._sent[self._oldest] = command
        self._oldest = (self._oldest + 1) % len(self._sent)

    @property
    def estimate(self) -> np.ndarray:
        """(3n,) where the axes are now by the nominal response plus the bias [m]: the command sent
        D periods ago, plus :attr:`bias`."""
        return self._sent[self._oldest] + self.bias

    def positions(self, measurement: Measurement) -> tuple[np.ndarray, bool]:
        """(3n,) the positions [m], the axes that did not report replaced by :attr:`estimate`; and
        whether any was (the controller then runs on its estimate and says so)."""
        positions = np.asarray(measurement.positions_m, dtype=float)
        valid = measurement.valid
        if valid is None or bool(np.all(valid)):
            return positions, False
        return np.where(valid, positions, self.estimate), True

    def observe(self, measurement: Measurement) -> None:
        """Update :attr:`bias` from this period's measurement (before the period's command is
        recorded with :meth:`sent`), on the axes that reported."""
        if self.bias_gain == 0.0:
            return
        nominal = self._sent[self._oldest]
        residual = np.asarray(measurement.positions_m, dtype=float) - nominal - self.bias
        if measurement.valid is not None:
            residual = np.where(measurement.valid, residual, 0.0)
        self.bias += self.bias_gain * residual


GAIN_WINDOW_S = 1.0
"""Time constant of the sums the gain is learnt from [s]."""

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


class GainEstimate:
    """The gain each axis shows on its commanded increments (module docstring).

    Args:
        delay_steps: the rig's delay D [periods]. period_s: T [s]. positions_m: (3n,) the rig at
            rest [m].
    """

    def __init__(self, delay_steps: int, period_s: float, positions_m: np.ndarray) -> None:
        self.delay_steps = max(delay_steps, 1)
        self.beta = float(np.exp(-period_s / GAIN_WINDOW_S))
        self.stride = GAIN_STRIDE
        self.reset(positions_m)

    def reset(self, positions_m: np.ndarray) -> None:
        """The rig at rest at ``positions_m`` (3n,) [m], unit gain."""
        p = np.asarray(positions_m, dtype=float).reshape(-1)
        self._sent = np.tile(p, (self.delay_steps + self.stride, 1))   # the last D + W commands sent (a ring)
        self._oldest = 0
        self._y = np.tile(p, (self.stride, 1))                        # the last W measurements (a ring)
        self._y_oldest = 0
        self._s_cc = np.zeros(len(p))
        self._s_cy = np.zeros(len(p))
        self.gain = np.ones(len(p))
        """(3n,) the gain learnt [-] (1 until an axis has moved enough)."""

    def observe(self, positions_m: np.ndarray) -> None:
        """Learn from this period's measured positions (3n,) [m], before its command is recorded."""
        y = np.asarray(positions_m, dtype=float)
        W = self.stride
        # the commands sent D and D + W periods ago (the ring holds the last D + W, oldest first)
        dc = (self._sent[(self._oldest + W) % len(self._sent)] - self._sent[self._oldest]) / W
        dy = (y - self._y[self._y_oldest]) / W
        self._y[self._y_oldest] = y
        self._y_oldest = (self._y_oldest + 1) % W
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = dy / dc
        taught = (np.abs(dc) > GAIN_LEARN_STEP_M) & (ratio > GAIN_RANGE[0]) & (ratio < GAIN_RANGE[1])
        self._s_cc *= self.beta
        self._s_cy *= self.beta
        self._s_cc += np.where(taught, dc * dc, 0.0)
        self._s_cy += np.where(taught, dc * dy, 0.0)
        known = self._s_cc > GAIN_LEARN_STEP_M**2 / (1.0 - self.beta)   # about a window's worth of moves
        learnt = np.clip(self._s_cy / np.where(known, self._s_cc, 1.0), *GAIN_RANGE)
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
