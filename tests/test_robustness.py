"""The robustness issue's pieces, each against an answer derived independently: the input-bias and
gain estimates against hand computations, the tracking correction's profile against its limits,
the plant's drive against overshoot, the simulated arm against its formula, the rig's estimate of
the arm against the arm's truth, the supervisor's lag under a gain error, and closed loops on the
default campaign under a gain error, a longer delay and an arm off its plan."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gravcomp.mpc.arm import LOCK_LOSS_M, LOCK_LOSS_PERIODS, OFFSET_MAX_M, PROGRESS_EPS_M, ArmTracker, SimulatedArm
from gravcomp.mpc.controller import CORRECTION_ACCEL_SHARE, TRACKING_STEP_LIMIT_M, correction_profile
from gravcomp.mpc.estimator import DELAY_STEP_PERIODS, GAIN_DEADBAND, Estimator, ResponseEstimate, delayed
from gravcomp.mpc.interface import Measurement
from gravcomp.mpc.plant import BRAKING_GAP_PERIODS, Plant
from gravcomp.mpc.rehearsal import make_controller, rehearse_controller
from gravcomp.mpc.sweep import run_campaign, window
from gravcomp.pipeline.campaign import ArmSettings, load_campaign
from gravcomp.pipeline.errors import InputError

TRACKING_TARGET_M = 1e-3
"""The issue's tracking target against the true arm [m]."""


def test_the_bias_is_the_measurement_less_the_command_a_delay_ago() -> None:
    """A unit-gain rig two periods late, offset 3 mm: the bias filter converges to 3 mm at the rate
    (1 − α)^k a first-order filter has (hand computation)."""
    est = Estimator(2, np.zeros(3), bias_gain=0.5)
    commands = [np.full(3, 0.01 * j) for j in range(12)]
    for j, c in enumerate(commands):
        y = (commands[j - 2] if j >= 2 else np.zeros(3)) + 0.003
        est.observe(Measurement(j, 0.01 * j, y))
        est.sent(c)
        np.testing.assert_allclose(est.bias, 0.003 * (1 - 0.5 ** (j + 1)), atol=1e-15)


def test_an_axis_that_did_not_report_keeps_its_bias() -> None:
    est = Estimator(1, np.zeros(2), bias_gain=0.5)
    est.observe(Measurement(0, 0.0, np.array([0.002, 0.002])))
    est.sent(np.zeros(2))
    est.observe(Measurement(1, 0.01, np.array([0.004, 99.0]), valid=np.array([True, False])))
    np.testing.assert_allclose(est.bias, [0.001 + 0.5 * (0.004 - 0.001), 0.001])
    pos, estimated = est.positions(Measurement(2, 0.02, np.array([0.0, 99.0]), valid=np.array([True, False])))
    assert estimated and pos[1] == pytest.approx(0.001)   # the nominal response (0) plus its bias


@given(gain=st.floats(0.8, 1.25), speed=st.floats(0.02, 0.5))
@settings(max_examples=25, deadline=None)
def test_the_gain_learnt_is_the_axis_gain(gain: float, speed: float) -> None:
    """An axis moving at ``speed`` through a pure one-period delay with gain g: ĝ = g."""
    T = 0.01
    est = ResponseEstimate(1, T, np.zeros(1))
    c = np.zeros(1)
    sent = [c.copy()]
    for _ in range(300):
        y = gain * sent[-1]                      # the command one period ago, times the gain
        est.observe(y)
        c = c + speed * T * np.sin(len(sent) * 0.01) ** 2 + speed * T
        est.sent(c)
        sent.append(c.copy())
    expected = 1.0 if abs(gain - 1.0) <= GAIN_DEADBAND else gain    # a gain error that small is the bias's
    assert est.gain[0] == pytest.approx(expected, rel=1e-6)


