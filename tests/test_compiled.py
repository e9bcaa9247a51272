"""The compiled kernels of the control step against their array versions.

Each kernel (numba) replaced numpy code that sat in the same place; that code is kept here as the
oracle, verbatim but for its object's attribute names. The kernels do the same sums in the same
order, so the results are compared for equality, bit for bit, except where the array version
summed through BLAS or numpy's pairwise sums (the crude stop bound's ``M y``; the response
estimate's residuals, which only choose the delay in use): there, to :data:`ULP_TOL_M`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gravcomp.mpc.arm import (
    OFFSET_GAIN,
    OFFSET_MAX_M,
    PROGRESS_EPS_M,
    PROGRESS_GAIN,
    PROGRESS_PRIOR_SAMPLES,
    RATE_GAIN,
    RATE_RANGE,
    SEARCH_SAMPLES,
    ArmTracker,
    _at,
)
from gravcomp.mpc.compiled import margin_terms, sample_margins
from gravcomp.mpc.controller import (
    FAST_PATH_TOL,
    TRACKING_STEP_LIMIT_M,
    MPCController,
    _limit_rhs,
    _rows,
    correction_profile,
)
from gravcomp.mpc.estimator import (
    DELAY_SWITCH_SHARE,
    GAIN_DEADBAND,
    GAIN_LEARN_STEP_M,
    GAIN_RANGE,
    ResponseEstimate,
    delayed_at,
    whole_and_fraction,
)
from gravcomp.mpc.interface import Measurement, braking_speed, clip, rate_limited
from gravcomp.mpc.plant import BRAKING_GAP_PERIODS, Health, Plant
from gravcomp.mpc.supervisor import Supervisor, all_finite, least
from gravcomp.pipeline.axes import UnitLayout, tracked
from gravcomp.pipeline.campaign import PlantSettings, SupervisorSettings

ULP_TOL_M = 1e-15
"""Agreement where the array version summed in another order [m] (a few ulp of 1 m)."""

FAST = settings(max_examples=40, deadline=None)


# ---------------------------------------------------------------- the array versions (oracles)

def array_profile(position, rate, target, rate_max, accel, steps):
    out = np.empty((steps, len(position)))
    p = np.array(position, dtype=float)
    r = np.array(rate, dtype=float)
    quarter_a2, two_a, half_a = 0.25 * accel ** 2, 2.0 * accel, 0.5 * accel
    for i in range(steps):
        gap = target - p
        wanted = np.sign(gap) * np.minimum(rate_max, np.sqrt(quarter_a2 + two_a * np.abs(gap)) - half_a)
        r = clip(wanted, r - accel, r + accel)
        p += r
        out[i] = r
    return out


def array_state(ctl: MPCController, positions, k):
    """:meth:`MPCController.state` as it was before it was compiled."""
    p, lay, nu, na = positions, ctl.layout, ctl.n_units, ctl.n_axes
    x = np.empty(lay.n_states)
    x[0:2 * nu:2] = p[ctl.XA] + p[ctl.XB]
    x[1:2 * nu:2] = p[ctl.ZA]
    x[2 * nu:na] = p[ctl.XB]
    m = lay.margins(p[ctl.XA], p[ctl.XB], ctl.f[k])
    x[na:] = m[ctl._balance_i] - m[ctl._balance_j]
    return x


def array_formulate(ctl: MPCController, measurement, funnel: bool = False) -> dict[str, object]:
    """:meth:`MPCController.formulate` as it was before it was compiled, its fast path's
    unconstrained minimiser and check included (the fields by name)."""
    arm = float(measurement.k) if measurement.progress is None else measurement.progress
    progress = min(max(arm + ctl.estimator.extra_periods, 0.0), ctl.K - 1.0)
    k = int(progress)
    w = progress - k
    positions, estimated = ctl.estimator.positions(measurement)
    positions = positions + ctl.estimator.in_flight
    x_true, x = array_state(ctl, positions, k), array_state(ctl, positions - ctl.estimator.bias, k)
    delta = x_true - x
    u_t_prev = ctl.u_prev - array_rows(ctl.u_P, k, w, -1, 1)[0]
    uP = array_rows(ctl.u_P, k, w, 0, ctl.N)
    lam = np.concatenate([x - array_rows(ctl.x_P, k, w, 0, 1)[0], u_t_prev])
    D = array_rows(ctl.d, k, w, 0, ctl.N).ravel()
    fb, fb_rate = ctl.fb, np.zeros(2 * ctl.n_units)
    c_vals = b_eq = None
    if ctl.M is not None:
        nt = 2 * ctl.n_units
        last = tracked(u_t_prev)
        wanted = array_rows(ctl.lead_error, k, w, 0, 1)[0] - delta[:nt]
        if measurement.deviation_m is not None:
            at = min(measurement.k, ctl.K - 1)
            arm = min(max(arm, 0.0), ctl.K - 1.0)
            x_arm = array_rows(ctl.x_P, int(arm), arm - int(arm), 0, 1)[0]
            wanted = wanted + measurement.deviation_m.reshape(-1) + ctl.x_P[at, :nt] - x_arm[:nt]
        rates = array_profile(last, ctl.fb_rate, wanted, TRACKING_STEP_LIMIT_M, ctl._correction_accel, ctl.N)
        fb_rate = rates[0]
        fb = last + fb_rate
        c_vals = np.concatenate([rates[:, 0::2], rates[:, 1::2]], axis=1).ravel()
    if funnel:
        target, funnel = ctl.margin_target(x_true, k, w)
    else:
        target = array_rows(ctl.clearance, k, w, 1, ctl.N)
    b = b_full = np.concatenate([array_limit_rows(ctl, k, w, uP, u_t_prev),
                                 (array_rows(ctl.r_margin, k, w, 1, ctl.N) - target).ravel() + ctl._CM_V @ lam
                                 + ctl._CM_Z @ D + ctl._margin_delta @ delta])
    if ctl.A_eq is not None:
        b_eq, c_vals = c_vals, None
    elif c_vals is not None:
        b = (b - ctl._A_c @ c_vals)[ctl._keep]
    g = ctl._g_lam @ lam + ctl._g_D @ D
    z = ctl.K_lam @ lam + ctl.K_D @ D
    if c_vals is not None:
        g, z = g + ctl._g_c @ c_vals, z + ctl.K_c @ c_vals
    return {"k": k, "w": w, "uP": uP, "lam": lam, "delta": delta, "D": D, "fb": fb, "fb_rate": fb_rate,
            "c_vals": c_vals, "g": g, "b": b, "b_eq": b_eq, "u_t_prev": u_t_prev, "estimated": estimated,
            "b_full": b_full if c_vals is not None else None,
            "relaxed": funnel or bool(ctl.relaxed[min(k + 1, len(ctl.relaxed) - 1)]),
            "z_free": z if ctl.fast_path else None,
            "free_feasible": bool(ctl.fast_path and (ctl.A @ z <= b + FAST_PATH_TOL).all())}


def array_limit_rows(ctl: MPCController, k, w, uP, u_t_prev):
    """The limit rows' right-hand sides (the first 8 N 3n of b) as the array version concatenated them."""
    N = ctl.N
    upper = (ctl.u_max - uP - u_t_prev).ravel()
    lower = (-(ctl.u_min - uP) + u_t_prev).ravel()
    duP = array_rows(ctl.du_P, k, w, 0, N)
    jerk = array_rows(ctl.ddu_P, k, w, 0, N).copy()
    jerk[0] = duP[0] - clip(ctl.du_prev, -ctl.du_max, ctl.du_max)
    gain_duP = (ctl.brake_gain * duP).ravel()
    return np.concatenate([upper, lower, (ctl.du_max - duP).ravel(), (ctl.du_max + duP).ravel(),
                           (ctl.ddu_max - jerk).ravel(), (ctl.ddu_max + jerk).ravel(), upper - gain_duP,
                           lower + gain_duP])


