"""The independent safety layer (seed paper §4.3.4): no command leaves a controller that would
make a margin negative when it takes effect.

A command is checked at the sample it takes effect (k + delay), against f of the reference there,
and — because a winch needs time to get out of the way — against the reference's own needs over
the next :data:`LOOK_AHEAD_S` too: the first (leftmost) winch is kept at least where it can still
reach, at 80 % of its acceleration, every offset its pair will need (``xb_1 ≥ −D_1`` with the gap
``D_1 = X_2 − X_1 − f_1``; for three units ``xb1 ≥ −d31``), the last winch likewise for the last
pair. If a margin would be negative or an outer winch is behind its floor, the offsets are moved
— the first unit's out to the left (``xb_1 ≥ −D_1 + max(xb_2, 0)``, which keeps ``a_1`` and the
second unit's left margin), the last unit's out to the right — with each unit's global x unchanged
(tracking is not touched) and no faster than the winches can move from where they are heading
(speed and acceleration per period). If that is not enough (an outer winch would leave its
travel, or, for four or more units, a margin between inner units is still negative), the inner
units are centred (offset 0) and the outer ones take what their travel allows; for four or more
units, if even that leaves a negative margin, the offsets become the per-sample best
(:meth:`gravcomp.pipeline.axes.UnitLayout.best_offsets`). A command that even so cannot be made
safe is flagged.
"""

from __future__ import annotations

import numpy as np

from gravcomp.mpc.compiled import clear_of, margin_terms
from gravcomp.mpc.interface import StepInfo, rate_limited
from gravcomp.pipeline.axes import THREE_UNITS, UnitLayout
from gravcomp.pipeline.campaign import Rig

LOOK_AHEAD_S = 1.0
"""How far ahead the safety layer looks at the reference's needs [s] (≥ the winches' stopping
time v_max / a)."""

REACH_ACCEL_SHARE = 0.8
"""Share of a winch's acceleration the look-ahead counts on to reach a later need [-]."""


def braking_allowance(xc: np.ndarray, rig: Rig, lag_s: float) -> np.ndarray:
    """(K, N−1) about how much a protective stop at each sample closes the gap of each neighbouring
    pair [m] (for three units the columns are the pairs 31 and 53), from the units' reference x
    (K, N), so that a controller holding its clearance plus this is not stopped
    (:mod:`gravcomp.mpc.supervisor`, whose bound is the guarantee; this is an estimate of it): each unit's
    beam brakes at its limit from the reference's speed ``v``, travelling ``v |v| / (2 a)``; the
    pair closes by the left unit's travel less the right one's, and, per beam, by what the
    supervisor's bound adds for the lag ``lag_s`` [s] (``2 |v| L + a L²``) and the sampled plant
    (``½ a T (L + |v| / a + T)``), and by a winch's ``a_w L² + ½ a_w T (2L + T)``."""
    v = np.gradient(xc, rig.period_s, axis=0) if len(xc) > 1 else np.zeros_like(xc)
    a, T = rig.beam.accel_max_m_s2, rig.period_s
    travel = v * np.abs(v) / (2 * a)
    # per beam: free for the lag (at v, or accelerating to v ± a L, which brakes v L further), the
    # sampled plant's ½ a T per second of motion; a winch at rest between them may move too
    speed = np.abs(v)
    latency = 2 * speed * lag_s + a * lag_s**2 + 0.5 * a * T * (lag_s + speed / a + T)
    aw = rig.winch.accel_max_m_s2
    winch = aw * lag_s**2 + 0.5 * aw * T * (2 * lag_s + T)
    close = travel[:, :-1] - travel[:, 1:] + latency[:, :-1] + latency[:, 1:] + winch
    return np.maximum(close, 0.0)


BEST_BACKOFF_M = 1e-3
"""Where the reference allows less than the clearance, the margins are asked for the per-sample
best less this [m] (the MPC's margin rows and the look-ahead of four or more units)."""