@given(whole=st.integers(0, 12), gain=st.floats(0.85, 1.2), lag_share=st.floats(0.0, 1.0))
@settings(max_examples=15, deadline=None)
def test_the_rig_shows_its_delay_and_gain(campaign, whole: int, gain: float, lag_share: float) -> None:
    """The real plant (a pure delay ``(1 + e) T`` with e on the candidates' grid, gain g, a servo
    lag of up to a tenth of a period, no noise) moved back and forth by a commanded sine: the
    estimate learns e exactly and g to within what the lag leaves, and the estimator's nominal
    response then is the plant's setpoint (the commands e periods further back, interpolated as the
    drive interpolates them, times g)."""
    T = campaign.rig.period_s
    extra = whole * DELAY_STEP_PERIODS
    plant_settings = dataclasses.replace(campaign.plant, servo_lag_s=0.1 * lag_share * T, noise_std_m=0.0,
                                         encoder_resolution_m=0.0, gain=(gain,))
    start = np.full(9, -0.05)                   # at rest on the first command
    plant = Plant(campaign.rig, plant_settings, (1.0 + extra) * T, start)
    est = ResponseEstimate(1, T, start)
    y = plant.measure().positions_m
    for j in range(600):                        # 6 s: a 0.1 m swing at 0.5 Hz (0.5 m/s², within the limits)
        est.observe(y)
        c = np.full(9, 0.1 * np.sin(0.5 * np.pi * j * T) ** 2 - 0.05)
        est.sent(c)
        y = plant.step(c).positions_m
    assert est.extra_periods == pytest.approx(extra)
    expected = 1.0 if abs(gain - 1.0) <= GAIN_DEADBAND else gain
    np.testing.assert_allclose(est.gain, expected, rtol=2e-3)


def test_the_commands_in_flight_are_the_moves_beyond_the_model_delay() -> None:
    """Hand computation: the commands 0, 1, …, 9 mm sent one a period; with the model's one period
    and 1.5 periods more, the nominal response is the command 2.5 periods back (7.5 mm, half-way
    between the 8 mm and the 7 mm ones), and the moves in flight are what the command one period
    back (9 mm) adds to it."""
    est = Estimator(1, np.zeros(2), bias_gain=0.5)
    for j in range(10):
        est.sent(np.full(2, 1e-3 * j))
    est.observe(Measurement(10, 0.1, np.full(2, 7.5e-3)), extra_periods=1.5)
    np.testing.assert_allclose(est.bias, 0.0, atol=1e-15)          # the measurement is the nominal response
    np.testing.assert_allclose(est.in_flight, 9e-3 - 7.5e-3)
    ring = np.arange(5.0)[:, None]                                 # ring[0] sent 5 periods ago, ring[4] 1 ago
    assert delayed(ring, 0, 1.0)[0] == 4.0 and delayed(ring, 0, 2.25)[0] == pytest.approx(2.75)


def test_a_stuck_axis_teaches_no_gain() -> None:
    est = ResponseEstimate(1, 0.01, np.zeros(1))
    c = np.zeros(1)
    for _ in range(300):
        est.observe(np.zeros(1))               # it never moves
        c = c + 0.003
        est.sent(c)
    assert est.gain[0] == 1.0


@given(position=st.floats(-0.05, 0.05), rate=st.floats(-2e-4, 2e-4), target=st.floats(-0.05, 0.05))
@settings(max_examples=200, deadline=None)
def test_the_correction_profile_keeps_its_limits_and_never_overshoots(position: float, rate: float,
                                                                      target: float) -> None:
    accel = CORRECTION_ACCEL_SHARE * 1.0 * 0.01**2
    steps = correction_profile(np.array([position]), np.array([rate]), np.array([target]),
                               TRACKING_STEP_LIMIT_M, np.array([accel]), 1000)[:, 0]
    assert np.all(np.abs(steps) <= TRACKING_STEP_LIMIT_M + 1e-15)
    assert np.all(np.abs(np.diff(np.concatenate([[rate], steps]))) <= accel * (1 + 1e-9))
    path = position + np.cumsum(steps)
    assert path[-1] == pytest.approx(target, abs=accel)           # it arrives (0.1 m at 0.2 mm a period: 500)
    # from rest, a correction approaches its target from one side: it never passes it by more
    # than one period's acceleration
    if rate == 0.0:
        side = np.sign(target - position)
        assert np.all(side * (path - target) <= accel * (1 + 1e-9))


