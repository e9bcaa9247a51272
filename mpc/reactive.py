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

from gravcomp.mpc.interface import clip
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
        self.pair_of, self.gain_of = lay.margin_offset_maps()       # margin m = D[pair] + G[m] · xb
        self.mover = [j if j < (n - 1) / 2 else j + 1 for j in range(n - 1)]
        self.active = [False] * (n - 1)   # for three units, the pairs 31 and 53
        # each pair's margins its mover's offset enters, and the units no pair moves (held at zero)
        self._rows = [[m for m, p in enumerate(self.pair_of) if p == pair and self.gain_of[m, unit] != 0.0]
                      for pair, unit in enumerate(self.mover)]
        self._unmoved = np.array([u for u in range(n) if u not in set(self.mover)], dtype=int)

    def offsets(self, k: int, X_command: np.ndarray) -> np.ndarray:
        j = min(k + self.delay_steps, self.K - 1)
        xb = self.u_prev[self.XB].copy()
        D = self.unit_layout.gaps(X_command, self.safety.f[j])
        step = self.du_max[self.XB[0]]
        xb[self._unmoved] = 0.0
        for pair, unit in enumerate(self.mover):
            # the pair's least margin, and the offset of its mover that brings it to the threshold
            # (for three units, pair 31: min(a1, b1) = d31 + xb1 (xb3 = 0); pair 53: d53 − xb5)
            rows = self._rows[pair]
            values = [D[pair] + float(self.gain_of[m] @ xb) for m in rows]
            margin = min(values)
            sign = self.gain_of[rows[0], unit]
            others = xb.copy()
            others[unit] = 0.0
            need = (self.threshold - min(D[pair] + float(self.gain_of[m] @ others) for m in rows)) / sign
            if margin < self.threshold:
                self.active[pair] = True
            elif margin > self.threshold + self.hysteresis:
                self.active[pair] = False
            if not self.active[pair]:
                target, rate = 0.0, BACK_OFF_SPEED_SHARE * step
            elif margin < self.threshold:
                target, rate = need, step
            else:
                target, rate = xb[unit], step
            xb[unit] += clip(target - xb[unit], -rate, rate)
        return clip(xb, -self.travel, self.travel)