class OffsetEnvelope:
    """Four or more units: the offsets from which the next second's needs stay reachable.

    At every sample the offsets x that keep each margin of pair j ≥ ``c_j`` are difference
    constraints (:meth:`gravcomp.pipeline.axes.UnitLayout.best_margin`): ``x_{j+1} − x_j ≤ D_j − c_j``
    (beam against beam), ``x_k ≥ c_k − D_k`` for k ≤ N−3 (unit k+1 against beam k) and
    ``x_k ≤ D_{k−1} − c_{k−1}`` for k ≥ 2 (unit k−1 against beam k), within ``±B``; their
    solutions are closed under componentwise max and min, so they have a least and a largest one,
    the backward and forward recursions along the chain. ``c_j`` is the clearance plus the braking
    allowance of pair j, capped at the per-sample best less :data:`BEST_BACKOFF_M`. Over the look-ahead
    each later sample's constraints are relaxed by what the winches can travel by then (``r``: the
    bounds by r, the differences by 2r) and the tightest of each kept: a relaxation of "within
    reach of every later need", exact for the sample the command takes effect at.

    Args: xc (K, N), f (K, N−1) [m] of the reference; allow (K, N−1) the braking allowance [m];
    clearance_m [m]; travel_m: B [m]; reach: (L+1,) what a winch travels in 0 … L periods [m].
    """

    def __init__(self, layout: UnitLayout, xc: np.ndarray, f: np.ndarray, allow: np.ndarray, clearance_m: float,
                 travel_m: float, reach: np.ndarray) -> None:
        n, B = layout.n_units, float(travel_m)
        D = layout.gaps(xc, f)
        best = layout.best_margin(xc, f, B)
        c = np.minimum(clearance_m + allow, (best - BEST_BACKOFF_M)[:, None])
        w = D - c                                             # (K, n−1)
        lb = np.full((len(xc), n), -B)
        ub = np.full((len(xc), n), B)
        lb[:, : n - 2] = np.maximum(-B, c[:, : n - 2] - D[:, : n - 2])
        ub[:, 2:] = np.minimum(B, D[:, 1:] - c[:, 1:])
        K = len(xc)
        self.w, self.lb, self.ub = w.copy(), lb.copy(), ub.copy()
        for step, r in enumerate(reach[1:], start=1):
            later = np.minimum(np.arange(K) + step, K - 1)
            np.minimum(self.w, w[later] + 2 * r, out=self.w)
            np.maximum(self.lb, lb[later] - r, out=self.lb)
            np.minimum(self.ub, ub[later] + r, out=self.ub)

    def least(self, j: int, above: np.ndarray | None = None) -> np.ndarray:
        """(N,) the least offsets of sample j's (relaxed) constraints, each at least ``above``."""
        lb = self.lb[j] if above is None else np.maximum(self.lb[j], above)
        w = self.w[j]
        x = lb.copy()
        for m in range(len(x) - 2, -1, -1):                  # x_m ≥ x_{m+1} − w_m
            x[m] = max(x[m], x[m + 1] - w[m])
        return x

    def meets(self, j: int, x: np.ndarray) -> bool:
        """Whether offsets x (N,) meet sample j's (relaxed) constraints: bounds and differences."""
        return bool(np.all(x >= self.lb[j]) and np.all(x <= self.ub[j]) and np.all(np.diff(x) <= self.w[j]))

    def largest(self, j: int) -> np.ndarray:
        """(N,) the largest offsets of sample j's (relaxed) constraints."""
        x = self.ub[j].copy()
        w = self.w[j]
        for m in range(1, len(x)):                          # x_m ≤ x_{m−1} + w_{m−1}
            x[m] = min(x[m], x[m - 1] + w[m - 1])
        return x

    def target(self, j: int, wanted: np.ndarray, keep: bool = False) -> np.ndarray:
        """(N,) offsets near ``wanted`` that meet sample j's (relaxed) constraints (``keep``:
        ``wanted`` itself when it does); with room, halfway between the least solution at or above
        ``min(wanted, largest)`` (the nearest, but with some constraint tight) and the middle of the
        least and the largest solution (both are solutions, and the set is convex, so every point
        between them is one)."""
        wanted = np.asarray(wanted, dtype=float)
        if keep and self.meets(j, wanted):
            return wanted.copy()
        high = self.largest(j)
        near = self.least(j, np.minimum(wanted, high))
        return 0.5 * (near + 0.5 * (self.least(j) + high))