def array_rows(a, k, w, start, n):
    lo = max(k + start, 0)
    block = a[lo:lo + n]
    if w == 0.0:
        return block
    return block + w * (a[lo + 1:lo + n + 1] - block)


class ArrayResponse(ResponseEstimate):
    """:class:`ResponseEstimate` with its observe as it was before it was compiled."""

    def observe(self, positions_m):
        before = [whole_and_fraction(d + 1.0) for d in self.delay_steps + self.candidates]
        y = np.asarray(positions_m, dtype=float)
        W = self.stride
        now = delayed_at(self._sent, self._oldest, *self._now)
        dc = (now - delayed_at(self._sent, self._oldest, *self._back)) / W
        dy = (y - self._y[self._y_oldest]) / W
        used = dc[self._in_use]
        c0, c1 = now[self._in_use], delayed_at(self._sent, self._oldest, *before[self._in_use])
        y1 = self._y[(self._y_oldest - 1) % W]
        near = (self.gain * np.abs(c0 - c1) > self._step_max) | (np.abs(y - y1) > self._step_max)
        self._calm = np.where(near, 0, self._calm + 1)
        self._y[self._y_oldest] = y
        self._y_oldest = (self._y_oldest + 1) % W
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = dy / used
        taught = ((np.abs(used) > GAIN_LEARN_STEP_M) & (ratio > GAIN_RANGE[0]) & (ratio < GAIN_RANGE[1])
                  & (self._calm > W))
        self._s_cc *= self.beta
        self._s_cy *= self.beta
        self._s_yy *= self.beta
        self._s_cc += np.where(taught, dc * dc, 0.0)
        self._s_cy += np.where(taught, dc * dy, 0.0)
        self._s_yy += np.where(taught, dy * dy, 0.0)
        known = self._s_cc[self._in_use] > GAIN_LEARN_STEP_M**2 / (1.0 - self.beta)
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


class ArrayTracker(ArmTracker):
    """:class:`ArmTracker` with its update as it was before it was compiled."""

    def update(self, measured_m):
        s = min(self.s + self.rate, self.K - 1.0)
        lo = max(0, int(s) - SEARCH_SAMPLES)
        hi = min(self.K - 1, int(s) + SEARCH_SAMPLES + 1)
        candidates = self.p[lo:hi + 1]
        miss = (measured_m - self.offset)[None] - candidates
        cost = np.einsum("kij,kij->k", miss, miss) * self.inv_var \
            + ((np.arange(lo, hi + 1) - s) / PROGRESS_PRIOR_SAMPLES) ** 2
        j = int(np.argmin(cost))
        fit = float(lo + j)
        if 0 < j < len(cost) - 1:
            curvature = cost[j - 1] - 2.0 * cost[j] + cost[j + 1]
            if curvature > 0:
                fit += 0.5 * (cost[j - 1] - cost[j + 1]) / curvature
        step = fit - s
        along = _at(self.p, min(s + 1.0, self.K - 1.0)) - _at(self.p, max(s - 1.0, 0.0))
        speed2 = 0.25 * float(np.sum(along * along))
        self.s = min(max(s + PROGRESS_GAIN * step, 0.0), self.K - 1.0)
        if speed2 > PROGRESS_EPS_M**2 and 0.0 < self.s < self.K - 1.0:
            weight = speed2 / (speed2 + self.sigma_m**2)
            rate = self.rate + RATE_GAIN * weight * min(max(step, -1.0), 1.0)
            self.rate = min(max(rate, RATE_RANGE[0]), RATE_RANGE[1])
        residual = measured_m - _at(self.p, self.s) - self.offset
        miss_m = float(np.sqrt(np.max(np.sum(residual * residual, axis=1))))
        along = _at(self.p, min(self.s + 1.0, self.K - 1.0)) - _at(self.p, max(self.s - 1.0, 0.0))
        tt = float(np.sum(along * along))
        if tt > PROGRESS_EPS_M**2:
            residual = residual - float(np.sum(residual * along)) / tt * along
        self.offset = np.clip(self.offset + OFFSET_GAIN * residual, -OFFSET_MAX_M, OFFSET_MAX_M)
        now = min(self.s + self.rate * self.lead, self.K - 1.0)
        k = round(now)
        return k, _at(self.p, now) + self.offset - self.p[k], now, miss_m


class ArrayPlant(Plant):
    """:class:`Plant` with its step as it was before its drives were compiled."""

    def step(self, command):
        T = self.T
        lim = self.limits
        if self.brake_from is None:
            self.sent.append(np.asarray(command, dtype=float).copy())
        else:
            self.sent.append(self.sent[-1])
        del self.sent[: len(self.sent) - (self.m + 1)]
        if self.brake_from is not None and self.k + 1 >= self.brake_from:
            dv = np.minimum(np.abs(self.velocity), lim.accel * T)
            v = self.velocity - np.sign(self.velocity) * dv
            new = self.position + v * T
        else:
            setpoint = (1.0 - self.phi) * self.sent[-self.m] + self.phi * self.sent[-self.m - 1]
            self.target = setpoint if self.unit_gain else clip(self.target + self.gain * (setpoint - self.setpoint),
                                                               lim.lower, lim.upper)
            self.setpoint = setpoint
            target = self.target if self.stuck is None else np.where(self.stuck, self.position, self.target)
            new = target.copy() if self.alpha == 1.0 else self.position + self.alpha * (target - self.position)
            if self.settings.saturate:
                v = (new - self.position) / T
                moved = (target - self.last_target) / T
                gap = self.last_target - self.position
                a = lim.accel
                approach = braking_speed(gap, a, T)
                far = np.abs(gap) > BRAKING_GAP_PERIODS * a * T**2
                v = np.where(far & (gap > 0), np.minimum(v, moved + approach),
                             np.where(far & (gap < 0), np.maximum(v, moved - approach), v))
                vmax = np.maximum(lim.speed * self.speed_scale, np.abs(self.velocity) - lim.accel * T)
                v = clip(v, np.maximum(-vmax, self.velocity - lim.accel * T),
                         np.minimum(vmax, self.velocity + lim.accel * T))
                new = self.position + v * T
            self.last_target = target
        clipped = clip(new, lim.lower, lim.upper)
        self.velocity = (clipped - self.position) / T
        if self.brake_from is not None:
            self.velocity[clipped != new] = 0.0
        self.position = clipped
        self.k += 1
        self.t_s = self.k * T
        return self.measure()


def array_crude(sup: Supervisor, y, v, k, lag_s):
    j = min(k + 1, len(sup.f) - 1)
    f = np.maximum(sup.f[min(k, len(sup.f) - 1)], sup.f[j]) + sup.noise_margin
    v = np.sign(v) * (np.abs(v) + sup.dv)
    a = sup.limits.accel
    fastest = np.abs(v) + a * lag_s
    reach = np.abs(v) * lag_s + a * lag_s**2 + fastest**2 / (2 * a) \
        + 0.5 * a * sup.T * (lag_s + fastest / a + 2 * sup.T)
    return sup.M @ y - sup.M_abs @ reach - f


# ---------------------------------------------------------------- the kernels against them

@FAST
@given(st.integers(0, 2**32 - 1), st.integers(1, 12))
def test_correction_profile_is_the_array_versions(seed: int, steps: int) -> None:
    rng = np.random.default_rng(seed)
    m = 6
    position, rate = rng.normal(0, 1e-3, m), rng.normal(0, 1e-4, m)
    target = np.where(rng.random(m) < 0.2, position, rng.normal(0, 5e-3, m))   # some already there
    accel = rng.uniform(1e-6, 1e-4, m)
    got = correction_profile(position, rate, target, 2e-4, accel, steps)
    np.testing.assert_array_equal(got, array_profile(position, rate, target, 2e-4, accel, steps))


