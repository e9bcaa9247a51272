"""The arm as the rig really sees it: a simulated arm that deviates from its plan, and the rig's
estimate of where along its path the arm is, from the interfaces it measures.

**The simulated arm** (:class:`SimulatedArm`, campaign ``[arm]``). The arm runs its planned
trajectory late or early and a little fast or slow: at loop time ``t`` it is at the reference's
time

    s(t) = clip((t − d) (1 + e), 0, t_end)

(``d`` = ``start_delay_s``, ``e`` = ``speed_error``), and every interface sits a constant
``path_offset_m`` (x, z in frame A) from its planned position. Its interface velocities are the
reference's at ``s(t)`` times ``ds/dt`` (``1 + e`` while it moves, 0 before it starts and after
it ends). The rig measures the interfaces (x and z, frame A) ``measurement_latency_s`` late, with
Gaussian noise of ``measurement_noise_m`` per coordinate. The rehearsal runs until the arm has
finished (``t_end / (1 + e) + d``) or the reference's length, whichever is longer; tracking error
and margins are judged against the true arm, its boundaries ``f`` computed from its own z
positions and velocities.

**The rig's estimate** (:class:`ArmTracker`). From each measurement ``y`` (n, 2) the tracker
updates the arm's progress ``ŝ`` [samples of the reference] and each interface's offset ``ô`` from
its path (n, 2) [m]: predicted ``ŝ⁻ = ŝ + ρ`` (ρ the progress rate, 1 nominally), then the best
fit within :data:`SEARCH_SAMPLES` of it,

    s* = argmin_s ‖y − ô − p(s)‖² / σ² + ((s − ŝ⁻) / S)²,

(p the reference's interfaces; σ the measurement noise, at least :data:`PROGRESS_EPS_M`; S
:data:`PROGRESS_PRIOR_SAMPLES`: where the arm is at rest every s fits and the prediction stands),
on the samples and refined by a parabola through the best three; ``ŝ = ŝ⁻ + κ (s* − ŝ⁻)``, ``ρ ← ρ +
κ_ρ w clip(s* − ŝ⁻, ±1)`` while the path moves more than ε a sample (a late, early, slow or fast arm
is learnt), weighted by ``w = v² / (v² + σ²)``, ``v² = Σ_i |dp_i/ds|²`` (the fit's variance is σ² /
v² samples²: with 0.5 mm of noise on a path moving 0.1 mm a sample, unweighted steps walked the rate
to 0.92 on an arm running at 1.016, and the tracker, coasting through a rest at that rate, came out
of it 64 samples behind and lost the arm), and the part of the residual at ŝ across the path into
``ô`` by ``κ_o``, ``ô`` within :data:`OFFSET_MAX_M` (the part along the path is the progress's: were
the offset to take it, the fit would be satisfied at the wrong progress and the estimate could drift
off the arm). The measurement is ``λ`` old, so the arm is now at ``ŝ + ρ λ / T``: the controllers
read their reference at ``k = round(ŝ + ρ λ / T)`` (the MPC between samples, at ŝ + ρ λ / T) and
track the reference there plus the deviation ``p(ŝ + ρ λ / T) + ô − p(k)``
(:attr:`ArmEstimate.deviation_m`): the plan supplies feed-forward, the rig follows the arm it
measures. An interface measured more than :data:`LOCK_LOSS_M` from where the tracker puts it for
:data:`LOCK_LOSS_PERIODS` periods in a row means the tracker has lost the arm
(:attr:`ArmEstimate.lost_m`): the rehearsal stops the rig, as the interlock would.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from gravcomp.pipeline.campaign import ArmSettings, Rig
from gravcomp.pipeline.collision import pair_boundaries
from gravcomp.pipeline.reference import Reference

PROGRESS_EPS_M = 1e-4
"""The least measurement noise the progress fit assumes [m]: where the path moves less than this
per sample (10 mm/s at 10 ms) the fit leans on the predicted progress, so that a few µm of offset
error do not pull it along a path that is coming to rest."""

PROGRESS_PRIOR_SAMPLES = 5.0
"""S: how far from the predicted progress the fit expects the arm [samples]."""

SEARCH_SAMPLES = 50
"""The fit searches this far either side of the predicted progress [samples]."""

PROGRESS_GAIN = 0.5
"""κ: share of the fit's correction taken per period [-] (filters the measurement noise)."""