class SafetyLayer:
    """Args: rig; f: (K, N−1) boundaries of the reference's pairs [m]; delay_steps: τ / T;
    xc: (K, N) the units' reference x [m] (for the look-ahead; None: check k + delay only);
    clearance_m: what the look-ahead floors keep the margins above [m], plus the braking allowance
    of a stop with the supervisor's lag ``stop_lag_s`` [s]; layout: the units (N from it); warm_up:
    load the compiled check now, so that a controller's first step is timed as every other (False:
    at the first correction)."""

    def __init__(self, rig: Rig, f: np.ndarray, delay_steps: int, xc: np.ndarray | None = None,
                 clearance_m: float = 0.0, stop_lag_s: float = 0.0, layout: UnitLayout = THREE_UNITS,
                 warm_up: bool = True) -> None:
        self.layout = layout
        self.travel = rig.slider_travel_m
        self.f = np.asarray(f, dtype=float)
        self.delay_steps = delay_steps
        self.du_max = rig.winch.speed_max_m_s * rig.period_s
        self.ddu_max = rig.winch.accel_max_m_s2 * rig.period_s**2
        self._terms = margin_terms(layout)
        self._no_bias = np.zeros(layout.n_axes)
        if warm_up:
            clear_of(self._no_bias, self._no_bias, self.f[0], *self._terms, -np.inf, np.inf)
        self.need_first: np.ndarray | None = None
        self.need_last: np.ndarray | None = None
        self._floor_first: np.ndarray | None = None
        self._floor_last: np.ndarray | None = None
        if xc is not None:
            K = len(xc)
            f = self.f[:K]
            # xb_first ≥ need_first keeps a_1 and the second unit's left margin ≥ clearance (its
            # offset 0); xb_last ≤ need_last the last pair's, both plus what a protective stop
            # there would take from them (braking_allowance)
            allow = braking_allowance(xc, rig, stop_lag_s)
            gap = layout.gaps(xc, f)
            self.need_first = -gap[:, 0] + clearance_m + allow[:, 0]
            self.need_last = gap[:, -1] - clearance_m - allow[:, -1]
            L = int(np.ceil(LOOK_AHEAD_S / rig.period_s))
            t = np.arange(L + 1) * rig.period_s
            a = REACH_ACCEL_SHARE * rig.winch.accel_max_m_s2
            v = rig.winch.speed_max_m_s
            self.reach = np.where(t <= v / a, 0.5 * a * t**2, v * t - v * v / (2 * a))
            self._floor_first, self._floor_last = self._floors_from(self.need_first, self.need_last)
            if layout.n_units > 3:   # inner units with inner neighbours: every offset has its floors
                self.envelope = OffsetEnvelope(layout, xc, f, allow, clearance_m, self.travel, self.reach)

    envelope: OffsetEnvelope | None = None
    """The look-ahead of four or more units (None: three units, or no look-ahead)."""

    def effective(self, k: int) -> int:
        """The sample a command at k takes effect at (k + delay, within the reference)."""
        return min(k + self.delay_steps, len(self.f) - 1)

    def _envelope_sample(self, k: int) -> int:
        """The envelope's row for a command at k (the envelope covers the look-ahead's samples)."""
        if self.envelope is None:    # pragma: no cover - callers check
            raise ValueError("no envelope: three units, or no look-ahead")
        return min(self.effective(k), len(self.envelope.w) - 1)

    def bounds(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(N,), (N,) the least and largest offset of each unit [m] from which the next second's
        needs stay reachable: for three units the first and last winch's :meth:`floors` (the
        middle one free), for four or more the :class:`OffsetEnvelope`'s."""
        n = self.layout.n_units
        if self.envelope is not None:
            j = self._envelope_sample(k)
            return self.envelope.least(j), self.envelope.largest(j)
        low, high = np.full(n, -np.inf), np.full(n, np.inf)
        low[0], high[-1] = self.floors(k)
        return low, high

    def target(self, k: int, wanted: np.ndarray, keep: bool = False) -> np.ndarray:
        """(N,) the offsets to head for [m]: ``wanted`` within the look-ahead's bounds (three units:
        the first and last winch held at their floors; four or more: :meth:`OffsetEnvelope.target`,
        ``keep``: ``wanted`` itself where it meets the look-ahead, for a layout held on purpose)."""
        if self.envelope is not None:
            return self.envelope.target(self._envelope_sample(k), wanted, keep)
        B = self.travel
        low_first, high_last = self.floors(k)
        out = np.asarray(wanted, dtype=float).copy()
        out[0], out[-1] = max(out[0], min(low_first, B)), min(out[-1], max(high_last, -B))
        return out

    def floors(self, k: int) -> tuple[float, float]:
        """The least first offset and the largest last offset [m] from which the next second's
        needs stay reachable."""
        if self._floor_first is None or self._floor_last is None:      # no look-ahead (both are set together)
            return -np.inf, np.inf
        j0 = min(k + self.delay_steps, len(self._floor_first) - 1)
        return float(self._floor_first[j0]), float(self._floor_last[j0])

    def _floors_from(self, need_first: np.ndarray, need_last: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K,), (K,) :meth:`floors` from each sample j0: ``max_i (need_first[j0 + i] − reach[i])`` and
        ``min_i (need_last[j0 + i] + reach[i])`` over the look-ahead's i (within the reference),
        for every j0 at once (the same differences, so the same floors)."""
        K = len(need_first)
        first, last = np.full(K, -np.inf), np.full(K, np.inf)
        for i, r in enumerate(self.reach[:K]):
            np.maximum(first[: K - i], need_first[i:] - r, out=first[: K - i])
            np.minimum(last[: K - i], need_last[i:] + r, out=last[: K - i])
        return first, last

    def correct(self, command: np.ndarray, k: int, u_prev: np.ndarray, du_prev: np.ndarray,
                rec: StepInfo, bias: np.ndarray | None = None) -> np.ndarray:
        """The command (3N,), corrected if needed; ``rec.corrected`` / ``rec.unsafe`` say what happened.

        ``bias`` (3N,) [m]: where the axes sit from their commands (the MPC's input-bias estimate,
        :mod:`gravcomp.mpc.estimator`): the margins are judged on ``command + bias``, and the
        corrected offsets are commanded less it."""
        if self.envelope is None:   # the common case first, compiled: every margin ≥ 0 and the floors held
            low_first, high_last = self.floors(k)
            B = self.travel
            if clear_of(command, self._no_bias if bias is None else bias, self.f[self.effective(k)],
                        *self._terms, min(low_first, B), max(high_last, -B)):
                return command
        if bias is not None and np.any(bias):
            out = self.correct(command + bias, k, u_prev + bias, du_prev, rec)
            return out - bias if rec.corrected else command
        lay = self.layout
        XA, XB = lay.xa, lay.xb
        j = self.effective(k)
        f = self.f[j]
        xa, xb = command[XA], command[XB]
        B = self.travel
        X = xa + xb
        if self.envelope is not None:
            # within every unit's bounds: the current sample's margins are checked here, the look-ahead's
            # differences are the target's to meet (holding them here too stopped the baselines on
            # examples/four_point: the corrections jump the winches), the supervisor is the guarantee
            low, high = self.bounds(k)
            if lay.margins(xa, xb, f).min() >= 0.0 and np.all(xb >= np.minimum(low, B)) \
                    and np.all(xb <= np.maximum(high, -B)):
                return command
            rec.corrected = True
            return self._move(command, X, self.target(k, xb), u_prev, du_prev, f, rec)
        low_first, high_last = self.floors(k)     # the compiled check above failed: correct
        low_first, high_last = min(low_first, B), max(high_last, -B)
        rec.corrected = True
        D = lay.gaps(X, f)
        d_first, d_last = float(D[0]), float(D[-1])
        many = lay.n_units > 3
        new = xb.copy()
        new[0] = max(new[0], -d_first + max(new[1], 0.0), low_first)
        new[-1] = min(new[-1], d_last + min(new[-2], 0.0), high_last)
        if new[0] > B or new[-1] < -B or (many and lay.margins(X - new, new, f).min() < 0.0):
            # centre the inner units and use the full travel of the outer ones
            new[1:-1] = 0.0
            new[0] = min(max(xb[0], -d_first), B)
            new[-1] = max(min(xb[-1], d_last), -B)
            if many and lay.margins(X - new, new, f).min() < 0.0:
                new = lay.best_offsets(X, f, B)[1]
        return self._move(command, X, new, u_prev, du_prev, f, rec)

    def _move(self, command: np.ndarray, X: np.ndarray, new: np.ndarray, u_prev: np.ndarray, du_prev: np.ndarray,
              f: np.ndarray, rec: StepInfo) -> np.ndarray:
        """The command with the offsets moved toward ``new`` as fast as the winches can, each unit's
        global x ``X`` kept; ``rec.unsafe`` when a margin is still negative."""
        lay = self.layout
        XA, XB = lay.xa, lay.xb
        prev, dprev = u_prev[XB], du_prev[XB]
        new = rate_limited(new, prev, dprev, self.du_max, self.ddu_max)
        out = command.copy()
        out[XB] = new
        out[XA] = X - new
        rec.unsafe = bool(lay.margins(out[XA], new, f).min() < 0.0)
        return out