@FAST
@given(st.integers(0, 2**32 - 1), st.integers(0, 40), st.sampled_from([0.0, 0.25, 0.7]), st.integers(-1, 1),
       st.integers(1, 12))
def test_rows_are_the_array_versions(seed: int, k: int, w: float, start: int, n: int) -> None:
    a = np.random.default_rng(seed).normal(size=(60, 5))
    np.testing.assert_array_equal(_rows(a, k, w, start, n), array_rows(a, k, w, start, n))


def test_rows_past_the_end_are_refused() -> None:
    a = np.zeros((10, 2))
    assert _rows(a, 0, 0.0, 0, 10).shape == (10, 2)
    with pytest.raises(IndexError, match="past the end"):
        _rows(a, 0, 0.5, 0, 10)         # the interpolation would read row 10


@pytest.mark.parametrize("sites", [(1, 3, 5), (1, 2, 3, 5), (1, 2, 3, 4, 5, 6)])
def test_sample_margins_are_the_layouts(sites: tuple[int, ...]) -> None:
    lay = UnitLayout(sites)
    rng = np.random.default_rng(len(sites))
    for _ in range(50):
        q = rng.normal(0, 0.5, lay.n_axes)
        f = rng.normal(0, 0.3, lay.n_units - 1)
        np.testing.assert_array_equal(sample_margins(q, f, *margin_terms(lay)), lay.margins(q[lay.xa], q[lay.xb], f))


def test_states_and_limit_rows_are_the_array_versions(campaign, reference) -> None:
    from gravcomp.mpc.sweep import window

    ref = window(reference, 0.0, 40.0)    # the arm at rest at both ends
    ctl = MPCController(campaign, ref)
    rng = np.random.default_rng(3)
    for k, w in [(0, 0.0), (100, 0.3), (250, 0.0), (400, 0.9)]:
        p = ctl.u_P[k] + rng.normal(0, 1e-3, 9)
        bias = rng.normal(0, 1e-4, 9)
        x_true, x = ctl._states(p, bias, k)
        np.testing.assert_array_equal(x_true, array_state(ctl, p, k))
        np.testing.assert_array_equal(x, array_state(ctl, p - bias, k))
        np.testing.assert_array_equal(ctl.state(p, k), x_true)
        # the limit rows' right-hand sides, as the array version concatenated them
        ctl.du_prev = rng.normal(0, 1e-3, 9)
        uP, utp = array_rows(ctl.u_P, k, w, 0, ctl.N), rng.normal(0, 1e-3, 9)
        b = np.full(ctl.A_full.shape[0], np.nan)
        _limit_rhs(b, ctl.u_max, ctl.u_min, uP, ctl.du_P, ctl.ddu_P, k, w, utp, ctl.du_prev, ctl.du_max,
                   ctl.ddu_max, ctl.brake_gain)
        rows = array_limit_rows(ctl, k, w, uP, utp)
        np.testing.assert_array_equal(b[: len(rows)], rows)


SUM_ORDER_TOL = 1e-13
"""Agreement of b, g and z* with the array version [their units, relative to the vector's largest
entry]: the compiled formulation sums the correction's columns of A and the gains' products in
other orders (compressed rows, BLAS called from numba), a few ulps apart."""


@pytest.mark.parametrize("kwargs", [{}, {"preset": "paper"}, {"eliminate": False, "solver": "clarabel"}])
def test_formulate_is_the_array_version(campaign, reference, kwargs: dict) -> None:
    """:meth:`MPCController.formulate` against the numpy version it replaced, along a closed loop on
    a rig with a bias, the arm off its reference and between samples, and every 7th step funnelled:
    the state, the feed-forward and the correction to the bit, b, g and z* to the sums' order, the
    fast path's choice the same."""
    from gravcomp.mpc.rehearsal import initial_positions
    from gravcomp.mpc.sweep import window
    from gravcomp.pipeline.feasibility import check_feasibility

    ref = window(reference, 0.0, 40.0)
    ctl = MPCController(campaign, ref, **kwargs)
    check = check_feasibility(ref.t_s, ref.position, ref.velocity, campaign.rig)
    start = initial_positions(ref, check)
    ctl.reset(start)
    plant = Plant.for_campaign(campaign, start)
    rng = np.random.default_rng(11)
    meas = plant.measure()
    exact = ("k", "w", "uP", "lam", "delta", "D", "fb", "fb_rate", "c_vals", "b_eq", "u_t_prev", "estimated",
             "relaxed", "free_feasible")
    paths = {True: 0, False: 0}
    for k in range(0, 1200):
        dev = rng.normal(0.0, 5e-4, (ctl.n_units, 2))
        meas = Measurement(k=k, t_s=meas.t_s, positions_m=meas.positions_m + 3e-5, deviation_m=dev,
                           progress=k + float(rng.uniform(0.0, 0.99)))
        for funnel in (False, True) if k % 7 == 0 else (False,):
            got, want = ctl.formulate(meas, funnel=funnel), array_formulate(ctl, meas, funnel=funnel)
            for name in exact:
                value, expected = getattr(got, name), want[name]
                if isinstance(expected, np.ndarray):
                    np.testing.assert_array_equal(value, expected, err_msg=name)
                else:
                    assert value == expected, name
            for name in ("b", "g", "b_full", "z_free"):
                value, expected = getattr(got, name), want[name]
                if expected is None:
                    assert value is None, name
                    continue
                np.testing.assert_allclose(value, expected, rtol=0.0, atol=SUM_ORDER_TOL * np.abs(expected).max(),
                                           err_msg=name)
            if not funnel:
                paths[got.free_feasible] += 1
        meas = plant.step(ctl.step(meas).positions_m)
    assert (paths[True] > 0 and paths[False] > 0) or not ctl.fast_path, paths   # the fast path taken, and refused



def test_response_estimate_is_the_array_versions(campaign) -> None:
    """A rig of gain 1.1 on one axis and 0.95 on another, 2.5 periods later than the model, under
    moves that start and stop: both learn the same gains and delay, to the bit."""
    T, n = campaign.rig.period_s, 9
    speed = np.full(n, 0.5)
    compiled, array = (cls(1, T, np.zeros(n), speed) for cls in (ResponseEstimate, ArrayResponse))
    gain = np.ones(n)
    gain[0], gain[4] = 1.1, 0.95
    rng = np.random.default_rng(5)
    t = T * np.arange(1500)
    commands = 0.05 * np.sin(2 * np.pi * t[:, None] * rng.uniform(0.2, 1.0, n)) * (t[:, None] % 3.0 < 2.0)
    late = 3.5   # periods: the model's 1 plus 2.5
    for k in range(len(t)):
        j = max(k - late, 0.0)
        i = int(j)
        y = gain * ((1 - (j - i)) * commands[i] + (j - i) * commands[min(i + 1, len(t) - 1)])
        for r in (compiled, array):
            r.observe(y)
            r.sent(commands[k])
        np.testing.assert_array_equal(compiled.gain, array.gain)
        assert compiled._in_use == array._in_use
        np.testing.assert_array_equal(compiled._s_cc, array._s_cc)
        np.testing.assert_array_equal(compiled._calm, array._calm)
    assert compiled.extra_periods == 2.5 and compiled.gain[0] == pytest.approx(1.1, abs=0.01)