RATE_GAIN = 0.0025
"""κ_ρ: how fast the progress rate learns from the steps [-] (a time constant of 400 observable
periods). With 0.01, 0.5 mm of measurement noise (the wide sweep box's) walked the rate 4 % off an
arm running 1.6 % fast, weighted as it is (10 % unweighted); with 0.0025, 1.2–1.8 % over six noise
seeds, and the progress the tracker coasts through the campaign's rests on comes out of them
within 29 samples of the arm's (the search reaches 50)."""

RATE_RANGE = (0.5, 1.5)
"""The progress rate the tracker may learn [samples per period]."""

OFFSET_GAIN = 0.02
"""κ_o: share of the residual across the path taken into the offset per period [-]."""

LOCK_LOSS_M = 0.01
"""An interface measured this far from where the tracker puts it (its path at the estimated
progress plus its offset) [m], or :data:`LOCK_LOSS_SIGMAS` of the measurement noise when that is
more, is not where the rig thinks: over :data:`LOCK_LOSS_PERIODS` periods in a row the tracker has
lost the arm (an arm off its path by more than :data:`OFFSET_MAX_M`, or further from its predicted
progress than the search reaches), and the rig follows an arm that is not there. Tracked, the
residual stays within 0.5 mm at the nominal box's worst arm and 2.4 mm at the wide box's (0.5 mm
noise, 30 ms latency) on the default campaign."""

LOCK_LOSS_SIGMAS = 10.0
"""The lock-loss threshold in measurement-noise standard deviations, where that exceeds
:data:`LOCK_LOSS_M` [-]."""

LOCK_LOSS_PERIODS = 10
"""Periods in a row beyond the lock-loss threshold before the arm counts as lost."""

OFFSET_MAX_M = 0.05
"""The largest offset of an interface from its path the tracker follows [m]."""


def _at(a: np.ndarray, s: np.ndarray | float) -> np.ndarray:
    """``a`` (K, …) at fractional sample(s) ``s``, linearly interpolated, clipped to [0, K − 1]."""
    if isinstance(s, float) and len(a) > 1:            # one sample (each measurement): the same sums
        one = min(max(s, 0.0), len(a) - 1.0)
        j = min(int(one), len(a) - 2)
        v = one - j
        return (1.0 - v) * a[j] + v * a[j + 1]
    s = np.clip(np.asarray(s, dtype=float), 0.0, len(a) - 1.0)
    i = np.minimum(np.floor(s).astype(int), len(a) - 2) if len(a) > 1 else np.zeros_like(s, dtype=int)
    w = (s - i).reshape(np.shape(s) + (1,) * (a.ndim - 1))
    return (1.0 - w) * a[i] + w * a[np.minimum(i + 1, len(a) - 1)]


class SimulatedArm:
    """The true arm of one rehearsal (module docstring).

    Args:
        reference: the planned trajectory. settings: ``[arm]``. period_s: T [s]. seed: of the
            measurement noise.

    Attributes:
        samples: loop samples until the arm has finished (at least the reference's).
        position: (samples, n, 3) the true interfaces [m], frame A. velocity: (samples, n, 3) [m/s].
    """

    def __init__(self, reference: Reference, settings: ArmSettings, period_s: float, seed: int) -> None:
        self.settings = settings
        self.T = T = period_s
        d, e = settings.start_delay_s, settings.speed_error
        t_end = float(reference.t_s[-1])
        finish = t_end / (1.0 + e) + max(d, 0.0)
        self.samples = max(reference.samples, math.ceil(finish / T - 1e-9) + 1)
        t = T * np.arange(self.samples)
        raw = (t - d) * (1.0 + e)
        s = np.clip(raw, 0.0, t_end)
        moving = (raw > 0.0) & (raw < t_end)
        # the reference's sample at each loop sample (its clock is uniform at T)
        self.progress = s / T
        """(samples,) where along the reference the arm is [samples]."""
        offset = np.zeros(3)
        offset[0], offset[2] = settings.path_offset_m
        self.position = _at(reference.position, self.progress) + offset
        self.velocity = _at(reference.velocity, self.progress) * np.where(moving, 1.0 + e, 0.0)[:, None, None]
        self.rng = np.random.default_rng([seed, 3])
        self._measured = np.ascontiguousarray(self.position[:, :, ::2])   # (samples, n, 2) the x and z measured

    def f(self, rig: Rig) -> np.ndarray:
        """(samples, n−1) the boundaries of the pairs along the true arm [m]."""
        return pair_boundaries(self.position[:, :, 2], self.velocity[:, :, 2], rig)

    def measure(self, k: int) -> np.ndarray:
        """(n, 2) the interfaces' x and z as the rig measures them at loop sample k [m]: the true
        ones ``measurement_latency_s`` earlier, plus noise."""
        s = self.settings
        late = k - s.measurement_latency_s / self.T
        y = _at(self._measured, max(late, 0.0))
        if s.measurement_noise_m > 0:
            y = y + self.rng.normal(0.0, s.measurement_noise_m, y.shape)
        return y


