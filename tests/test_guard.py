"""The stop guard (mpc/guard.py): the supervisor's test on a command before it leaves."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gravcomp.mpc.faults import jumped_reference
from gravcomp.mpc.guard import GUARD_MARGIN_M, StopGuard
from gravcomp.mpc.rehearsal import make_controller, rehearse_controller
from gravcomp.mpc.supervisor import Supervisor
from gravcomp.mpc.sweep import window
from gravcomp.mpc.workflow import check_any
from gravcomp.pipeline.axes import THREE_UNITS, AxisArrays, tracked
from gravcomp.pipeline.campaign import Fault

RESERVE = 0.01
"""The brake command's reserve in these tests (the MPC's DRIVE_RESERVE)."""


@pytest.fixture(scope="module")
def f_short(campaign, reference):
    """(K, 2) the boundaries of the first 20 s."""
    return check_any(campaign, reference.head(2000)).f_m


def test_the_brake_command_slows_every_axis_by_its_deceleration(campaign, f_short) -> None:
    """By hand: a beam moving 3 mm a period slows by 0.99 a T², one moving less than that stops,
    an axis at rest stays, and the travel clips."""
    guard = StopGuard(campaign.rig, campaign.supervisor, f_short, THREE_UNITS, RESERVE)
    rig = campaign.rig
    T = rig.period_s
    a_beam, a_winch = rig.beam.accel_max_m_s2 * T**2, rig.winch.accel_max_m_s2 * T**2
    last = np.array([0.4, 0.1, -1.0, 0.9, 0.0, -1.5, 1.4, -0.1, -2.0])
    inc = np.array([3e-3, -0.5 * a_winch, 0.0, -3e-3, 0.0, 0.0, 0.0, 2e-3, 0.0])
    out = guard.brake(last, inc)
    expected = last.copy()
    expected[0] += 3e-3 - 0.99 * a_beam
    expected[3] += -3e-3 + 0.99 * a_beam
    expected[7] += 2e-3 - 0.99 * a_winch
    np.testing.assert_allclose(out, np.clip(expected, guard.lower, guard.upper), rtol=0, atol=1e-15)
    at_end = last.copy()
    at_end[0] = guard.upper[0]
    assert guard.brake(at_end, inc)[0] == guard.upper[0]


def test_a_command_at_rest_far_from_its_neighbours_goes(campaign, reference, f_short) -> None:
    """The rig at rest on the plan's first sample (margins about 0.3 m): nothing to brake."""
    check = check_any(campaign, reference.head(2000))
    guard = StopGuard(campaign.rig, campaign.supervisor, check.f_m, THREE_UNITS, RESERVE)
    xc = reference.position[0, :, 0]
    xb = check.first_offsets_m
    u = np.zeros(9)
    u[THREE_UNITS.xa], u[THREE_UNITS.xb], u[THREE_UNITS.za] = xc - xb, xb, reference.position[0, :, 2]
    assert guard.guard(0, u, u, np.zeros(9)) is None
    assert guard.worst(0, u, u, guard.lag_s()) > 0.2