def test_the_drive_closes_a_step_without_ringing(campaign) -> None:
    """A winch asked to jump 50 mm at once: it accelerates and brakes at its limit and comes to
    rest on the command, overshooting by no more than the gap its braking leaves to the position
    loop (``BRAKING_GAP_PERIODS`` periods' acceleration, 1 mm) and one period's acceleration (a
    drive that only clipped its acceleration passed it by 15 mm and rang)."""
    plant = dataclasses.replace(campaign.plant, servo_lag_s=0.0, noise_std_m=0.0, encoder_resolution_m=0.0)
    p = Plant(campaign.rig, plant, campaign.rig.delay_s, np.zeros(9))
    command = np.zeros(9)
    command[1] = 0.05
    xb = []
    for _ in range(300):
        p.step(command)
        xb.append(p.true_positions[1])
    aT2 = campaign.rig.winch.accel_max_m_s2 * campaign.rig.period_s**2
    assert max(xb) <= 0.05 + (BRAKING_GAP_PERIODS + 1) * aT2
    assert np.all(np.abs(np.array(xb[-100:]) - 0.05) <= 1e-9)     # at rest on the command, no ringing


@settings(max_examples=200, deadline=None)
@given(s=st.floats(-3.0, 12.0), seed=st.integers(0, 2**31))
def test_one_sample_is_read_as_a_batch_reads_it(s: float, seed: int) -> None:
    """The tracker's one-sample read of a path (a float progress, every step) gives the bits the
    batched read gives, clipped to the path's ends alike."""
    from gravcomp.mpc.arm import _at

    a = np.random.default_rng(seed).normal(size=(10, 3, 2))
    assert np.array_equal(_at(a, s), _at(a, np.array([s]))[0])


def test_the_simulated_arm_runs_its_plan_late_and_fast(reference) -> None:
    """At loop time t the arm is at the reference's time (t − d)(1 + e), plus its offset."""
    T = reference.t_s[1] - reference.t_s[0]
    arm = SimulatedArm(reference, ArmSettings(start_delay_s=0.5, speed_error=0.02, path_offset_m=(0.003, -0.002)),
                       T, seed=1)
    k = 2000
    s = (k * T - 0.5) * 1.02 / T
    i = int(s)
    expected = reference.position[i] + (s - i) * (reference.position[i + 1] - reference.position[i])
    np.testing.assert_allclose(arm.position[k], expected + np.array([0.003, 0.0, -0.002]), atol=1e-12)
    np.testing.assert_allclose(arm.position[10], reference.position[0] + [0.003, 0.0, -0.002])   # not started
    assert arm.samples == reference.samples                        # done early: the reference's length
    slow = SimulatedArm(reference, ArmSettings(start_delay_s=0.5, speed_error=-0.02), T, seed=1)
    assert slow.samples == pytest.approx((reference.t_s[-1] / 0.98 + 0.5) / T + 1, abs=1)
    np.testing.assert_allclose(slow.position[-1], reference.position[-1])   # it has finished


RATE_TOL = 0.025
"""How far the tracker's rate may be from the arm's once learnt [samples per period] (1.2–1.8 %
measured at 0.5 mm of noise over six seeds)."""


@pytest.mark.parametrize("arm", [ArmSettings(start_delay_s=0.2, speed_error=-0.01),
                                 ArmSettings(start_delay_s=-0.2, speed_error=0.01, measurement_noise_m=1e-4,
                                             measurement_latency_s=0.01, path_offset_m=(0.004, -0.003)),
                                 ArmSettings(speed_error=0.0157, measurement_noise_m=4.87e-4,
                                             measurement_latency_s=0.0099)])