@pytest.mark.parametrize("noise_m, latency_s", [(0.0, 0.0), (5e-4, 0.03)])
def test_arm_tracker_is_the_array_versions(reference, noise_m: float, latency_s: float) -> None:
    T = 0.01
    compiled, array = (cls(reference, latency_s, T, noise_m) for cls in (ArmTracker, ArrayTracker))
    rng = np.random.default_rng(11)
    p = reference.position[:, :, ::2]
    start = p[0] + 2e-3
    compiled.start(start)
    array.start(start)
    for k in range(3000):   # an arm 1.5 % fast, 3 mm off its path, measured with noise
        y = _at(p, 1.015 * k) + 3e-3 + rng.normal(0, noise_m, p.shape[1:]) if noise_m else _at(p, 1.015 * k) + 3e-3
        got = compiled.update(y)
        k_a, deviation, now, _ = array.update(y)
        assert (got.k, got.progress) == (k_a, now)
        np.testing.assert_array_equal(got.deviation_m, deviation)
        assert (compiled.s, compiled.rate) == (array.s, array.rate)
        np.testing.assert_array_equal(compiled.offset, array.offset)


@pytest.mark.parametrize("plant", [
    dict(servo_lag_s=0.0, saturate=False, gain=1.0, spread=0.0, delay=0.01),
    dict(servo_lag_s=0.004, saturate=True, gain=1.08, spread=0.01, delay=0.025),
    dict(servo_lag_s=0.0, saturate=True, gain=0.9, spread=0.01, delay=0.013, stuck=2, slow=True, brake_at=150),
    # commanded beyond the winch's travel while a stop is in flight (its drive not yet braking)
    dict(servo_lag_s=0.0, saturate=False, gain=1.0, spread=0.0, delay=0.025, brake_at=150, slam=True),
])
def test_the_drives_are_the_array_versions(campaign, plant: dict) -> None:
    settings = PlantSettings(servo_lag_s=plant["servo_lag_s"], saturate=plant["saturate"], encoder_resolution_m=1e-6,
                             noise_std_m=2e-6, gain=tuple(plant["gain"] + plant["spread"] * np.arange(9)),
                             seed=4)
    start = np.zeros(9)
    compiled, array = (cls(campaign.rig, settings, plant["delay"], start) for cls in (Plant, ArrayPlant))
    rng = np.random.default_rng(8)
    command = start.copy()
    for k in range(300):
        if k == 60 and "stuck" in plant:
            stuck = np.zeros(9, dtype=bool)
            stuck[plant["stuck"]] = True
            for p in (compiled, array):
                p.set_health(Health(stuck=stuck, speed_scale=np.full(9, 0.3) if plant.get("slow") else None))
        if k == plant.get("brake_at"):
            compiled.brake()
            array.brake()
        command = command + rng.normal(0, 2e-3, 9) * (rng.random(9) < 0.7)   # jumps a drive must brake for
        if plant.get("slam") and 140 <= k <= plant["brake_at"]:
            command[1] = 10.0
        a, b = compiled.step(command), array.step(command)
        np.testing.assert_array_equal(a.positions_m, b.positions_m)
        np.testing.assert_array_equal(compiled.position, array.position)
        np.testing.assert_array_equal(compiled.velocity, array.velocity)
        if plant.get("slam") and k == plant["brake_at"]:   # the stop issued, not yet acting: on its hard stop, at rest
            assert array.k < array.brake_from
            assert compiled.position[1] == compiled.limits.upper[1] and compiled.velocity[1] == 0.0


@FAST
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.01, 0.03, 0.1]))
def test_crude_stop_bound_is_the_array_versions(campaign, seed: int, lag_s: float) -> None:
    rng = np.random.default_rng(seed)
    f = rng.normal(0.3, 0.05, (50, 2))
    sup = Supervisor(campaign.rig, SupervisorSettings(), f, np.zeros(9), 2e-6, 1e-6)
    y = rng.normal(0, 0.3, 9)
    v = np.where(rng.random(9) < 0.2, 0.0, rng.normal(0, 0.2, 9))     # some axes at rest
    k = int(rng.integers(0, 60))
    crude, lowest, _, speed = _crude_bound_of(sup, y, v, k, lag_s)
    np.testing.assert_allclose(crude, array_crude(sup, y, v, k, lag_s), rtol=0, atol=ULP_TOL_M)
    assert lowest == crude.min()
    np.testing.assert_array_equal(speed, np.sign(v) * (np.abs(v) + sup.dv))


@FAST
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.01, 0.03, 0.1]))
def test_the_crude_bounds_least_is_the_crude_bounds(campaign, seed: int, lag_s: float) -> None:
    """:meth:`Supervisor.crude_lowest` (the guard's first test, compiled with the speeds) is, to the
    bit, the least entry of the crude bound at the speeds numpy differences (NaN where one is)."""
    rng = np.random.default_rng(seed)
    sup = Supervisor(campaign.rig, SupervisorSettings(), rng.normal(0.3, 0.05, (50, 2)), np.zeros(9), 2e-6, 1e-6)
    y, last = rng.normal(0, 0.3, 9), rng.normal(0, 0.3, 9)
    last = np.where(rng.random(9) < 0.3, y, last)            # some axes did not move
    if rng.random() < 0.2:
        y[rng.integers(9)] = np.nan
    k = int(rng.integers(0, 60))
    crude = _crude_bound_of(sup, y, (y - last) / sup.T, k, lag_s)[0]
    want = least(crude)[1]
    got = sup.crude_lowest(y, last, k, lag_s)
    assert got == want or (np.isnan(got) and np.isnan(want))


def _crude_bound_of(sup: Supervisor, y, v, k, lag_s):
    from gravcomp.mpc.supervisor import _crude_bound

    j = min(k + 1, len(sup.f) - 1)
    return _crude_bound(y, v, sup.f[min(k, len(sup.f) - 1)], sup.f[j], sup.noise_margin, sup.dv, sup.limits.accel,
                        lag_s, sup.T, sup.M, sup.M_abs)


class _PythonCheck:
    """:meth:`Supervisor.check` as it was before its period was one kernel (Python around the same
    kernels), verbatim, on a state of its own: the oracle."""

    def __init__(self, sup: Supervisor) -> None:
        self.sup = sup
        self.prev, self.prev_v, self.sums = sup.prev.copy(), sup.prev_v.copy(), sup.sums.copy()
        self.learnt, self.lag_shown_s, self.lag_max_used_s = sup.learnt, sup.lag_shown_s, sup.lag_max_used_s
        self.exact_clear = 0       # periods the crude bound failed and the envelopes' cleared

    def lag_s(self) -> float:
        return max(self.sup.settings.delay_max_s, self.lag_shown_s, self.sup.T)

    def check(self, k, measurement, last_command, command, controller_unsafe=False):
        from gravcomp.mpc.supervisor import LEARN_EVERY, StopDecision, _lag_fit, _lag_sums
        from gravcomp.pipeline.campaign import WHOLE_PERIODS_TOL

        sup = self.sup
        t = measurement.t_s
        y = np.asarray(measurement.positions_m, dtype=float)
        lag = self.lag_s()
        if not all_finite(y):
            return StopDecision(k, t, "the interlock's sensors report a value that is not finite", "",
                                float("nan"), lag)
        v = (y - self.prev) / sup.T
        self.prev = y
        if sup.settings.learn:
            _lag_sums(y, v, last_command, self.prev_v, self.sums, sup.beta, sup.limits.speed, sup.limits.accel, sup.T)
            self.prev_v = v
            self.learnt += 1
            if not self.learnt % LEARN_EVERY:
                beta = _lag_fit(self.sums, sup.T)
                if beta > -np.inf:
                    self.lag_shown_s = max(self.lag_shown_s, sup.T + beta)
            lag = self.lag_s()
        self.lag_max_used_s = max(self.lag_max_used_s, lag)
        if controller_unsafe:
            return StopDecision(k, t, "the controller has no safe command (its safety layer could not keep every "
                                "margin ≥ 0)", "", float("nan"), lag)
        if not all_finite(command):
            return StopDecision(k, t, "the controller's command is not finite", "", float("nan"), lag)
        lag_stop = sup.T * math.ceil(lag / sup.T - WHOLE_PERIODS_TOL)
        crude, lowest, f, speed = _crude_bound_of(sup, y, v, k, lag_stop)
        if lowest >= sup.settings.floor_m:
            worst = crude
        else:
            from gravcomp.mpc.supervisor import stop_paths

            lo, hi = stop_paths(y, speed, lag_stop, sup.limits, sup.T)
            worst = (lo @ sup.M_pos + hi @ sup.M_neg).min(axis=0) - f
            self.exact_clear += bool(worst.min() >= sup.settings.floor_m)
        i, _ = least(worst)
        if not worst[i] >= sup.settings.floor_m:
            name = sup.layout.margin_names[i]
            return StopDecision(k, t, f"{name} could fall to {1e3 * worst[i]:.1f} mm within the braking "
                                f"distance (floor {1e3 * sup.settings.floor_m:g} mm, lag {1e3 * lag:.0f} ms)",
                                name, float(worst[i]), lag)
        return None


