"""The supervisor (issue 10): its braking envelope against simulated axes, the collisions the
adversarial pass found (``tests/data/supervisor_cases.toml``) each ending in a ride-out or a stop
with every true margin ≥ 0, and random plant mismatch and fault sets under every controller."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from gravcomp.mpc.faults import jumped_reference
from gravcomp.mpc.interface import Measurement
from gravcomp.mpc.plant import Plant
from gravcomp.mpc.rehearsal import CONTROLLERS, make_controller, rehearse_controller
from gravcomp.mpc.supervisor import Supervisor, _through_stop, stop_paths
from gravcomp.pipeline.axes import XA, XB, AxisArrays
from gravcomp.pipeline.campaign import FAULT_NAMES, Campaign, Fault
from gravcomp.pipeline.collision import margin_matrix, margins
from gravcomp.pipeline.feasibility import check_campaign

CASES = tomllib.loads((Path(__file__).parent / "data" / "supervisor_cases.toml").read_text())["case"]

STEPS = 3500
"""The first 35 s of Table 2: the cases' windows and the crossings after them."""

PROPERTY_STEPS = 1800
"""The property test's campaign: the first 18 s (the crossings at 15 s)."""

_CHECKS: dict[tuple, object] = {}


def _checked(campaign: Campaign, reference, faults: tuple[Fault, ...]):
    """The reference with the faults' jumps and its check (cached: the plan is the slow part)."""
    jumped = jumped_reference(reference, faults)
    key = (reference.samples, tuple((f.start_s, f.end_s, f.jump_m) for f in faults if f.name == "reference-jump"))
    if key not in _CHECKS:
        _CHECKS[key] = check_campaign(campaign, jumped)
    return jumped, _CHECKS[key]


def _campaign(campaign: Campaign, case: dict) -> tuple[Campaign, tuple[Fault, ...]]:
    plant = case.get("plant", {})
    if isinstance(plant.get("gain"), list):
        plant = {**plant, "gain": tuple(plant["gain"])}
    faults = tuple(Fault(**f) for f in case.get("faults", []))
    return dataclasses.replace(campaign, plant=dataclasses.replace(campaign.plant, **plant)), faults


def _rehearse(campaign: Campaign, reference, faults: tuple[Fault, ...], name: str, steps: int = STEPS):
    """One controller as ``gravcomp rehearse`` runs it, on the reference it is given (the first
    :data:`STEPS` samples of Table 2 in these tests)."""
    jumped, check = _checked(campaign, reference, faults)
    controller = make_controller(name, campaign, jumped, check)
    return rehearse_controller(name, controller, campaign, jumped, check, faults, steps=steps)


def _assert_safe(res, floor_m: float) -> None:
    """Every true margin ≥ 0 through the whole log, braking included; a stop is a proper one."""
    assert np.all(np.isfinite(res.log.position))
    assert res.log.margins.min() >= 0.0, (res.name, res.log.margins.min())
    assert res.metrics.negative_margin_samples == 0
    assert all(f.negative_margin_samples == 0 for f in res.metrics.faults)
    stop = res.metrics.protective_stop
    if stop is not None:
        assert stop.min_margin_through_braking_mm >= 0.0
        assert stop.last_safe_state_m is not None and min(stop.last_safe_margins_mm.values()) >= 1e3 * floor_m
        np.testing.assert_array_equal(res.log.position[-1], res.log.position[-2])   # at rest
        assert res.log.path[-1] == "stop" and res.metrics.braking_steps > 0


@pytest.fixture(scope="module")
def short(reference):
    """The first 36 s of Table 2 (the check's plan over them is quick)."""
    return reference.head(STEPS + 100)


@pytest.mark.parametrize("case", CASES, ids=[c["name"] for c in CASES])
@pytest.mark.parametrize("name", CONTROLLERS)
def test_the_collisions_found_end_safely(campaign, short, case: dict, name: str) -> None:
    rig_campaign, faults = _campaign(campaign, case)
    res = _rehearse(rig_campaign, short, faults, name)
    _assert_safe(res, campaign.supervisor.floor_m)
    if "interlock" in case["name"]:   # its sensors gone, the interlock stops the rig at once
        stop = res.metrics.protective_stop
        assert stop is not None and "interlock's sensors" in stop.reason and stop.t_s == pytest.approx(10.0)