def test_the_rig_sees_where_the_arm_is(reference, arm: ArmSettings) -> None:
    """The tracker's target (the reference at its estimate plus the deviation) is the true arm's
    interfaces within ε (the least noise the fit assumes, where a path coming to rest leaves its
    progress to the prediction) plus three standard deviations of the measurement noise (the
    estimate passes κ = 0.5 of a noisy fit), whatever the arm's lateness, speed, offset and latency:
    0.4 mm at the nominal box's 0.1 mm noise. The rate learnt stays within RATE_TOL of the arm's
    after 20 s: at the wide box's 0.5 mm of noise, unweighted steps at the old gain walked it 9–12 %
    off over six seeds (it is what the tracker coasts through a rest on; one sweep run came out of
    a rest 64 samples behind and lost the arm)."""
    T = reference.t_s[1] - reference.t_s[0]
    truth = SimulatedArm(reference, arm, T, seed=5)
    tracker = ArmTracker(reference, arm.measurement_latency_s, T, arm.measurement_noise_m)
    tracker.start(truth.measure(0))
    worst = rate_error = 0.0
    for k in range(truth.samples):
        seen = tracker.update(truth.measure(k))
        assert seen.lost_m is None                                  # tracked, never taken for lost
        target = reference.position[seen.k][:, ::2] + seen.deviation_m
        worst = max(worst, float(np.abs(target - truth.position[k][:, ::2]).max()))
        if k * T >= 20.0:
            rate_error = max(rate_error, abs(tracker.rate - (1.0 + arm.speed_error)))
    assert worst < PROGRESS_EPS_M + 3 * arm.measurement_noise_m
    assert rate_error <= RATE_TOL


def test_an_arm_off_its_path_beyond_the_tracker_is_lost(campaign, reference) -> None:
    """An arm 80 mm off its path, beyond the 50 mm the tracker's offset may hold: from the first
    update an interface is measured up to 30 mm from where the tracker puts it (the offset clipped
    to 50 mm; the progress fit takes a part of the rest along the path, 21 mm are left at the
    tenth), so the arm counts as lost after exactly LOCK_LOSS_PERIODS periods; the rehearsal stops
    the rig then, names why, and no margin goes negative through the braking."""
    T = reference.t_s[1] - reference.t_s[0]
    arm = ArmSettings(path_offset_m=(0.08, 0.0))
    truth = SimulatedArm(reference, arm, T, seed=2)
    tracker = ArmTracker(reference, 0.0, T, 0.0)
    tracker.start(truth.measure(0))
    lost = [tracker.update(truth.measure(k)).lost_m for k in range(LOCK_LOSS_PERIODS + 1)]
    assert lost[:LOCK_LOSS_PERIODS - 1] == [None] * (LOCK_LOSS_PERIODS - 1)
    assert LOCK_LOSS_M < lost[LOCK_LOSS_PERIODS - 1] <= 0.08 - OFFSET_MAX_M
    run = _mpc_run(campaign, reference, 5.0, path_offset_m=(0.08, 0.0))
    stop = run.metrics.protective_stop
    assert stop is not None and stop.reason.startswith("the arm is lost")
    assert stop.t_s == pytest.approx((LOCK_LOSS_PERIODS - 1) * T)
    assert run.log.margins.min() > 0


def test_the_arm_table_is_read_and_checked(campaign_copy) -> None:
    text = campaign_copy.read_text()
    campaign_copy.write_text(text + "\n[arm]\nstart_delay_s = 0.1\nspeed_error = -0.01\npath_offset_m = [0.002, 0.0]\n")
    arm = load_campaign(campaign_copy).arm
    assert (arm.start_delay_s, arm.speed_error, arm.path_offset_m) == (0.1, -0.01, (0.002, 0.0))
    assert not arm.nominal
    campaign_copy.write_text(text + "\n[arm]\nspeed_error = 2.0\n")
    with pytest.raises(InputError, match=r"arm\.speed_error"):
        load_campaign(campaign_copy)


def test_a_sweep_run_gets_the_arm_it_names(campaign) -> None:
    names = ("arm_speed_error", "arm_start_delay_s", "arm_path_offset_m", "measurement_noise_m",
             "measurement_latency_s")
    run = run_campaign(campaign, names, np.array([-0.01, 0.15, 0.004, 5e-5, 0.008]), seed=9)
    a = run.arm
    assert (a.speed_error, a.start_delay_s) == (-0.01, 0.15)
    assert (a.measurement_noise_m, a.measurement_latency_s) == (5e-5, 0.008)
    assert np.hypot(*a.path_offset_m) == pytest.approx(0.004)