def _supervisor_stream(campaign, seed: int, learn: bool) -> tuple[int, int, int]:
    """:meth:`Supervisor.check` and the oracle (:class:`_PythonCheck`) side by side on a stream of
    interlock readings, every decision and the lag's state asserted equal at every period: the
    beams moving (the rig late by a few periods: the lag learnt), the pairs' boundaries swept
    through the margins' floor (one closing as the other opens), readings and commands that are not
    finite, controllers without a safe command. Returns ``(decisions, margin stops, periods where the
    crude bound failed and the envelopes' cleared)``."""
    rng = np.random.default_rng(seed)
    rig = campaign.rig
    T = rig.period_s
    K = 300
    f = np.column_stack([np.linspace(0.0, 1.2, K), np.linspace(1.2, 0.0, K)]) + rng.normal(0, 0.01, (K, 2))
    settings_ = SupervisorSettings(learn=learn, floor_m=float(rng.uniform(0.0, 0.05)))
    start = np.zeros(9)
    start[[0, 3, 6]] = [-1.0, 0.0, 1.0]                    # the beams apart
    sup = Supervisor(rig, settings_, f, start, 2e-6, 1e-6)
    oracle = _PythonCheck(sup)
    speed = rng.uniform(-0.05, 0.05, 9)
    late = int(rng.integers(1, 6))                         # the rig trails its commands by this many periods
    commands = [start.copy()] * late
    decisions = margin_stops = 0
    for k in range(K):
        speed = np.clip(speed + rng.normal(0, 0.2, 9) * (rng.random(9) < 0.3) * T, -0.1, 0.1)
        command = commands[-1] + speed * T
        commands.append(command)
        y = commands[-1 - late] + rng.normal(0, 2e-6, 9)
        if rng.random() < 0.02:
            y[rng.integers(9)] = rng.choice([np.nan, np.inf])
        sent = command.copy()
        if rng.random() < 0.02:
            sent[rng.integers(9)] = np.nan
        unsafe = bool(rng.random() < 0.02)
        meas = Measurement(k=k, t_s=k * T, positions_m=y)
        got = sup.check(k, meas, commands[-2], sent, unsafe)
        want = oracle.check(k, meas, commands[-2], sent, unsafe)
        if want is None:
            assert got is None, (k, got)
        else:
            decisions += 1
            assert got is not None, (k, want)
            assert (got.k, got.t_s, got.reason, got.margin, got.lag_s) == (want.k, want.t_s, want.reason, want.margin,
                                                                           want.lag_s)
            assert got.predicted_m == pytest.approx(want.predicted_m, abs=ULP_TOL_M, nan_ok=True)
            margin_stops += bool(got.margin)
        assert (sup.learnt, sup.lag_shown_s, sup.lag_max_used_s) == (oracle.learnt, oracle.lag_shown_s,
                                                                     oracle.lag_max_used_s), k
        np.testing.assert_array_equal(sup.sums, oracle.sums)
        np.testing.assert_array_equal(sup.prev, oracle.prev)
    return decisions, margin_stops, oracle.exact_clear


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), learn=st.booleans())
def test_the_supervisors_period_is_its_python_check(campaign, seed: int, learn: bool) -> None:
    """:meth:`Supervisor.check` (one compiled period, :func:`_period`) against the Python check it
    replaced, as the oracle, on random streams (:func:`_supervisor_stream`): every decision and the
    lag's state equal at every period."""
    _supervisor_stream(campaign, seed, learn)


def test_the_supervisor_streams_reach_every_branch(campaign) -> None:
    """The streams of the oracle test stop the rig on a margin, and clear periods on the envelopes
    where the crude bound fails (with and without learning the lag): the exact bound is compared."""
    totals = np.sum([_supervisor_stream(campaign, seed, learn) for seed in range(3) for learn in (False, True)],
                    axis=0)
    decisions, margin_stops, exact_clear = totals
    assert decisions > margin_stops > 0 and exact_clear > 0


def test_building_a_supervisor_changes_none_of_its_state(campaign) -> None:
    """The warm-up of its kernels in :class:`Supervisor`'s constructor runs on copies: the state is
    the rig at rest at the start, nothing learnt."""
    start = np.random.default_rng(4).normal(0, 0.3, 9)
    sup = Supervisor(campaign.rig, SupervisorSettings(), np.full((20, 2), 0.3), start, 2e-6, 1e-6)
    np.testing.assert_array_equal(sup.prev, start)
    assert not sup.prev_v.any() and not sup.sums.any()
    assert (sup.learnt, sup.lag_shown_s, sup.lag_max_used_s) == (0, 0.0, 0.0)


@FAST
@given(st.integers(0, 2**32 - 1))
def test_the_guard_clears_a_command_where_its_crude_bound_clears_the_floor(campaign, seed: int) -> None:
    """:meth:`StopGuard.clears` is the guard's first test: true exactly where the crude bound of the
    command at k + D clears the floor, and then :meth:`StopGuard.guard` lets the command go."""
    from gravcomp.mpc.guard import StopGuard
    from gravcomp.pipeline.axes import THREE_UNITS

    rng = np.random.default_rng(seed)
    f = np.column_stack([np.linspace(0.2, 1.2, 60), np.linspace(1.2, 0.2, 60)])
    guard = StopGuard(campaign.rig, campaign.supervisor, f, THREE_UNITS)
    last = np.zeros(9)
    last[[0, 3, 6]] = [-1.0, 0.0, 1.0]
    last += rng.normal(0, 0.1, 9)
    command = last + rng.normal(0, 3e-3, 9)
    k, extra = int(rng.integers(0, 60)), float(rng.choice([0.0, 1.0]))
    j = min(k + guard.delay_steps, guard.last)
    crude = least(_crude_bound_of(guard.bound, command, (command - last) / guard.T, j, guard.lag_s(extra))[0])[1]
    assert guard.clears(k, command, last, extra) == (crude >= guard.floor_m)
    if guard.clears(k, command, last, extra):
        assert guard.guard(k, command, last, np.zeros(9), extra) is None


@FAST
@given(st.integers(0, 2**32 - 1))
def test_the_bias_step_is_the_array_version(seed: int) -> None:
    """:func:`_bias_step` (the offset-free bias, compiled) against the numpy it replaced, ``bias += g
    · where(valid, y − response − bias, 0)`` with the response the command sent m + φ periods ago,
    to the bit: every axis reporting, and some not (their readings not numbers)."""
    from gravcomp.mpc.estimator import _bias_step, _delayed_one

    rng = np.random.default_rng(seed)
    ring, y = rng.normal(0, 0.3, (8, 9)), rng.normal(0, 0.3, 9)
    oldest, m, phi, gain = int(rng.integers(8)), int(rng.integers(1, 5)), float(rng.uniform(0, 1)), 0.3
    for valid in (np.ones(9, dtype=bool), rng.random(9) < 0.6):
        bias = rng.normal(0, 1e-4, 9)
        seen = np.where(valid, y, np.nan)
        want = bias + gain * np.where(valid, seen - _delayed_one(ring, oldest, m, phi) - bias, 0.0)
        _bias_step(bias, seen, valid, ring, oldest, m, phi, gain)
        np.testing.assert_array_equal(bias, want)