def test_the_supervisor_stops_where_the_controller_would_collide(campaign, short) -> None:
    """Without the supervisor's stop the PID under a 0.1 s delay mismatch went to −45.7 mm: with
    it, the stop comes while the braking still keeps the floor. The MPC, whose winches move through
    the window, shows the supervisor the late rig: the lag it learns covers the 0.1 s."""
    faults = (Fault("delay-mismatch", 20.0, 22.0, delay_s=0.1),)
    res = _rehearse(campaign, short, faults, "pid")
    stop = res.metrics.protective_stop
    assert stop is not None and stop.t_s >= 20.0 and stop.margin in ("a1", "a2", "b1", "b2")
    _assert_safe(res, campaign.supervisor.floor_m)
    res = _rehearse(campaign, short, faults, "mpc")
    assert res.metrics.supervisor.lag_learnt_s >= 0.1
    _assert_safe(res, campaign.supervisor.floor_m)


def test_nominal_rehearsals_are_not_stopped(campaign, short) -> None:
    """The supervisor learns the nominal rig's lag (τ plus the servo lag) and lets every controller
    run the first 35 s of Table 2."""
    for name in CONTROLLERS:
        res = _rehearse(campaign, short, (), name)
        assert res.metrics.protective_stop is None, name
        lag = res.metrics.supervisor.lag_learnt_s
        assert lag == pytest.approx(campaign.rig.delay_s + campaign.plant.servo_lag_s, abs=0.003), name


def test_margin_matrix_is_the_margins(campaign) -> None:
    rng = np.random.default_rng(3)
    M = margin_matrix()
    for _ in range(20):
        u = rng.uniform(-2, 2, 9)
        f31, f53 = rng.uniform(0, 1, 2)
        expected = margins(u[XA], u[XB], f31, f53)
        np.testing.assert_allclose(M @ u - [f31, f53, f31, f53], expected, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(y=st.floats(-1.0, 1.0), v=st.floats(-1.0, 1.0), lag_steps=st.integers(1, 30),
       seed=st.integers(0, 2**32 - 1))
@example(y=0.6953125, v=1.0, lag_steps=3, seed=25)   # hits the stop, then comes back 2.57e-4 m in two periods
def test_every_admissible_stop_stays_inside_the_envelope(campaign, y: float, v: float, lag_steps: int,
                                                         seed: int) -> None:
    """An axis that, after the stop, moves freely for the lag (any acceleration within its limit,
    the speed capped, as the plant does) and then brakes at its limit, stays between ``lo(t)`` and
    ``hi(t)`` at every sample: the plant's own stepping, simulated here on the winch axes."""
    rig = campaign.rig
    T = rig.period_s
    limits = AxisArrays.of(rig)
    i = 1                                          # winch 1: travel ±B, speed 0.5, accel 1
    a, vmax = limits.accel[i], limits.speed[i]
    v = float(np.clip(v, -vmax, vmax))
    y = float(np.clip(y, limits.lower[i], limits.upper[i]))
    ys, vs = np.full(9, y), np.full(9, v)
    lo, hi = stop_paths(ys, vs, lag_steps * T, limits, T)
    rng = np.random.default_rng(seed)
    p, vel, path = y, v, [y]
    for _ in range(lag_steps):                     # free: random acceleration within ±a
        vel = float(np.clip(vel + rng.uniform(-1, 1) * a * T, -vmax, vmax))
        p = float(np.clip(p + vel * T, limits.lower[i], limits.upper[i]))
        vel = 0.0 if p in (limits.lower[i], limits.upper[i]) else vel
        path.append(p)
    while vel != 0.0:                              # braking at the limit, as Plant.brake
        vel -= np.sign(vel) * min(abs(vel), a * T)
        p = float(np.clip(p + vel * T, limits.lower[i], limits.upper[i]))
        vel = 0.0 if p in (limits.lower[i], limits.upper[i]) else vel
        path.append(p)
    for j, pj in enumerate(path):
        k = min(j, len(lo) - 1)
        assert lo[k, i] - 1e-12 <= pj <= hi[k, i] + 1e-12, (j, pj, lo[k, i], hi[k, i])


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), lag_steps=st.integers(1, 30), at_stop=st.lists(st.sampled_from([-1, 0, 1]),
       min_size=9, max_size=9))
