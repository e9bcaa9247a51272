"""Timing: quintic keyframe timing reaches every keyframe exactly; toppra respects every limit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gravcomp.pipeline.keyframes import Keyframes
from gravcomp.pipeline.reference import campaign_keyframes
from gravcomp.pipeline.timing import TOPPRA_LIMIT_TOL, limit_usage, quintic_motion, toppra_motion

KEYFRAME_TOL = 1e-12
"""Keyframes are reached exactly (to rounding) [rad or m]."""

ROUNDING = 1.0 + 1e-9
"""Allowance for floating-point rounding on top of an exact bound [-]."""


def test_table2_has_33201_samples(campaign, model) -> None:
    motion = quintic_motion(campaign_keyframes(campaign, model), campaign.rig.period_s)
    assert motion.t_s.size == 33_201
    assert motion.t_s[-1] == pytest.approx(332.0)


def test_keyframes_reached_at_their_times_at_rest(campaign, model) -> None:
    kf = campaign_keyframes(campaign, model)
    motion = quintic_motion(kf, campaign.rig.period_s)
    for time, q, base in zip(kf.times_s, kf.q, kf.base, strict=True):
        k = round(time / campaign.rig.period_s)
        assert motion.t_s[k] == pytest.approx(time)
        np.testing.assert_allclose(motion.q[k], q, atol=KEYFRAME_TOL)
        np.testing.assert_allclose(motion.base[k], base, atol=KEYFRAME_TOL)
        np.testing.assert_allclose(motion.qd[k], 0.0, atol=KEYFRAME_TOL)
        np.testing.assert_allclose(motion.qdd[k], 0.0, atol=KEYFRAME_TOL)


def _assert_central_difference(t: np.ndarray, pos: np.ndarray, rate: np.ndarray, bound: np.ndarray) -> None:
    """|central difference of pos − rate| ≤ bound, per column."""
    dt = t[1] - t[0]
    fd = (pos[2:] - pos[:-2]) / (2 * dt)
    assert np.all(np.abs(fd - rate[1:-1]) <= bound * ROUNDING + 1e-15)


@settings(max_examples=30, deadline=None)
@given(durations=st.lists(st.floats(0.5, 20.0), min_size=2, max_size=5),
       seed=st.integers(0, 2**31 - 1))
def test_quintic_rates_match_differences_of_positions(durations: list[float], seed: int) -> None:
    rng = np.random.default_rng(seed)
    k = len(durations) + 1
    kf = Keyframes(path=None, durations_s=np.array([0.0, *durations]), q=rng.uniform(-3, 3, (k, 2)),
                   base=rng.uniform(-1, 1, (k, 3)))
    m = quintic_motion(kf, 0.01)
    h = 0.01
    pos, vel, acc = (np.hstack([m.q, m.base]), np.hstack([m.qd, m.based]), np.hstack([m.qdd, m.basedd]))
    # exact bounds: jerk of a quintic blend is at most 60 Δ / d³; central difference of a C²
    # function errs by ≤ h²/6 max|jerk|, the mean of a over [t−h, t+h] by ≤ h max|jerk|
    delta = np.abs(np.diff(np.hstack([kf.q, kf.base]), axis=0))
    jerk = (60.0 * delta / kf.durations_s[1:, None] ** 3).max(axis=0)
    _assert_central_difference(m.t_s, pos, vel, h**2 / 6 * jerk)
    _assert_central_difference(m.t_s, vel, acc, h * jerk)
    # the blend never leaves the interval between the two keyframes it joins
    lo = np.minimum(kf.q[:-1], kf.q[1:]).min(axis=0)
    hi = np.maximum(kf.q[:-1], kf.q[1:]).max(axis=0)
    assert np.all(m.q >= lo - KEYFRAME_TOL) and np.all(m.q <= hi + KEYFRAME_TOL)


@pytest.fixture(scope="module")
def toppra_result(campaign, model):
    kf = campaign_keyframes(campaign, model)
    return kf, toppra_motion(kf, model, campaign.rig, campaign.timing)


def test_toppra_within_every_limit_at_every_sample(toppra_result, campaign, model) -> None:
    kf, motion = toppra_result
    usage = limit_usage(motion, model, campaign.rig, campaign.timing)
    assert usage.worst <= 1.0 + TOPPRA_LIMIT_TOL
    # independently of the analytic rates: differences of the sampled joint positions
    dt = campaign.rig.period_s
    fd = np.abs(np.diff(motion.q, axis=0)) / dt
    assert np.all(fd.max(axis=0) <= model.velocity_limit[model.column_order] * (1 + TOPPRA_LIMIT_TOL))
    # toppra is faster than the keyframe durations here (the URDF limits allow it) and some limit binds
    assert motion.duration_s < kf.duration_s
    assert usage.worst > 0.99


def test_toppra_passes_through_the_keyframes(toppra_result) -> None:
    kf, motion = toppra_result
    stacked = np.hstack([motion.q, motion.base])
    rates = np.hstack([motion.qd, motion.based])
    # the mean of the velocity over [t−h, t+h] is within h·max|acceleration| of its value at t
    h = motion.t_s[1] - motion.t_s[0]
    accel = np.abs(np.hstack([motion.qdd, motion.basedd])).max(axis=0)
    _assert_central_difference(motion.t_s, stacked, rates, h * accel)
    for q, base in zip(kf.q, kf.base, strict=True):
        target = np.concatenate([q, base])
        # within one sample's travel of each keyframe, in every coordinate
        closest = np.min(np.max(np.abs(stacked - target) / (h * np.abs(rates).max(axis=0) + 1e-12), axis=1))
        assert closest <= 1.0
    np.testing.assert_allclose(stacked[0], np.concatenate([kf.q[0], kf.base[0]]), atol=KEYFRAME_TOL)
    np.testing.assert_allclose(stacked[-1], np.concatenate([kf.q[-1], kf.base[-1]]), atol=1e-6)