def test_lag_sums_are_the_array_versions(campaign) -> None:
    from gravcomp.mpc.supervisor import LEARN_SPEED_M_S, SATURATED_SHARE, _lag_sums

    sup = Supervisor(campaign.rig, SupervisorSettings(), np.zeros((10, 2)), np.zeros(9))
    rng = np.random.default_rng(2)
    sums, prev_v = np.zeros((9, 9)), np.zeros(9)
    for _ in range(200):
        y, c = rng.normal(0, 0.3, 9), rng.normal(0, 0.3, 9)
        v = np.where(rng.random(9) < 0.3, 0.0, rng.normal(0, 0.4, 9))
        expected = sums.copy()
        r = c - y
        accel = (v - prev_v) / sup.T
        free = (np.abs(v) < SATURATED_SHARE * sup.limits.speed) & (np.abs(accel) < SATURATED_SHARE * sup.limits.accel)
        w = ((np.abs(v) > LEARN_SPEED_M_S) & free).astype(float)
        expected *= sup.beta
        wv, wy = w * v, w * y
        expected += np.array([w, wv, wy, w * r, wv * v, wv * y, wy * y, wv * r, wy * r])
        _lag_sums(y, v, c, prev_v, sums, sup.beta, sup.limits.speed, sup.limits.accel, sup.T)
        np.testing.assert_array_equal(sums, expected)
        prev_v = v


@FAST
@given(st.integers(0, 2**32 - 1))
def test_the_command_sent_is_the_array_versions(seed: int) -> None:
    from gravcomp.mpc.controller import _command_sent as _sent

    rng = np.random.default_rng(seed)
    n = 9
    prev, dprev, du = rng.normal(0, 0.3, n), rng.normal(0, 2e-3, n), rng.normal(0, 4e-3, n)
    g = np.where(rng.random(n) < 0.3, 1.0, rng.uniform(0.7, 1.4, n))
    d, dd = rng.uniform(1e-3, 5e-3, n), rng.uniform(1e-5, 1e-4, n)
    centre, half = rng.normal(0, 0.1, n), rng.uniform(0.2, 0.5, n)
    sent = rate_limited(prev + du / g, prev, dprev, d / g, dd / g)
    reach = 1.0 / np.minimum(g, 1.0)
    np.testing.assert_array_equal(_sent(prev, dprev, du, g, d, dd, centre, half),
                                  clip(sent, centre - reach * half, centre + reach * half))


@FAST
@given(st.lists(st.one_of(st.floats(-1e3, 1e3), st.sampled_from([math.inf, -math.inf, math.nan])),
                min_size=1, max_size=12))
def test_least_and_all_finite(values: list[float]) -> None:
    a = np.array(values)
    assert all_finite(a) == bool(np.all(np.isfinite(a)))
    i, value = least(a)
    if np.isnan(a).any():
        assert i == int(np.flatnonzero(np.isnan(a))[0]) and math.isnan(value)
    else:
        assert i == int(np.argmin(a)) and value == a.min()



def test_the_plan_and_the_delayed_commands_are_the_array_versions(campaign, reference) -> None:
    from gravcomp.mpc.controller import Formulation
    from gravcomp.mpc.estimator import _delayed_one, _in_flight, delayed
    from gravcomp.mpc.sweep import window

    ctl = MPCController(campaign, window(reference, 0.0, 40.0))
    rng = np.random.default_rng(9)
    N, na = ctl.N, ctl.n_axes
    for _ in range(20):
        z, c = rng.normal(0, 1e-3, ctl.H.shape[0]), rng.normal(0, 1e-3, 2 * ctl.n_units * N)
        u_t_prev, uP = rng.normal(0, 1e-2, na), rng.normal(0, 0.3, (N, na))
        f = Formulation(k=0, w=0.0, uP=uP, lam=np.zeros(1), delta=np.zeros(1), D=np.zeros(1), fb=np.zeros(1),
                        fb_rate=np.zeros(1), c_vals=c, g=np.zeros(1), b=np.zeros(1), b_eq=None, u_t_prev=u_t_prev)
        dU = ctl.M @ z
        dU[ctl._c_cols_all] += c
        np.testing.assert_array_equal(ctl.plan_of(f, z), u_t_prev + np.cumsum(dU.reshape(N, na), axis=0) + uP)
    ring = rng.normal(size=(8, 9))
    for oldest in range(8):
        for periods in (1.0, 2.25, 3.5, 4.0):
            m, phi = whole_and_fraction(periods)
            one = _delayed_one(ring, oldest, int(m), float(phi))
            np.testing.assert_array_equal(one, delayed(ring, oldest, periods))
            m1, phi1 = whole_and_fraction(1.0)
            np.testing.assert_array_equal(_in_flight(ring, oldest, int(m1), float(phi1), int(m), float(phi)),
                                          delayed(ring, oldest, 1.0) - delayed(ring, oldest, periods))


def test_the_look_ahead_floors_are_the_window_maxima(campaign, reference) -> None:
    """:meth:`SafetyLayer.floors`, tabulated once, against its window over the look-ahead at every k."""
    from gravcomp.mpc.safety import SafetyLayer
    from gravcomp.pipeline.collision import pair_boundaries

    f = pair_boundaries(reference.position[:, :, 2], reference.velocity[:, :, 2], campaign.rig)
    xc = reference.position[:, :, 0]
    layer = SafetyLayer(campaign.rig, f, campaign.rig.delay_steps, xc, 0.05, 0.1)
    need_first, need_last, reach = layer.need_first, layer.need_last, layer.reach
    K = len(need_first)
    for k in [*range(0, K, 997), K - 120, K - 3, K - 1, K + 5]:
        j0 = min(k + layer.delay_steps, K - 1)
        j1 = min(j0 + len(reach), K)
        r = reach[: j1 - j0]
        assert layer.floors(k) == (float(np.max(need_first[j0:j1] - r)), float(np.min(need_last[j0:j1] + r)))


def _snapshot(obj: object) -> dict[str, object]:
    """Every attribute of ``obj`` and of its estimators, arrays copied (what a step could change)."""
    out: dict[str, object] = {}
    for owner, prefix in ((obj, ""), (getattr(obj, "estimator", None), "estimator."),
                          (getattr(obj, "response", None), "response.")):
        for key, value in (vars(owner) if owner is not None else {}).items():
            if isinstance(value, np.ndarray):
                out[prefix + key] = value.copy()
            elif isinstance(value, (int, float, bool, tuple, str)) or value is None:
                out[prefix + key] = value
    return out


def test_the_warm_up_loads_the_step_kernels_and_changes_nothing(campaign, reference) -> None:
    """After a controller is built every kernel its step calls is loaded (a first step timed as the
    rest), and warming it up again changes none of its state, nor its estimators'."""
    from gravcomp.mpc.compiled import clear_of, state_pair
    from gravcomp.mpc.controller import _command_sent, _formulate, _offsets_plan
    from gravcomp.mpc.estimator import _bias_step, _in_flight, _learn
    from gravcomp.mpc.supervisor import _crude_bound
    from gravcomp.mpc.sweep import window
    from gravcomp.pipeline.qp.two_sided import _bounds, _multipliers

    ctl = MPCController(campaign, window(reference, 0.0, 40.0))
    for kernel in (correction_profile, _rows, _limit_rhs, _formulate, state_pair, _offsets_plan, _command_sent,
                   _in_flight, _learn, _bias_step, clear_of, _crude_bound, _bounds, _multipliers):
        assert kernel.signatures, kernel
    ctl.estimator.bias[:] = 2e-5                    # a rig with a bias, later than the model
    ctl.estimator.extra_periods = 0.75
    memo = ("estimator._split_of", "estimator._split")      # the delay's split, kept for the delay in use
    before = {k: v for k, v in _snapshot(ctl).items() if k not in memo}
    ctl._warm_up()
    after = {k: v for k, v in _snapshot(ctl).items() if k not in memo}
    assert before.keys() == after.keys()
    for key, value in before.items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(after[key], value, err_msg=key)
        else:
            assert after[key] == value, key