@example(seed=25, lag_steps=3, at_stop=[0] * 9)
def test_the_compiled_worst_margins_are_the_envelopes_least(campaign, seed: int, lag_steps: int,
                                                            at_stop: list[int]) -> None:
    """The supervisor's exact bound (:func:`_through_stop`, compiled) is ``min_j (lo_j M₊ + hi_j M₋)
    − f`` of :func:`stop_paths`' envelopes, to the bit (each margin sums at most two positions of
    each sign, so in any order): random states, some axes on or next to a hard stop and heading
    into it (the rebound's branches), the margin map's parts in the supervisor's layout; a state
    that is not finite gives margins that are not numbers."""
    rig = campaign.rig
    T = rig.period_s
    limits = AxisArrays.of(rig)
    rng = np.random.default_rng(seed)
    side = np.array(at_stop)
    near = rng.uniform(0, 2e-3, 9)
    y = np.where(side > 0, limits.upper - near,
                 np.where(side < 0, limits.lower + near, rng.uniform(limits.lower, limits.upper)))
    v = np.where(side != 0, side * rng.uniform(0, 1, 9), rng.uniform(-1, 1, 9)) * limits.speed
    M = margin_matrix()
    M_pos, M_neg = np.maximum(M, 0.0).T, np.minimum(M, 0.0).T      # as the supervisor keeps them
    f = rng.uniform(0, 1, M.shape[0])
    lag = lag_steps * T
    lo, hi = stop_paths(y, v, lag, limits, T)
    expected = (lo @ M_pos + hi @ M_neg).min(axis=0) - f
    got = _through_stop(y, v, lag, limits.lower, limits.upper, limits.speed, limits.accel, T, M_pos, M_neg, f)
    np.testing.assert_array_equal(got, expected)
    y[int(rng.integers(9))] = np.nan
    assert np.isnan(_through_stop(y, v, lag, limits.lower, limits.upper, limits.speed, limits.accel, T, M_pos,
                                  M_neg, f)).all()


def test_the_plant_brakes_after_its_delay_and_at_its_limit(campaign) -> None:
    rig = campaign.rig
    settings_ = dataclasses.replace(campaign.plant, servo_lag_s=0.0, noise_std_m=0.0, encoder_resolution_m=0.0)
    plant = Plant(rig, settings_, 0.03, np.zeros(9))
    ramp = np.zeros(9)
    for k in range(60):                            # every axis ramps up to 0.2 m/s
        ramp = ramp + min(0.2, 0.01 * (k + 1)) * rig.period_s
        plant.step(ramp)
    v0 = plant.velocity.copy()
    plant.brake()
    moving = []
    for _ in range(200):
        plant.step(ramp + 5.0)                     # commands are ignored once the stop is issued
        moving.append(plant.velocity.copy())
    moving = np.array(moving)
    # two more periods on the commands in flight (0.03 s = 3 periods, the third brakes) …
    np.testing.assert_allclose(moving[:2], np.tile(v0, (2, 1)), atol=1e-9)
    # … then the velocity falls by exactly accel · T per period to exactly zero
    aT = AxisArrays.of(rig).accel * rig.period_s
    dv = np.diff(np.vstack([v0, moving]), axis=0)
    np.testing.assert_allclose(dv[2], -np.minimum(np.abs(v0), aT) * np.sign(v0), atol=1e-12)
    stopped = np.argmax(np.all(moving == 0.0, axis=1))
    np.testing.assert_allclose(stopped, 2 + np.ceil(np.abs(v0).max() / aT.min() - 1e-9), atol=1)
    assert plant.at_rest and np.all(moving[-1] == 0.0)


@settings(max_examples=60, deadline=None)
@given(delay_periods=st.integers(1, 6), speed=st.floats(-1.0, 1.0), pattern=st.lists(st.booleans(), min_size=6,
       max_size=6), gain=st.floats(0.5, 1.5), start=st.floats(-0.5, 0.5))
def test_the_real_plant_stops_inside_the_envelope(campaign, delay_periods: int, speed: float, pattern: list[bool],
                                                  gain: float, start: float) -> None:
    """The plant itself, driven at a speed, then sent extreme commands (full acceleration either
    way, as the commands in flight when a stop comes may be), then stopped: every axis stays within
    :func:`stop_paths` of its state when the stop was issued, at every sample until at rest."""
    rig = campaign.rig
    T = rig.period_s
    limits = AxisArrays.of(rig)
    off = dataclasses.replace(campaign.plant, servo_lag_s=0.0, noise_std_m=0.0, encoder_resolution_m=0.0,
                              gain=(gain,) * 9)
    plant = Plant(rig, off, delay_periods * T, np.full(9, start))
    v = speed * limits.speed
    for k in range(1, 101):                        # up to speed (the plant saturates the start)
        plant.step(start + v * T * k)
    for up in pattern:                             # the commands in flight: full acceleration either way
        plant.step(plant.position + (10.0 if up else -10.0))
    y, vel = plant.position.copy(), plant.velocity.copy()
    lo, hi = stop_paths(y, vel, delay_periods * T, limits, T)
    plant.brake()
    j = 0
    while not plant.at_rest:
        plant.step(np.zeros(9))
        j += 1
        row = min(j, len(lo) - 1)
        assert np.all(lo[row] - 1e-12 <= plant.position) and np.all(plant.position <= hi[row] + 1e-12), j
    assert j < len(lo) + 1


