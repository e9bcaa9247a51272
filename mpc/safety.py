"""The independent safety layer (seed paper §4.3.4): no command leaves a controller that would
make a margin negative when it takes effect.

A command is checked at the sample it takes effect (k + delay), against f of the reference there,
and — because a winch needs time to get out of the way — against the reference's own needs over
the next :data:`LOOK_AHEAD_S` too: winch 1 is kept at least where it can still reach, at 80 % of
its acceleration, every offset the pair 31 will need (``xb1 ≥ −d31`` with ``d31 = xc3 − xc1 − f31``),
winch 5 likewise for the pair 53. If a margin would be negative or a winch is behind its floor,
the offsets are moved — unit 1's out to the left, unit 5's out to the right, unit 3 centred if
that is not enough — with each unit's global x unchanged (tracking is not touched) and no faster
than the winches can move from where they are heading (speed and acceleration per period). A
command that even so cannot be made safe is flagged.
"""

from __future__ import annotations

import numpy as np

from gravcomp.mpc.interface import StepInfo, rate_limited
from gravcomp.pipeline.axes import XA, XB
from gravcomp.pipeline.campaign import Rig
from gravcomp.pipeline.collision import gaps, margins

LOOK_AHEAD_S = 1.0
"""How far ahead the safety layer looks at the reference's needs [s] (≥ the winches' stopping
time v_max / a)."""

REACH_ACCEL_SHARE = 0.8
"""Share of a winch's acceleration the look-ahead counts on to reach a later need [-]."""


def braking_allowance(xc: np.ndarray, rig: Rig, lag_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(K,), (K,) about how much a protective stop at each sample closes the gaps of the pairs 31
    and 53 [m], so that a controller holding its clearance plus this is not stopped
    (:mod:`gravcomp.mpc.supervisor`, whose bound is the guarantee; this is an estimate of it): each unit's
    beam brakes at its limit from the reference's speed ``v``, travelling ``v |v| / (2 a)``; the
    pair closes by the left unit's travel less the right one's, and, per beam, by what the
    supervisor's bound adds for the lag ``lag_s`` [s] (``2 |v| L + a L²``) and the sampled plant
    (``½ a T (L + |v| / a + T)``), and by the middle winch's ``a_w L² + ½ a_w T (2L + T)``."""
    v = np.gradient(xc, rig.period_s, axis=0) if len(xc) > 1 else np.zeros_like(xc)
    a, T = rig.beam.accel_max_m_s2, rig.period_s
    travel = v * np.abs(v) / (2 * a)
    # per beam: free for the lag (at v, or accelerating to v ± a L, which brakes v L further), the
    # sampled plant's ½ a T per second of motion; the middle unit's winch, at rest, may move too
    speed = np.abs(v)
    latency = 2 * speed * lag_s + a * lag_s**2 + 0.5 * a * T * (lag_s + speed / a + T)
    aw = rig.winch.accel_max_m_s2
    winch = aw * lag_s**2 + 0.5 * aw * T * (2 * lag_s + T)
    close31 = travel[:, 0] - travel[:, 1] + latency[:, 0] + latency[:, 1] + winch
    close53 = travel[:, 1] - travel[:, 2] + latency[:, 1] + latency[:, 2] + winch
    return np.maximum(close31, 0.0), np.maximum(close53, 0.0)


class SafetyLayer:
    """Args: rig; f31, f53: (K,) boundaries of the reference [m]; delay_steps: τ / T;
    xc: (K, 3) the units' reference x [m] (for the look-ahead; None: check k + delay only);
    clearance_m: what the look-ahead floors keep the margins above [m], plus the braking allowance
    of a stop with the supervisor's lag ``stop_lag_s`` [s]."""

    def __init__(self, rig: Rig, f31: np.ndarray, f53: np.ndarray, delay_steps: int,
                 xc: np.ndarray | None = None, clearance_m: float = 0.0, stop_lag_s: float = 0.0) -> None:
        self.travel = rig.slider_travel_m
        self.f31, self.f53 = f31, f53
        self.delay_steps = delay_steps
        self.du_max = rig.winch.speed_max_m_s * rig.period_s
        self.ddu_max = rig.winch.accel_max_m_s2 * rig.period_s**2
        self.need1: np.ndarray | None = None
        self.need5: np.ndarray | None = None
        if xc is not None:
            K = len(xc)
            f31, f53 = np.asarray(f31)[:K], np.asarray(f53)[:K]
            # xb1 ≥ need1 keeps a1, b1 ≥ clearance (xb3 = 0); xb5 ≤ need5 keeps a2, b2 ≥ clearance,
            # both plus what a protective stop there would take from them (braking_allowance)
            allow31, allow53 = braking_allowance(xc, rig, stop_lag_s)
            self.need1 = -(xc[:, 1] - xc[:, 0] - f31) + clearance_m + allow31
            self.need5 = xc[:, 2] - xc[:, 1] - f53 - clearance_m - allow53
            L = int(np.ceil(LOOK_AHEAD_S / rig.period_s))
            t = np.arange(L + 1) * rig.period_s
            a = REACH_ACCEL_SHARE * rig.winch.accel_max_m_s2
            v = rig.winch.speed_max_m_s
            self.reach = np.where(t <= v / a, 0.5 * a * t**2, v * t - v * v / (2 * a))

    def floors(self, k: int) -> tuple[float, float]:
        """The least xb1 and the largest xb5 [m] from which the next second's needs stay reachable."""
        if self.need1 is None or self.need5 is None:      # no look-ahead (both are set together)
            return -np.inf, np.inf
        j0 = min(k + self.delay_steps, len(self.need1) - 1)
        j1 = min(j0 + len(self.reach), len(self.need1))
        reach = self.reach[: j1 - j0]
        return float(np.max(self.need1[j0:j1] - reach)), float(np.min(self.need5[j0:j1] + reach))

    def correct(self, command: np.ndarray, k: int, u_prev: np.ndarray, du_prev: np.ndarray,
                rec: StepInfo) -> np.ndarray:
        """The command (9,), corrected if needed; ``rec.corrected`` / ``rec.unsafe`` say what happened."""
        j = min(k + self.delay_steps, len(self.f31) - 1)
        f31, f53 = self.f31[j], self.f53[j]
        xa, xb = command[XA], command[XB]
        low1, high5 = self.floors(k)
        B = self.travel
        low1, high5 = min(low1, B), max(high5, -B)
        if margins(xa, xb, f31, f53).min() >= 0.0 and xb[0] >= low1 and xb[2] <= high5:
            return command
        rec.corrected = True
        X = xa + xb
        d31, d53 = map(float, gaps(X, f31, f53))
        new = xb.copy()
        new[0] = max(new[0], -d31 + max(new[1], 0.0), low1)
        new[2] = min(new[2], d53 + min(new[1], 0.0), high5)
        if new[0] > B or new[2] < -B:  # centre unit 3 and use the full travel of 1 and 5
            new[1] = 0.0
            new[0] = min(max(xb[0], -d31), B)
            new[2] = max(min(xb[2], d53), -B)
        prev, dprev = u_prev[XB], du_prev[XB]
        new = rate_limited(new, prev, dprev, self.du_max, self.ddu_max)
        out = command.copy()
        out[XB] = new
        out[XA] = X - new
        rec.unsafe = bool(margins(out[XA], new, f31, f53).min() < 0.0)
        return out
