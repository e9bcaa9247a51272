"""The reference as the rig can follow it (pipeline/followable.py), the plan's slow winches near a
small margin (pipeline/plan.py) and a reference jump ridden out on them."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gravcomp.mpc.faults import jumped_reference
from gravcomp.mpc.rehearsal import make_controller, planned_reference, rehearse_controller
from gravcomp.mpc.sweep import window
from gravcomp.mpc.workflow import check_any
from gravcomp.pipeline.campaign import AxisLimits, Fault
from gravcomp.pipeline.followable import FOLLOW_SHARE, RATE_TOL, follow, follow_coordinate
from gravcomp.pipeline.plan import SLOW_SPEED_SHARE, near_speed, plan_offsets, reserved_rig

T = 0.01
BEAM = AxisLimits(travel_min_m=-6.0, travel_max_m=6.0, speed_max_m_s=1.0, accel_max_m_s2=1.0)
RESERVE = 0.05
ROUNDING_M = 1e-12
"""Sums of increments against the limits they were clipped to, within rounding [m]."""


def _limits() -> tuple[float, float]:
    keep = (1 - RESERVE) * FOLLOW_SHARE
    return BEAM.speed_max_m_s * keep * T, BEAM.accel_max_m_s2 * keep * T * T


def test_a_reference_the_rig_can_follow_is_returned_itself() -> None:
    t = np.arange(0, 20, T)
    r = 0.4 * np.sin(0.5 * t)                 # 0.2 m/s, 0.1 m/s²
    y, spans = follow_coordinate(r, BEAM, RESERVE, T)
    assert y is r and spans == []
    pos = np.zeros((len(t), 3, 3))
    pos[:, :, 0] = r[:, None]
    assert follow(t, pos, np.zeros_like(pos), _rig(), RESERVE, (1, 3, 5)) is None


def _rig():   # type: ignore[no-untyped-def]
    from gravcomp.pipeline.campaign import default_campaign_path, load_campaign

    return load_campaign(default_campaign_path()).rig


def test_a_step_from_rest_is_reached_in_the_bang_bang_time_without_passing_it() -> None:
    """A 0.3 m step from rest: at the follower's acceleration a' the time-optimal move takes
    2 √(h / a') (1.257 s at a' = 0.76 m/s²) while its peak speed √(h a') = 0.477 m/s stays below v';
    the follower rises, passing the step by no more than one period's change of increment A = a' T²
    (76 µm; the discrete braking curve rounds, 8.5 µm here), and rejoins within 0.1 s of that time."""
    h = 0.3
    r = np.zeros(600)
    r[100:] = h
    y, spans = follow_coordinate(r, BEAM, RESERVE, T)
    _, A = _limits()
    a = A / T**2
    assert len(spans) == 1 and spans[0][0] == 100 and spans[0][2]
    bang_bang = 2 * math.sqrt(h / a)
    # the move runs from the last sample on the old value (99) to the first on the step
    assert bang_bang <= (spans[0][1] - 99) * T <= bang_bang + 0.1
    assert np.all(np.diff(y) >= -A) and y.max() <= h + A
    np.testing.assert_array_equal(y[:100], 0.0)
    np.testing.assert_array_equal(y[spans[0][1]:], h)


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.integers(1, 1800), st.floats(-0.5, 0.5)), min_size=1, max_size=4),
       st.floats(0.0, 0.5), st.floats(0.05, 1.0), st.floats(-0.99, 0.99))
def test_the_follower_keeps_its_limits_and_is_the_reference_wherever_it_has_rejoined(jumps, amp, w, drift) -> None:
    """Random references (a sine, a drift up to 0.99 m/s, faster than the follower's own 0.76) with
    random steps, from sample 1 on: wherever the follower departs, its increments change by at most
    A and never grow beyond V (a drift faster than V is slowed toward it); outside the departures it
    is the reference to the bit; a departure ends on the reference, or at the end not rejoined; no
    break of the beam's limits is left where the follower is the reference."""
    t = np.arange(0, 20, T)
    r = amp * np.sin(w * t) + drift * 0.5 * t * (t < 10) + drift * 5.0 * (t >= 10)
    for at, size in jumps:
        r[at:] += size
    y, spans = follow_coordinate(r, BEAM, RESERVE, T)
    V, A = _limits()
    inside = np.zeros(len(r), dtype=bool)
    for first, end, rejoined in spans:
        inside[first:end] = True
        d = np.diff(y[max(first - 2, 0):end])
        if first < 2:
            d = np.concatenate([[0.0], d])    # the rig starts at rest
        assert np.all(np.abs(np.diff(d)) <= A * (1 + RATE_TOL) + ROUNDING_M)
        assert np.all(np.abs(d[1:]) <= np.maximum(V, np.abs(d[:-1])) + ROUNDING_M)
        assert rejoined == (end < len(r))
    np.testing.assert_array_equal(y[~inside], r[~inside])
    inc = np.diff(y)
    followed = ~inside[1:]
    assert np.all(np.abs(inc[followed]) <= BEAM.speed_max_m_s * T * (1 + RATE_TOL))


def test_a_step_at_the_second_sample_is_followed_from_rest() -> None:
    """The reference jumps between samples 0 and 1: the follower leaves from rest at sample 1 and
    its velocity is its own differences (forward at 0), not the jump's 30 m/s."""
    t = np.arange(0, 3, T)
    pos = np.zeros((len(t), 3, 3))
    pos[1:, 1, 0] = 0.3
    out = follow(t, pos, np.zeros_like(pos), _rig(), RESERVE, (1, 3, 5))
    assert out is not None and [d.coordinate for d in out.departures] == ["xc3"]
    y = out.position[:, 1, 0]
    assert y[0] == 0.0 and 0.0 < y[1] < 1e-3 and out.departures[0].rejoined
    assert abs(out.velocity[0, 1, 0] - (y[1] - y[0]) / T) <= ROUNDING_M


def test_the_velocity_is_the_followed_positions_central_difference() -> None:
    """On a 0.3 m step and back, every sample whose central difference the departure changed
    (first − 1 … end) carries the followed positions' own; elsewhere the given velocity stays."""
    t = np.arange(0, 6, T)
    pos = np.zeros((len(t), 3, 3))
    pos[200:400, 1, 0] = 0.3
    vel = np.zeros_like(pos)
    out = follow(t, pos, vel, _rig(), RESERVE, (1, 3, 5))
    assert out is not None and len(out.departures) == 2
    y, v = out.position[:, 1, 0], out.velocity[:, 1, 0]
    central = np.zeros_like(y)
    central[1:-1] = (y[2:] - y[:-2]) / (2 * T)
    np.testing.assert_allclose(v[1:-1], central[1:-1], atol=ROUNDING_M / T)
    assert np.abs(v).max() <= (1 - RESERVE) * FOLLOW_SHARE * 1.0 + 1e-9
    np.testing.assert_array_equal(np.delete(out.velocity, 1, axis=1), np.delete(vel, 1, axis=1))


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_references_of_a_few_samples_are_followed(n) -> None:
    """A jump in a reference of one to four samples: no index leaves the array."""
    r = np.zeros(n)
    r[n // 2:] = 0.3
    y, spans = follow_coordinate(r, BEAM, RESERVE, T)
    assert len(y) == n and (n < 2 or spans)
    assert all(not rejoined for _, _, rejoined in spans)


def test_a_drift_faster_than_the_follower_is_slowed_within_the_acceleration() -> None:
    """A unit drifting at 0.95 m/s (within the beam's 1 m/s, above the follower's 0.76) steps 0.3 m:
    the follower slows toward 0.76 m/s by A a period, never faster, and cannot catch a reference
    that stays faster than it: not rejoined by the end."""
    t = np.arange(0, 4, T)
    r = 0.95 * t
    r[100:] += 0.3
    y, spans = follow_coordinate(r, BEAM, RESERVE, T)
    V, A = _limits()
    assert len(spans) == 1 and not spans[0][2] and spans[0][0] == 100
    d = np.diff(y)
    assert np.all(np.abs(np.diff(d)) <= A * (1 + RATE_TOL) + ROUNDING_M)
    assert d[-1] == pytest.approx(V, abs=ROUNDING_M)


@pytest.fixture(scope="module")
def jump(campaign, reference):   # type: ignore[no-untyped-def]
    """Unit 3's reference steps 0.3 m for 2 s, 5 s into the window 34.4–56.4 s, and its check."""
    fault = Fault(name="reference-jump", start_s=5.0, end_s=7.0)
    jumped = jumped_reference(window(reference, 34.4, 56.4), (fault,))
    return fault, jumped, check_any(campaign, jumped)


def test_the_check_of_a_jump_plans_along_what_the_rig_can_follow(campaign, jump) -> None:
    """The check says NOT FEASIBLE where the reference breaks the beam (xc3 at 5.0 and 7.0 s, the
    jump's 29 m/s in a period), and still has a plan: along unit 3 followed at its limits, up to
    0.3 m from the jump and back on it 1.3 s later; the MPC tracks that with the plan's offsets."""
    _, jumped, chk = jump
    assert not chk.feasible and chk.plan is not None and chk.followed is not None
    assert {w.constraint for w in chk.windows} >= {"xc3_speed", "xc3_accel"}
    deps = chk.followed.departures
    assert [(d.coordinate, round(d.start_s, 2)) for d in deps] == [("xc3", 5.0), ("xc3", 7.0)]
    assert all(d.rejoined and 0.29 <= d.max_m <= 0.3 + ROUNDING_M and d.end_s - d.start_s < 1.5 for d in deps)
    np.testing.assert_array_equal(np.delete(chk.followed.position, 1, axis=1), np.delete(jumped.position, 1, axis=1))
    tracked = planned_reference(jumped, chk)
    np.testing.assert_array_equal(tracked.position, chk.followed.position)
    np.testing.assert_array_equal(tracked.offsets, chk.plan.xb)
    np.testing.assert_allclose(chk.plan.xa + chk.plan.xb, chk.followed.position[:, :, 0], atol=1e-12)


def test_near_speed_stops_within_half_the_room() -> None:
    """v L + v² / (2a) = (m* − floor) / 2 by construction, and the share's floor where there is no room."""
    from gravcomp.pipeline.campaign import SupervisorSettings

    rig = _rig()
    supervisor = SupervisorSettings()
    best = np.array([0.0, 0.02, 0.05, 0.2, 0.4])
    v = near_speed(best, rig, supervisor)
    a, L = rig.winch.accel_max_m_s2, supervisor.delay_max_s
    room = (best - supervisor.floor_m) / 2
    free = v > SLOW_SPEED_SHARE * rig.winch.speed_max_m_s
    np.testing.assert_allclose((v * L + v**2 / (2 * a))[free], room[free], rtol=1e-12)
    assert v[0] == SLOW_SPEED_SHARE * rig.winch.speed_max_m_s and free[2:].all()


def test_the_plan_is_the_same_to_the_bit_where_no_margin_is_small(campaign, reference) -> None:
    """The default campaign's first 40 s: m* ≥ 325 mm, v_near above the winch's limit, the same plan."""
    ref = reference.head(4000)
    chk = check_any(campaign, ref)
    f, xc = chk.f_m, ref.position[:, :, 0]
    rr = reserved_rig(campaign.rig, campaign.plan)
    assert near_speed(chk.plan.best_m, rr, campaign.supervisor).min() > rr.winch.speed_max_m_s
    plain = plan_offsets(ref.t_s, xc, f, campaign.rig, campaign.plan, campaign.controller.clearance_m)
    np.testing.assert_array_equal(plain.xb, chk.plan.xb)


@pytest.mark.slow
def test_a_jump_is_ridden_out_on_the_followed_reference(campaign, jump) -> None:
    """The jump of the window at 34.4 s (the one of bench/fault_sweep.py's ten that the interlock
    still stopped): the rig follows unit 3 at its limits, the plan's winches slow where m* falls to
    29 mm, and nothing stops it, brakes it or takes a margin below the interlock's floor; tracking
    recovers. Without the slow winches the plan balanced the pairs by driving winch 1 at its full
    0.475 m/s into a1 at 37 mm and the interlock stopped the rig 1.06 s into the jump."""
    fault, jumped, chk = jump
    run = rehearse_controller("mpc", make_controller("mpc", campaign, jumped, chk), campaign, jumped, chk, (fault,))
    assert run.metrics.protective_stop is None
    assert run.metrics.solver.guard_braked_steps == 0
    assert run.log.margins.min() >= campaign.supervisor.floor_m
    assert run.metrics.faults[0].recovery_time_s is not None
    # the same plan without the slow winches (z does not jump: the followed reference's f is the check's)
    unslowed = dataclasses.replace(chk, plan=plan_offsets(jumped.t_s, chk.followed.position[:, :, 0], chk.f_m,
                                                          campaign.rig, campaign.plan,
                                                          campaign.controller.clearance_m))
    again = rehearse_controller("mpc", make_controller("mpc", campaign, jumped, unslowed), campaign, jumped,
                                unslowed, (fault,))
    assert again.metrics.protective_stop is not None