def test_fractional_delay_interpolates_setpoints(campaign) -> None:
    off = dataclasses.replace(campaign.plant, servo_lag_s=0.0, saturate=False, noise_std_m=0.0,
                              encoder_resolution_m=0.0)
    plant = Plant(campaign.rig, off, 0.015, np.zeros(9))
    commands = np.outer(np.arange(1, 11), np.ones(9)) * 1e-3
    seen = np.array([plant.step(c).positions_m for c in commands])
    # setpoint at j + 1 = (1 − φ) c_{j+1−m} + φ c_{j−m} with m = 1, φ = 0.5: half a period late
    np.testing.assert_allclose(seen[1:, 0], 0.5 * (commands[1:, 0] + commands[:-1, 0]), atol=1e-15)


def test_gain_scales_commanded_increments(campaign) -> None:
    off = dataclasses.replace(campaign.plant, servo_lag_s=0.0, saturate=False, noise_std_m=0.0,
                              encoder_resolution_m=0.0, gain=(0.5,) * 9)
    plant = Plant(campaign.rig, off, 0.01, np.full(9, 0.5))
    y = plant.step(np.full(9, 0.6)).positions_m
    np.testing.assert_allclose(y, 0.55, atol=1e-15)


def _fault_sets():
    window = st.tuples(st.floats(5.0, 12.0), st.floats(0.5, 3.0))
    return st.lists(st.tuples(st.sampled_from(FAULT_NAMES), window), max_size=3)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(delay=st.floats(0.0, 0.05), lag=st.floats(0.0, 2.0), gain=st.floats(0.5, 1.5),
       faults=_fault_sets(), name=st.sampled_from(CONTROLLERS))
@pytest.mark.slow
def test_random_mismatch_and_faults_never_collide(campaign, short, delay: float, lag: float,
                                                  gain: float, faults, name: str) -> None:
    """Within the prior (plant delay ≤ ``delay_max_s``), whatever the servo lag, gain and faults,
    no controller makes a true margin negative over the first 18 s (crossings at 15 s)."""
    plant = dataclasses.replace(campaign.plant, delay_s=delay, servo_lag_s=lag, gain=(gain,) * 9)
    mismatched = dataclasses.replace(campaign, plant=plant)
    injected = tuple(Fault(n, start, start + length, delay_s=min(0.05, max(delay, 0.02)))
                     for n, (start, length) in faults)
    res = _rehearse(mismatched, short.head(PROPERTY_STEPS + 100), injected, name, steps=PROPERTY_STEPS)
    _assert_safe(res, campaign.supervisor.floor_m)


def test_a_measurement_that_is_lost_by_the_interlock_stops_at_once(campaign) -> None:
    rig = campaign.rig
    f = np.zeros((10, 2))
    sup = Supervisor(rig, campaign.supervisor, f, np.array([0, 0, 0, 2, 0, 0, 4, 0, 0], dtype=float))
    lost = Measurement(k=0, t_s=0.0, positions_m=np.array([0, 0, 0, 2, 0, 0, 4, 0, 0], dtype=float),
                       valid=np.array([True] * 8 + [False]))
    decision = sup.check(0, lost, np.zeros(9), np.zeros(9))
    assert decision is not None and "sensors" in decision.reason


def test_a_reading_of_the_wrong_length_is_refused(campaign) -> None:
    """The supervisor and the controller's estimator refuse a reading of other axes than the rig's
    (a plant of one's own that reads them; the compiled period checks no bounds), naming both shapes."""
    from gravcomp.mpc.estimator import Estimator

    sup = Supervisor(campaign.rig, campaign.supervisor, np.full((10, 2), 0.3), np.zeros(9))
    twelve = Measurement(k=0, t_s=0.0, positions_m=np.zeros(12))
    with pytest.raises(ValueError, match=r"shape \(12,\).*\(9,\)"):
        sup.check(0, twelve, np.zeros(9), np.zeros(9))
    with pytest.raises(ValueError, match=r"shape \(12,\).*\(9,\)"):
        Estimator(1, np.zeros(9), 0.5).observe(twelve)