@dataclass(frozen=True)
class ArmEstimate:
    """Where the rig thinks the arm is now.

    Attributes:
        k: the reference sample the arm is nearest now (the controllers read their reference there).
        deviation_m: (n, 2) the arm's interfaces (x, z in frame A) less the reference's at ``k``
            [m]: the controllers track the reference plus this.
        progress: where along the reference the arm is now [samples] (``k`` rounds it).
        lost_m: the largest distance of an interface from where the tracker puts it [m] when the
            arm counts as lost (:data:`LOCK_LOSS_M`), else None.
    """

    k: int
    deviation_m: np.ndarray
    progress: float
    lost_m: float | None = None


class ArmTracker:
    """The rig's estimate of the arm's progress and offset from its measured interfaces (module
    docstring).

    Args: reference: the planned trajectory; latency_s: the measurement's (calibrated) latency
    [s]; period_s: T [s]; noise_m: the measurement's noise (its spec) [m].
    """

    def __init__(self, reference: Reference, latency_s: float, period_s: float, noise_m: float = 0.0) -> None:
        self.p = np.ascontiguousarray(reference.position[:, :, ::2])                 # (K, n, 2)
        self.lead = latency_s / period_s
        self.sigma_m = max(noise_m, PROGRESS_EPS_M)
        self.inv_var = 1.0 / self.sigma_m**2
        self.lock_loss_m = max(LOCK_LOSS_M, LOCK_LOSS_SIGMAS * noise_m)
        self.K = len(self.p)
        self.reset()

    def reset(self) -> None:
        """The arm at its first sample, on its path, at the nominal rate."""
        self.s = 0.0
        self.rate = 1.0
        self.offset = np.zeros(self.p.shape[1:])
        self.far_periods = 0
        """Periods in a row an interface was measured beyond the lock-loss threshold."""

    def start(self, measured_m: np.ndarray) -> None:
        """The arm measured at rest before the start (n, 2) [m]: its offset from the first sample."""
        self.reset()
        self.offset = np.clip(np.asarray(measured_m, dtype=float) - self.p[0], -OFFSET_MAX_M, OFFSET_MAX_M)

    def update(self, measured_m: np.ndarray) -> ArmEstimate:
        """Take one measurement (n, 2) [m] of the interfaces; where the arm is now."""
        self.s, self.rate, miss_m, now, k, deviation = _track(
            self.p, np.asarray(measured_m, dtype=float), self.offset, self.s, self.rate, self.inv_var,
            self.sigma_m**2, self.lead)
        self.far_periods = self.far_periods + 1 if miss_m > self.lock_loss_m else 0
        lost = miss_m if self.far_periods >= LOCK_LOSS_PERIODS else None
        return ArmEstimate(k, deviation, now, lost)


@njit(cache=True, error_model="numpy")
def _point(p: np.ndarray, s: float, out: np.ndarray) -> None:
    """``out`` (n, 2) ← ``p`` (K, n, 2) at the fractional sample s, as :func:`_at` (the same sums)."""
    K = p.shape[0]
    one = min(max(s, 0.0), K - 1.0)
    j = min(int(one), K - 2)
    v = one - j
    for i in range(p.shape[1]):
        for c in range(p.shape[2]):
            out[i, c] = (1.0 - v) * p[j, i, c] + v * p[j + 1, i, c]


