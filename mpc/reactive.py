"""The paper's comparative avoidance strategy (§4.3.3): act only when a collision is imminent.

The units track the reference as the PID does (:mod:`gravcomp.mpc.pid`); the winch offsets stay at zero
until a margin of a pair (at the time the command takes effect) falls below the threshold
``controller.reactive_threshold_m``; then the outer unit of that pair (winch 1 for a1/b1, winch 5
for a2/b2) moves out, as fast as the winch can, to restore the threshold; once the pair's margin
is above the threshold plus ``reactive_hysteresis_m`` the offset backs off toward zero at half
speed. Winch 3 stays at zero, the beams absorb the offsets (``xa = X − xb``) and an offset can
run into its travel limit. The safety layer stays active.

For N units, pair j (0-based, units j and j+1) is answered by its unit farther from the middle of
the rig: the left one (j) when ``j < (N − 1) / 2``, else the right one (j + 1) — for three units
winches 1 and 5 — which moves its offset so that the least margin taken against that pair (with
the other offsets where they are) is the threshold; the units no pair answers to stay at zero.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from gravcomp.mpc.pid import BACK_OFF_SPEED_SHARE, PIDController, PIDGains
from gravcomp.pipeline.campaign import Campaign
from gravcomp.pipeline.reference import Reference


class ReactiveController(PIDController):
    """PID tracking plus offsets that move only when a margin falls below the threshold."""

    preset = "reactive"

    def __init__(self, campaign: Campaign, reference: Reference, gains: PIDGains | None = None) -> None:
        super().__init__(campaign, reference, gains)
        settings = campaign.controller
        self.threshold = settings.reactive_threshold_m
        self.hysteresis = settings.reactive_hysteresis_m
        self.delay_steps = campaign.rig.delay_steps
        self.travel = campaign.rig.slider_travel_m
        lay = self.unit_layout
        n = lay.n_units
        pair_of, gain_of = lay.margin_offset_maps()       # margin m = D[pair] + G[m] · xb
        mover = [j if j < (n - 1) / 2 else j + 1 for j in range(n - 1)]
        self.active = np.zeros(n - 1, dtype=bool)   # for three units, the pairs 31 and 53
        # each pair's mover; the margins its mover's offset enters (padded with −1); the units no
        # pair moves (held at zero); G, contiguous (the kernel's arrays)
        self.mover = np.array(mover, dtype=np.int64)
        rows = [[m for m, p in enumerate(pair_of) if p == pair and gain_of[m, unit] != 0.0]
                for pair, unit in enumerate(mover)]
        self._rows = np.full((n - 1, max(map(len, rows))), -1, dtype=np.int64)
        for pair, r in enumerate(rows):
            self._rows[pair, :len(r)] = r
        self._held = np.ones(n, dtype=bool)
        self._held[mover] = False
        self.gain_of = np.ascontiguousarray(gain_of, dtype=float)
        # its kernel loaded now, as the PID's are (:meth:`PIDController._warm_up`), on a copy of the
        # pairs' states
        self._offsets(0, self.u_prev[self.XA] + self.u_prev[self.XB], self.active.copy())

    def offsets(self, k: int, X_command: np.ndarray) -> np.ndarray:
        """(N,) the winch offsets (module docstring, compiled: :func:`_reactive_offsets`) from the
        units' commanded global x ``X_command`` (N,) [m] at sample k; the pairs' states updated."""
        return self._offsets(k, X_command, self.active)

    def _offsets(self, k: int, X_command: np.ndarray, active: np.ndarray) -> np.ndarray:
        """:meth:`offsets` with the pairs' states ``active`` (N − 1,) updated in place."""
        j = min(k + self.delay_steps, self.K - 1)
        X = np.ascontiguousarray(X_command, dtype=float)   # the type its kernel was loaded with
        return _reactive_offsets(self.u_prev, self.XB, X, self.safety.f[j], self.gain_of, self._rows, self.mover,
                                 self._held, active, self.threshold, self.hysteresis, self.du_max[self.XB[0]],
                                 BACK_OFF_SPEED_SHARE, self.travel)


@njit(cache=True)
def _reactive_offsets(u_prev: np.ndarray, XB: np.ndarray, X: np.ndarray, f: np.ndarray, gain_of: np.ndarray,
                      rows: np.ndarray, mover: np.ndarray, held: np.ndarray, active: np.ndarray, threshold: float,
                      hysteresis: float, step: float, back_share: float, travel: float) -> np.ndarray:
    """(N,) the reactive offsets [m] (module docstring; compiled, numba): from the offsets last sent
    ``u_prev[XB]``, the units ``held`` (N,) at zero, then pair by pair (N − 1; a pair sees the
    pairs before it moved) its least margin over its ``rows`` (indices into ``gain_of`` (3N−5, N),
    −1 padded) with the gaps ``D = diff(X) − f`` (f (N−1,) [m]), its state ``active`` (updated in
    place) and its ``mover``'s step toward its target, at most ``step`` [m] a period (``back_share``
    of it backing off toward zero); all within ``±travel`` [m]."""
    n = XB.shape[0]
    xb = np.empty(n)
    for u in range(n):
        xb[u] = 0.0 if held[u] else u_prev[XB[u]]
    for pair in range(mover.shape[0]):
        unit = mover[pair]
        D = X[pair + 1] - X[pair] - f[pair]
        # the pair's least margin, and the offset of its mover that brings it to the threshold
        # (for three units, pair 31: min(a1, b1) = d31 + xb1 (xb3 = 0); pair 53: d53 − xb5)
        margin, without = np.inf, np.inf
        for i in range(rows.shape[1]):
            m = rows[pair, i]
            if m < 0:
                break
            total, others = 0.0, 0.0
            for u in range(n):
                total += gain_of[m, u] * xb[u]
                others += gain_of[m, u] * (0.0 if u == unit else xb[u])
            margin = min(margin, D + total)
            without = min(without, D + others)
        need = (threshold - without) / gain_of[rows[pair, 0], unit]
        if margin < threshold:
            active[pair] = True
        elif margin > threshold + hysteresis:
            active[pair] = False
        if not active[pair]:
            target, rate = 0.0, back_share * step
        elif margin < threshold:
            target, rate = need, step
        else:
            target, rate = xb[unit], step
        xb[unit] += min(max(target - xb[unit], -rate), rate)
    for u in range(n):
        xb[u] = min(max(xb[u], -travel), travel)
    return xb