def _mpc_run(campaign, reference, seconds: float, **changes):
    """The MPC on the first ``seconds`` of the default campaign, plant and arm changed."""
    plant = {k: v for k, v in changes.items() if k in {f.name for f in dataclasses.fields(campaign.plant)}}
    arm = {k: v for k, v in changes.items() if k not in plant}
    camp = dataclasses.replace(campaign, plant=dataclasses.replace(campaign.plant, **plant),
                               arm=dataclasses.replace(campaign.arm, **arm))
    short = window(reference, 0.0, seconds)
    from gravcomp.mpc.workflow import check_any

    chk = check_any(camp, short)
    return rehearse_controller("mpc", make_controller("mpc", camp, short, chk), camp, short, chk)


def _tracking(run) -> float:
    log = run.log
    C = log.controlled
    return float(max(np.abs(log.error_x[:C]).max(), np.abs(log.error_z[:C]).max()))


@pytest.mark.parametrize("changes", [
    {"gain": tuple(1.0 + 0.05 * np.sin(np.arange(9.0) + 1.0))},     # every axis its own gain, ±5 %
    {"gain": tuple(1.0 + 0.15 * np.cos(np.arange(9.0)))},           # the wide box's ±15 %
    {"start_delay_s": -0.2, "speed_error": 0.01, "measurement_noise_m": 1e-4, "measurement_latency_s": 0.01,
     "path_offset_m": (0.003, -0.002)},
])
def test_the_mpc_tracks_the_true_arm_off_nominal(campaign, reference, changes) -> None:
    """Off-nominal rigs and arms the MPC used to lose (a gain error drifted it by 88–971 mm into a
    protective stop; the delay mismatch stopped it): complete, every margin positive, tracking
    within the issue's 1 mm of the true arm."""
    run = _mpc_run(campaign, reference, 40.0, **changes)
    assert run.metrics.protective_stop is None
    assert run.log.margins.min() > 0
    assert _tracking(run) <= TRACKING_TARGET_M


@pytest.mark.parametrize("delay_s", [0.0164, 0.02, 0.04])
def test_a_rig_later_than_the_model_is_learnt_and_tracked(campaign, reference, delay_s: float) -> None:
    """A plant delay of 1.64, 2 and 4 periods against the model's one (the delay-mismatch fault
    that stopped the MPC 3.3 s after its window; 1.64 T trailed by 71 mm in a sweep): the delay
    the rig shows is learnt to the candidate nearest it (the plant interpolates its setpoints, so
    0.64 extra periods fit 0.75 best among 0.5 and 0.75), and over the first 40 s of the campaign
    there is no stop, every margin is positive and the tracking is within the issue's 1 mm of the
    arm throughout (before the delay was learnt, a 2 T rig trailed by 6.5 mm at 12–16 s), within 10
    µm once it is learnt (measured: 0.33, 0.12, 0.19 mm while learning, 7, 6, 5 µm after 20 s)."""
    from gravcomp.mpc.workflow import check_any

    camp = dataclasses.replace(campaign, plant=dataclasses.replace(campaign.plant, delay_s=delay_s))
    short = window(reference, 0.0, 40.0)
    chk = check_any(camp, short)
    controller = make_controller("mpc", camp, short, chk)
    run = rehearse_controller("mpc", controller, camp, short, chk)
    extra = delay_s / campaign.rig.period_s - 1.0
    assert abs(controller.response.extra_periods - extra) <= DELAY_STEP_PERIODS / 2
    assert run.metrics.protective_stop is None
    assert run.log.margins.min() > 0
    log = run.log
    err = np.maximum(np.abs(log.error_x).max(axis=1), np.abs(log.error_z).max(axis=1))
    assert err.max() <= TRACKING_TARGET_M
    assert err[log.t_s >= 20.0].max() <= 0.01 * TRACKING_TARGET_M