@njit(cache=True, error_model="numpy")
def _track(p: np.ndarray, measured: np.ndarray, offset: np.ndarray, s_prev: float, rate: float, inv_var: float,
           sigma2: float, lead: float) -> tuple[float, float, float, float, int, np.ndarray]:
    """One period of :meth:`ArmTracker.update` (compiled, numba; the module docstring's sums):
    ``p`` (K, n, 2) the reference's interfaces [m], ``measured`` (n, 2) [m]; updates ``offset``
    (n, 2) [m] in place; returns the progress ŝ and rate ρ, the largest distance of an interface
    from where the tracker puts it [m], where the arm is now (ŝ + ρ λ / T), the sample k nearest it
    and the deviation (n, 2) [m] of the arm from the reference there (:attr:`ArmEstimate.deviation_m`)."""
    K, n = p.shape[0], p.shape[1]
    s = min(s_prev + rate, K - 1.0)
    lo = max(0, int(s) - SEARCH_SAMPLES)
    hi = min(K - 1, int(s) + SEARCH_SAMPLES + 1)
    cost = np.empty(hi - lo + 1)
    for q in range(hi - lo + 1):
        # the squared miss summed as numpy's einsum sums it here (x and z in two accumulators),
        # so the compiled tracker gives the array version's progress to the bit (measured for three units)
        miss_x, miss_z = 0.0, 0.0
        for i in range(n):
            e = measured[i, 0] - offset[i, 0] - p[lo + q, i, 0]
            miss_x += e * e
            e = measured[i, 1] - offset[i, 1] - p[lo + q, i, 1]
            miss_z += e * e
        cost[q] = (miss_x + miss_z) * inv_var + ((lo + q - s) / PROGRESS_PRIOR_SAMPLES) ** 2
    j = int(np.argmin(cost))
    fit = float(lo + j)
    if 0 < j < len(cost) - 1:            # the parabola through the best three
        curvature = cost[j - 1] - 2.0 * cost[j] + cost[j + 1]
        if curvature > 0:
            fit += 0.5 * (cost[j - 1] - cost[j + 1]) / curvature
    step = fit - s
    ahead, behind = np.empty((n, 2)), np.empty((n, 2))
    _point(p, min(s + 1.0, K - 1.0), ahead)
    _point(p, max(s - 1.0, 0.0), behind)
    speed2 = 0.0                          # Σ |dp/ds|² over the interfaces [m² per sample²]
    for i in range(n):
        for c in range(2):
            speed2 += (ahead[i, c] - behind[i, c]) ** 2
    speed2 *= 0.25
    s = min(max(s + PROGRESS_GAIN * step, 0.0), K - 1.0)
    if speed2 > PROGRESS_EPS_M**2 and 0.0 < s < K - 1.0:   # the rate is observable
        # weighted by what the fit tells: its variance is σ² / Σ|dp/ds|² [samples²]
        weight = speed2 / (speed2 + sigma2)
        rate = min(max(rate + RATE_GAIN * weight * min(max(step, -1.0), 1.0), RATE_RANGE[0]), RATE_RANGE[1])
    here = np.empty((n, 2))
    _point(p, s, here)
    residual = measured - here - offset
    miss2 = 0.0
    for i in range(n):
        miss2 = max(miss2, residual[i, 0] ** 2 + residual[i, 1] ** 2)
    _point(p, min(s + 1.0, K - 1.0), ahead)
    _point(p, max(s - 1.0, 0.0), behind)
    along = ahead - behind
    tt, across = 0.0, 0.0
    for i in range(n):
        for c in range(2):
            tt += along[i, c] ** 2
            across += residual[i, c] * along[i, c]
    if tt > PROGRESS_EPS_M**2:                  # the progress's part of the residual is not an offset
        residual -= across / tt * along
    for i in range(n):
        for c in range(2):
            offset[i, c] = min(max(offset[i, c] + OFFSET_GAIN * residual[i, c], -OFFSET_MAX_M), OFFSET_MAX_M)
    now = min(s + rate * lead, K - 1.0)
    k = int(np.rint(now))
    _point(p, now, here)
    return s, rate, math.sqrt(miss2), now, k, here + offset - p[k]