def test_a_beam_rushing_at_its_neighbour_is_braked(campaign, f_short) -> None:
    """Beam 3 at full speed toward beam 5 with 60 mm between their margins: the supervisor's bound
    (the same function, noise-free) is below its floor, so the guard brakes, and the brake leaves
    the higher bound."""
    rig = campaign.rig
    T = rig.period_s
    layout = THREE_UNITS
    supervisor = Supervisor(rig, campaign.supervisor, f_short, np.zeros(9), layout=layout)
    guard = StopGuard(rig, campaign.supervisor, f_short, layout, RESERVE)
    k = 0
    f = f_short[k]
    # beams placed so that a2 (beam 3 against beam 5's unit) is 60 mm, every other margin large
    last = np.zeros(9)
    last[layout.za] = [-1.0, -1.5, -2.0]
    last[layout.xa] = [-1.0, 0.0, 0.0]
    margins = supervisor.M @ last - f[layout.pair_of_margins()]
    i = layout.margin_names.index("a2")
    last[layout.xa[2]] += 0.06 - margins[i]
    v = rig.beam.speed_max_m_s
    inc = np.zeros(9)
    inc[layout.xa[1]] = v * T
    command = last + inc
    lag = guard.lag_s()
    wanted = guard.worst(k, command, last, lag)
    j = min(k + rig.delay_steps, len(f_short) - 1)
    assert wanted == pytest.approx(float(supervisor.worst_margins(command, inc / T, j, lag).min()), abs=1e-12)
    assert wanted < campaign.supervisor.floor_m + GUARD_MARGIN_M
    braked = guard.guard(k, command, last, inc)
    assert braked is not None
    failing = supervisor.worst_margins(command, inc / T, j, lag) < guard.floor_m
    involved = np.any(supervisor.M[failing] != 0.0, axis=0)
    assert involved[layout.xa[1]]
    np.testing.assert_array_equal(braked, np.where(involved, guard.brake(last, inc), command))
    assert guard.worst(k, braked, last, lag) > wanted
    # the same with every unit's reference 20 mm off where the brake would leave it: no brake
    target = tracked(braked) + 0.02
    assert guard.guard(k, command, last, inc, 0.0, target, tracked(last)) is None
    # unless a unit is that far off already (a reference that jumped): then the brake goes
    assert guard.guard(k, command, last, inc, 0.0, target, tracked(last) + 0.03) is not None


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), speed=st.floats(0.0, 1.0))
def test_the_guard_passes_a_command_or_returns_a_better_brake(campaign, f_short, seed: int, speed: float) -> None:
    """Over random states and commands: the guard either lets the command go (its bound clears the
    guard's floor, or braking would not raise it) or returns a command whose bound is higher, within
    the travel, each axis either as commanded or braked: its increment no larger and no more than
    the deceleration smaller."""
    rng = np.random.default_rng(seed)
    rig = campaign.rig
    guard = StopGuard(rig, campaign.supervisor, f_short, THREE_UNITS, RESERVE)
    lim = AxisArrays.of(rig, THREE_UNITS)
    last = rng.uniform(lim.lower, lim.upper)
    inc = speed * rng.uniform(-1.0, 1.0, 9) * lim.speed * rig.period_s
    command = np.clip(last + inc + rng.uniform(-1.0, 1.0, 9) * lim.accel * rig.period_s**2, lim.lower, lim.upper)
    k = int(rng.integers(0, len(f_short)))
    lag = guard.lag_s()
    wanted = guard.worst(k, command, last, lag)
    out = guard.guard(k, command, last, inc)
    if out is None:
        return
    assert wanted < guard.floor_m and guard.worst(k, out, last, lag) > wanted
    assert np.all(out >= lim.lower) and np.all(out <= lim.upper)
    braked = out != command
    assert braked.any()
    np.testing.assert_array_equal(out[braked], guard.brake(last, inc)[braked])
    du = out[braked] - last[braked]
    free = (out[braked] > lim.lower[braked]) & (out[braked] < lim.upper[braked])
    assert np.all(np.abs(du) <= np.abs(inc[braked]) + 1e-15)
    assert np.all(np.abs(du[free]) >= np.abs(inc[braked][free]) - guard.decel[braked][free] - 1e-15)


def test_a_reference_jump_is_ridden_out_instead_of_stopped(campaign, reference) -> None:
    """Unit 3's reference steps 0.3 m for 2 s, 5 s into the window 172.2–194.2 s, and the MPC is
    made to chase it as given: the check's plan and the reference the rig can follow taken away (the
    check has both: :mod:`gravcomp.pipeline.followable`). Without the guard the MPC chased it and
    the supervisor stopped the rig at the jump (b2's bound at 2.4 mm); with it the rig brakes where
    its margins' bound would fall below the floor and is never stopped, no margin negative."""
    fault = Fault(name="reference-jump", start_s=5.0, end_s=7.0)
    jumped = jumped_reference(window(reference, 172.222, 194.222), (fault,))
    check = check_any(campaign, jumped)
    assert check.plan is not None and check.followed is not None
    check = dataclasses.replace(check, plan=None, followed=None)
    runs = {}
    for guarded in (False, True):
        controller = make_controller("mpc", campaign, jumped, check)
        if not guarded:
            controller.guard = None
        runs[guarded] = rehearse_controller("mpc", controller, campaign, jumped, check, (fault,))
    assert runs[False].metrics.protective_stop is not None
    run = runs[True]
    assert run.metrics.protective_stop is None
    assert run.metrics.solver.guard_braked_steps > 0
    assert run.log.margins.min() >= 0.0
    assert run.metrics.faults[0].recovery_time_s is not None


def test_what_the_rig_tracks_is_each_units_global_x_and_slider_z() -> None:
    """By hand, three units [xa, xb, za] each: [X1, Z1, X3, Z3, X5, Z5] = [xa + xb, za, …]; and row by row."""
    u = np.array([0.4, 0.1, -1.0, 0.9, -0.2, -1.5, 1.4, 0.3, -2.0])
    np.testing.assert_array_equal(tracked(u), [0.5, -1.0, 0.9 - 0.2, -1.5, 1.4 + 0.3, -2.0])
    np.testing.assert_array_equal(tracked(np.vstack([u, 2 * u])), np.vstack([tracked(u), tracked(2 * u)]))