def test_a_gain_in_the_deadband_does_not_saturate_a_drive(campaign, reference) -> None:
    """Nominal-box run 3 (seed 1000006): per-axis gains within ±0.47 % (inside the gain estimate's
    deadband, so they stay in the bias) and an arm 4.7 mm off its path, measured with 19 µm of noise
    and 6 ms of latency. When the MPC planned with the drives' full limits, a winch asked for its
    full acceleration by a command its gain magnified saturated, ran 70 mm past its command when it
    caught up, and its unit's global x trailed the arm by 99 mm at 88.5 s; with the drives'
    reserve (DRIVE_RESERVE) the first 90 s track within 1 mm (0.14 mm measured)."""
    from gravcomp.mpc.workflow import check_any

    names = ("gain", "arm_speed_error", "arm_start_delay_s", "arm_path_offset_m", "measurement_noise_m",
             "measurement_latency_s")
    camp = run_campaign(campaign, names, np.array([1.004706378, 0.000206755738, -0.1519796438, 0.00466963171,
                                                   1.925830146e-05, 0.006172063026]), seed=1000006)
    chk = check_any(camp, reference)
    run = rehearse_controller("mpc", make_controller("mpc", camp, reference, chk), camp, reference, chk, steps=9000)
    assert run.metrics.protective_stop is None
    assert run.log.margins.min() > 0
    assert _tracking(run) <= TRACKING_TARGET_M


def test_margins_no_plan_keeps_are_held_as_closely_as_the_limits_allow(campaign, reference) -> None:
    """Per-axis gains within ±3 %, a delay of 1.5 T, a 2 ms servo lag, an arm 0.5 % fast and 3 mm
    off its path: in the close approach at 18 s no plan keeps the margin rows (the plan's own
    rates there ask for what the drives have, and the mismatch for more). With the rows dropped,
    the offsets drifted: the binding margin fell 160 mm behind the plan's and the supervisor
    stopped the rig at 18.71 s. With them softened, over the first 25 s there is no stop, the least
    true margin is within the plan's back-off of the least the plan holds (335.8 against 340.1 mm
    measured), and tracking stays within 1 mm."""
    from gravcomp.mpc.workflow import check_any

    names = ("delay_s", "servo_lag_s", "gain", "noise_std_m", "arm_speed_error", "arm_path_offset_m",
             "measurement_noise_m", "measurement_latency_s")
    camp = run_campaign(campaign, names, np.array([0.015, 0.002, 1.03, 5e-6, 0.005, 0.003, 5e-5, 0.005]), seed=3)
    chk = check_any(camp, reference)
    controller = make_controller("mpc", camp, reference, chk)
    run = rehearse_controller("mpc", controller, camp, reference, chk, steps=2500)
    assert run.metrics.protective_stop is None
    assert run.log.counts()["margins_dropped"] > 0                  # the case the softened rows are for
    C = run.log.controlled
    assert run.log.margins.min() >= controller.r_margin[:C].min() - campaign.controller.plan_backoff_m
    assert _tracking(run) <= TRACKING_TARGET_M


def test_a_check_without_a_plan_starts_the_rig_on_the_best_offsets(campaign, reference) -> None:
    """A check without a plan (a 0.3 m jump of unit 3 five seconds into a window at 34.4 s, the plan
    and the reference the rig can follow taken from its check): the rig used to start on the
    check's schedule, every margin at 0.0 mm, and was stopped at once; it starts on the first
    sample's best offsets (374 mm here, from the layout's closed form) and no margin is ever
    negative."""
    from gravcomp.mpc.faults import jumped_reference
    from gravcomp.mpc.workflow import check_any
    from gravcomp.pipeline.campaign import Fault

    fault = Fault(name="reference-jump", start_s=5.0, end_s=7.0)
    jumped = jumped_reference(window(reference, 34.4, 56.4), (fault,))
    chk = dataclasses.replace(check_any(campaign, jumped), plan=None, followed=None)
    best = campaign.layout.best_margin(jumped.position[0, :, 0], chk.f_m[0], campaign.rig.slider_travel_m)
    run = rehearse_controller("mpc", make_controller("mpc", campaign, jumped, chk), campaign, jumped, chk, (fault,))
    assert run.log.margins[0].min() == pytest.approx(float(best), abs=1e-9)
    assert run.log.margins.min() >= 0.0


