"""The paper's comparative avoidance strategy (§4.3.3): act only when a collision is imminent.

The units track the reference as the PID does (:mod:`gravcomp.mpc.pid`); the winch offsets stay at zero
until a margin of a pair (at the time the command takes effect) falls below the threshold
``controller.reactive_threshold_m``; then the outer unit of that pair (winch 1 for a1/b1, winch 5
for a2/b2) moves out, as fast as the winch can, to restore the threshold; once the pair's margin
is above the threshold plus ``reactive_hysteresis_m`` the offset backs off toward zero at half
speed. Winch 3 stays at zero, the beams absorb the offsets (``xa = X − xb``) and an offset can
run into its travel limit. The safety layer stays active.
"""

from __future__ import annotations

import numpy as np

from gravcomp.mpc.pid import BACK_OFF_SPEED_SHARE, PIDController, PIDGains
from gravcomp.pipeline.axes import XB
from gravcomp.pipeline.campaign import Campaign
from gravcomp.pipeline.collision import gaps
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
        self.active = [False, False]   # pairs 31 and 53

    def offsets(self, k: int, X_command: np.ndarray) -> np.ndarray:
        j = min(k + self.delay_steps, self.K - 1)
        xb = self.u_prev[XB].copy()
        d31, d53 = map(float, gaps(X_command, self.safety.f31[j], self.safety.f53[j]))
        step = self.du_max[XB[0]]
        # pair 31: min(a1, b1) = d31 + xb1 (xb3 = 0); pair 53: min(a2, b2) = d53 − xb5
        for pair, unit, margin, need in ((0, 0, d31 + xb[0], self.threshold - d31),
                                         (1, 2, d53 - xb[2], d53 - self.threshold)):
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
            xb[unit] += np.clip(target - xb[unit], -rate, rate)
        xb[1] = 0.0
        return np.clip(xb, -self.travel, self.travel)