@FAST
@given(st.integers(0, 2**32 - 1))
def test_the_lag_fit_is_the_array_versions(seed: int) -> None:
    """The lag the supervisor learns from its windowed sums, against the array version, on sums of
    a rig whose residual is ``L v`` plus noise on some axes and of idle axes on others."""
    from gravcomp.mpc.supervisor import LAG_COLLINEAR, LAG_WINDOW_S, LEARN_SPEED_M_S, _lag_fit

    rng = np.random.default_rng(seed)
    T, n, samples = 0.01, 9, 80
    v, y = rng.normal(0, 0.2, (samples, n)), rng.normal(0, 0.3, (samples, n))
    r = 0.03 * v + 0.01 * y + rng.normal(0, 1e-4, (samples, n))
    w = (rng.random((samples, n)) < rng.uniform(0.0, 1.0, n)).astype(float)   # each axis its own share
    sums = np.array([(w * t).sum(axis=0) for t in (np.ones_like(v), v, y, r, v * v, v * y, y * y, v * r, y * r)])
    s_w, s_v, s_y, s_r, s_vv, s_vy, s_yy, s_vr, s_yr = sums
    m = np.where(s_w > 0, s_w, 1.0)
    mv, my, mr = s_v / m, s_y / m, s_r / m
    c_vv, c_vy, c_yy = s_vv / m - mv * mv, s_vy / m - mv * my, s_yy / m - my * my
    c_vr, c_yr = s_vr / m - mv * mr, s_yr / m - my * mr
    det = c_vv * c_yy - c_vy * c_vy
    spread = (s_w * T > LAG_WINDOW_S / 2) & (c_vv > LEARN_SPEED_M_S**2) & (c_yy > 0)
    taught = spread & (det > (1.0 - LAG_COLLINEAR**2) * c_vv * np.where(c_yy > 0, c_yy, 0.0))
    expected = float(np.max((c_vr * c_yy - c_yr * c_vy)[taught] / det[taught])) if taught.any() else -np.inf
    assert _lag_fit(sums, T) == expected


def test_the_safety_layers_compiled_check_is_the_array_versions(campaign, reference) -> None:
    """:meth:`SafetyLayer.correct` lets a command through unchanged exactly where the array check
    it replaced did (every margin of ``command + bias`` ≥ 0 and the outer winches within their
    look-ahead floors), and corrects it everywhere else; with and without a bias and a look-ahead."""
    from gravcomp.mpc.interface import StepInfo
    from gravcomp.mpc.safety import SafetyLayer
    from gravcomp.pipeline.collision import pair_boundaries

    f = pair_boundaries(reference.position[:, :, 2], reference.velocity[:, :, 2], campaign.rig)
    xc = reference.position[:, :, 0]
    rng = np.random.default_rng(6)
    for look_ahead in (None, xc):
        layer = SafetyLayer(campaign.rig, f, campaign.rig.delay_steps, look_ahead, 0.05, 0.1)
        lay, B = layer.layout, layer.travel
        corrected = 0
        for _ in range(300):
            k = int(rng.integers(0, len(f) - 10))
            command = np.zeros(9)
            command[lay.xa] = xc[k] + rng.normal(0, 0.15, 3)     # beams near their pairs' boundaries
            command[lay.xb] = rng.uniform(-0.4, 0.4, 3)
            u_prev, du_prev = command + rng.normal(0, 1e-3, 9), rng.normal(0, 1e-3, 9)
            bias = None if rng.random() < 0.3 else rng.normal(0, 2e-3, 9)
            seen = command if bias is None else command + bias
            low_first, high_last = layer.floors(k)
            xb = seen[lay.xb]
            clear = (lay.margins(seen[lay.xa], xb, layer.f[layer.effective(k)]).min() >= 0.0
                     and xb[0] >= min(low_first, B) and xb[-1] <= max(high_last, -B))
            rec = StepInfo()
            out = layer.correct(command, k, u_prev, du_prev, rec, bias)
            assert rec.corrected == (not clear)
            if clear:
                assert out is command
            corrected += rec.corrected
        assert 0 < corrected < 300      # both paths taken


# ---------------------------------------------------------------------------------- the PID family


def _pid_law_numpy(y, r_k, dev, cv_prev, u_ff_k, kp, kd, integral, T):
    """PIDController.step's law as it was (numpy), verbatim."""
    from gravcomp.pipeline.axes import tracked

    cv = tracked(y)
    e = r_k - cv
    if dev is not None:
        e = e + dev.reshape(-1)
    dcv = np.zeros(len(cv)) if cv_prev is None else (cv - cv_prev) / T
    return cv, e, u_ff_k + kp * e + integral - kd * dcv


def _offsets_within_numpy(xb, X, u_prev, du_prev, a, b, du_max, ddu_max, speed):
    """PIDController._offset_step's limits as they were (numpy), verbatim."""
    from gravcomp.mpc.interface import clip

    prev, dprev = u_prev[b], du_prev[b]
    dX = X - (u_prev[a] + prev)
    dxa_prev = du_prev[a]
    lo = np.maximum.reduce([-speed, dX - du_max[a], dprev - ddu_max[b], dX - dxa_prev - ddu_max[a]])
    hi = np.minimum.reduce([speed, dX + du_max[a], dprev + ddu_max[b], dX - dxa_prev + ddu_max[a]])
    return prev + clip(xb - prev, lo, np.maximum(lo, hi))


def _pid_sent_numpy(command, u_prev, du_prev, du_max, ddu_max, u_min, u_max, out6, e, integral, ki, T, XA, XB, ZA):
    """PIDController.step's end as it was (numpy), verbatim."""
    from gravcomp.mpc.interface import clip, rate_limited
    from gravcomp.mpc.pid import WINDUP_TOL_M

    command = clip(rate_limited(command, u_prev, du_prev, du_max, ddu_max), u_min, u_max)
    sent = np.empty(len(out6))
    sent[0::2] = command[XA] + command[XB]
    sent[1::2] = command[ZA]
    gap = sent - out6
    return command, integral + np.where(np.abs(gap) > WINDUP_TOL_M, gap, ki * T * e)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), units=st.integers(2, 6), first=st.booleans(), deviated=st.booleans(),
       saturated=st.booleans())