RUN6_NAMES = ("delay_s", "servo_lag_s", "gain", "noise_std_m", "encoder_resolution_m", "arm_speed_error",
              "arm_start_delay_s", "arm_path_offset_m", "measurement_noise_m", "measurement_latency_s")
RUN6_VALUES = (0.006277789818, 0.001405141902, 0.9886071222, 2.275028318e-06, 6.389996158e-07, 0.007323826358,
               0.1098097729, 0.003337604472, 7.873420365e-05, 0.006572852852)
"""Nominal-box run 6 (seed 1000009) of the 32-run sweep: its 16.45–16.64 s and 308.3 s steps
had no plan, the fixed correction leaving the drives' limit rows infeasible by a few µm."""

LIMIT_LP_TOL_M = 1e-9
"""A limit row counts as met by HiGHS's point within this [m] (its feasibility tolerance is 1e-7
on scaled rows; the departures measured are µm)."""


def test_a_correction_the_limits_cannot_hold_yields_to_them(campaign, reference) -> None:
    """Run 6's first 17 s: at 16.45, 16.52 and 16.64 s the tracking correction's profile plus the
    feed-forward's change asked beam 1 for a few µm more than its acceleration row allows, no
    plan existed and the step fell back (three fallbacks; the 308 s ones took tracking to 1.25
    mm). Now the correction yields: at each such step HiGHS (not the controller's solver) confirms
    the limit rows are infeasible with the profile as it was and feasible with the departure e
    the controller took, and e is the least: no larger (2-norm) than the least-|e|₁ departure
    HiGHS finds. No fallback, no stop, margins positive, tracking within 1 mm."""
    from scipy.optimize import linprog

    from gravcomp.mpc.workflow import check_any

    camp = run_campaign(campaign, RUN6_NAMES, np.array(RUN6_VALUES), seed=1000009)
    chk = check_any(camp, reference)
    controller = make_controller("mpc", camp, reference, chk)
    seen = []
    yielded = controller._yielded

    def recording(f):
        out = yielded(f)
        seen.append((f, out))
        return out

    controller._yielded = recording
    run = rehearse_controller("mpc", controller, camp, reference, chk, steps=1700)
    assert run.metrics.solver.fallbacks == 0
    assert run.metrics.solver.correction_yielded_steps == len(seen) >= 1
    assert run.metrics.protective_stop is None and run.log.margins.min() > 0
    assert _tracking(run) <= TRACKING_TARGET_M
    M, cols, rows = controller.M, controller._c_cols_all, controller._yield_rows
    A = controller.A_full[:rows]
    nz, ne = M.shape[1], len(cols)
    A_z, A_e = A @ M, A[:, cols]
    for f, out in seen:
        assert out is not None
        b = f.b_full[:rows] - A_e @ f.c_vals
        # the profile as it was: the least total excess over the rows, z free, is positive
        elastic = linprog(np.concatenate([np.zeros(nz), np.ones(rows)]), A_ub=np.hstack([A_z, -np.eye(rows)]), b_ub=b,
                          bounds=[(None, None)] * nz + [(0, None)] * rows, method="highs")
        assert elastic.status == 0 and elastic.fun > LIMIT_LP_TOL_M
        e = out[1]
        # with e, some z meets every row (HiGHS finds it)
        fixed = linprog(np.zeros(nz), A_ub=A_z, b_ub=b - A_e @ e + LIMIT_LP_TOL_M, bounds=[(None, None)] * nz,
                        method="highs")
        assert fixed.status == 0
        # the least-|e|₁ departure: e = p − q, p, q ≥ 0
        l1 = linprog(np.concatenate([np.zeros(nz), np.ones(2 * ne)]), A_ub=np.hstack([A_z, A_e, -A_e]), b_ub=b,
                     bounds=[(None, None)] * nz + [(0, None)] * (2 * ne), method="highs")
        assert l1.status == 0
        e_l1 = l1.x[nz:nz + ne] - l1.x[nz + ne:]
        assert np.linalg.norm(e) <= np.linalg.norm(e_l1) * (1 + 1e-6) + LIMIT_LP_TOL_M