def test_the_pid_kernels_are_their_numpy_versions_to_the_bit(seed: int, units: int, first: bool, deviated: bool,
                                                              saturated: bool) -> None:
    """_pid_law, _offsets_within and _pid_sent (mpc/pid.py) against the numpy code they replaced,
    on random states of 2 to 6 units: equal to the bit (the first step without a previous
    measurement, with and without the arm's deviation, commands inside and beyond the limits)."""
    from gravcomp.mpc.pid import _offsets_within, _pid_law, _pid_sent
    from gravcomp.pipeline.axes import UnitLayout

    rng = np.random.default_rng(seed)
    lay = UnitLayout(tuple(range(1, units + 1)))
    na, n2, T = lay.n_axes, 2 * units, 0.01
    y, r_k, u_ff, integral = rng.normal(size=na), rng.normal(size=n2), rng.normal(size=n2), 1e-3 * rng.normal(size=n2)
    dev = 1e-3 * rng.normal(size=(units, 2)) if deviated else None
    cv_prev = None if first else y[:n2] + 1e-4 * rng.normal(size=n2)
    kp, kd, ki = rng.uniform(0, 2), rng.uniform(0, 0.1), rng.uniform(0, 50)
    want = _pid_law_numpy(y, r_k, dev, cv_prev, u_ff, kp, kd, integral, T)
    got = _pid_law(y, r_k, np.zeros(n2) if dev is None else dev.reshape(-1), dev is not None,
                   np.zeros(n2) if cv_prev is None else cv_prev, cv_prev is not None, u_ff, kp, kd, integral, T)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    scale = 1.0 if saturated else 1e-3        # moves beyond the limits, or within them
    u_prev, du_prev = rng.normal(size=na), scale * rng.normal(size=na) * 1e-2
    du_max, ddu_max = rng.uniform(1e-3, 1e-2, na), rng.uniform(1e-5, 1e-4, na)
    xb, X = u_prev[lay.xb] + scale * rng.normal(size=units), rng.normal(size=units)
    speed = du_max[lay.xb] * rng.uniform(0.2, 1.0, units)
    np.testing.assert_array_equal(_offsets_within(xb, X, u_prev, du_prev, lay.xa, lay.xb, du_max, ddu_max, speed),
                                  _offsets_within_numpy(xb, X, u_prev, du_prev, lay.xa, lay.xb, du_max, ddu_max, speed))
    command, out6, e = u_prev + scale * rng.normal(size=na), want[2], want[1]
    u_min, u_max = -np.abs(rng.normal(size=na)) - 0.5, np.abs(rng.normal(size=na)) + 0.5
    got_sent = _pid_sent(command, u_prev, du_prev, du_max, ddu_max, u_min, u_max, out6, e, integral, ki * T,
                         lay.xa, lay.xb, lay.za)
    want_sent = _pid_sent_numpy(command, u_prev, du_prev, du_max, ddu_max, u_min, u_max, out6, e, integral, ki, T,
                                lay.xa, lay.xb, lay.za)
    for g, w in zip(got_sent, want_sent, strict=True):
        np.testing.assert_array_equal(g, w)


def _reactive_offsets_numpy(xb_prev, D, gain_of, rows, mover, active, threshold, hysteresis, step, travel):
    """ReactiveController.offsets' loop as it was (numpy), verbatim but for its inputs: the offsets
    with the held units already at zero, the gaps, and ``rows`` as lists; ``active`` updated in place."""
    from gravcomp.mpc.interface import clip
    from gravcomp.mpc.pid import BACK_OFF_SPEED_SHARE

    xb = xb_prev.copy()
    for pair, unit in enumerate(mover):
        r = rows[pair]
        values = [D[pair] + float(gain_of[m] @ xb) for m in r]
        margin = min(values)
        sign = gain_of[r[0], unit]
        others = xb.copy()
        others[unit] = 0.0
        need = (threshold - min(D[pair] + float(gain_of[m] @ others) for m in r)) / sign
        if margin < threshold:
            active[pair] = True
        elif margin > threshold + hysteresis:
            active[pair] = False
        if not active[pair]:
            target, rate = 0.0, BACK_OFF_SPEED_SHARE * step
        elif margin < threshold:
            target, rate = need, step
        else:
            target, rate = xb[unit], step
        xb[unit] += clip(target - xb[unit], -rate, rate)
    return clip(xb, -travel, travel)


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), units=st.integers(2, 6))
def test_the_reactive_offsets_kernel_is_its_numpy_loop(seed: int, units: int) -> None:
    """The reactive baseline's offsets (:func:`_reactive_offsets`, compiled) against the numpy loop
    it replaced, as the oracle, to the bit: 2 to 6 units, margins about the threshold (each pair's
    state switching on, held and backing off), offsets near their travel."""
    from gravcomp.mpc.pid import BACK_OFF_SPEED_SHARE
    from gravcomp.mpc.reactive import _reactive_offsets

    rng = np.random.default_rng(seed)
    lay = UnitLayout(tuple(range(1, 2 * units, 2)))
    pair_of, gain_of = lay.margin_offset_maps()
    mover = [j if j < (units - 1) / 2 else j + 1 for j in range(units - 1)]
    rows = [[m for m, p in enumerate(pair_of) if p == pair and gain_of[m, unit] != 0.0]
            for pair, unit in enumerate(mover)]
    padded = np.full((units - 1, max(map(len, rows))), -1, dtype=np.int64)
    for pair, r in enumerate(rows):
        padded[pair, :len(r)] = r
    held = np.ones(units, dtype=bool)
    held[mover] = False
    threshold, hysteresis, step, travel = 0.1, 0.02, 5e-3, 0.35
    active = rng.random(units - 1) < 0.5
    for _ in range(20):
        u_prev = rng.normal(0, 0.2, lay.n_axes)
        u_prev[lay.xb] = rng.uniform(-0.36, 0.36, units)
        X = np.cumsum(rng.uniform(0.5, 1.5, units))
        f = np.diff(X) - threshold + rng.normal(0, 0.03, units - 1)   # the margins about the threshold
        want_active = active.copy()
        want = _reactive_offsets_numpy(np.where(held, 0.0, u_prev[lay.xb]), np.diff(X) - f, gain_of, rows, mover,
                                       want_active, threshold, hysteresis, step, travel)
        got = _reactive_offsets(u_prev, lay.xb, X, f, np.ascontiguousarray(gain_of, dtype=float), padded,
                                np.array(mover, dtype=np.int64), held, active, threshold, hysteresis, step,
                                BACK_OFF_SPEED_SHARE, travel)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(active, want_active)


def test_a_baseline_loads_its_kernels_as_it_is_built_with_the_types_its_steps_use() -> None:
    """In a fresh process (the baselines each run in a worker of their own): once a PID baseline is
    built its step's kernels are loaded (a first step timed as the rest, not a step-time overrun),
    and a rehearsal adds no other specialisation of them (the warm-up's types are the step's); the
    same for the supervisor's period and exact bound (which the crude bound calls only in some
    periods) as a supervisor is built, and after every controller, the MPC's included, for the
    kernels the loop's frame calls: the plant's reading, the guard's crude test, the reactive
    offsets, the offset-free bias."""
    import subprocess
    import sys

    code = """
import warnings; warnings.simplefilter("ignore")
from gravcomp.mpc import estimator, pid, plant, reactive, supervisor
from gravcomp.mpc.rehearsal import initial_positions, make_controller, rehearse_controller
from gravcomp.mpc.sweep import window
from gravcomp.mpc.workflow import check_any
from gravcomp.pipeline.campaign import default_campaign_path, load_campaign
from gravcomp.pipeline.reference import build_reference
campaign = load_campaign(default_campaign_path())
reference = window(build_reference(campaign), 0.0, 5.0)
check = check_any(campaign, reference)
kernels = (pid._pid_law, pid._offsets_within, pid._pid_sent)
frame = (supervisor._period, supervisor._through_stop, supervisor._crude_lowest, supervisor._worst,
         plant._reading, reactive._reactive_offsets, estimator._bias_step)
supervisor.Supervisor(campaign.rig, campaign.supervisor, check.f_m, initial_positions(reference, check))
print("supervisor built", [len(k.signatures) for k in frame[:4]])
for name in ("pid", "reactive", "spread"):
    controller = make_controller(name, campaign, reference, check)
    built = [len(k.signatures) for k in kernels]
    rehearse_controller(name, controller, campaign, reference, check)
    print(name, built, [len(k.signatures) for k in kernels])
rehearse_controller("mpc", make_controller("mpc", campaign, reference, check), campaign, reference, check)
print("frame", [len(k.signatures) for k in frame])
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    lines = done.stdout.split("\n")
    assert lines[1:4] == [f"{name} [1, 1, 1] [1, 1, 1]" for name in ("pid", "reactive", "spread")]
    # the supervisor's: loaded as a supervisor is built; one specialisation of each for every run
    assert (lines[0], lines[4]) == ("supervisor built [1, 1, 1, 1]", "frame [1, 1, 1, 1, 1, 1, 1]")
