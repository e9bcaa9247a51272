"""The MPC controller and the closed loop: fast path against Clarabel, DAQP against Clarabel,
constraints at every step, perfect-plant tracking, fallback on solver failure, the safety layer."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from gravcomp.mpc.condensed import tracking_gain_is_stable
from gravcomp.mpc.controller import MPCController
from gravcomp.mpc.interface import Measurement, StepInfo
from gravcomp.mpc.plant import Plant
from gravcomp.mpc.rehearsal import initial_positions, planned_reference, rehearse_controller
from gravcomp.pipeline.axes import MARGINS, XA, XB, ZA
from gravcomp.pipeline.campaign import PlantSettings
from gravcomp.pipeline.collision import boundaries, margins
from gravcomp.pipeline.feasibility import check_feasibility
from gravcomp.pipeline.qp import CLARABEL_TOL, ParametricQP
from gravcomp.pipeline.reference import Reference
from tests.test_feasibility import _crossing, synthetic

PERFECT = PlantSettings(servo_lag_s=0.0, saturate=False, encoder_resolution_m=0.0, noise_std_m=0.0)
SOLVER_TOL = 1e-6
"""DAQP, Clarabel and the closed form agree on a QP solution to this [m]."""

ROW_TOL_M = 1e-7
"""A QP row may exceed its bound by the solver's tolerance [m]."""


@pytest.fixture(scope="module")
def check(reference, campaign):
    return check_feasibility(reference.t_s, reference.position, reference.velocity, campaign.rig)


def loop(campaign, reference, check, steps=None, plant=None, **kwargs):
    """The MPC built with ``kwargs``, rehearsed as ``gravcomp rehearse`` runs it (on ``plant``)."""
    camp = dataclasses.replace(campaign, plant=plant) if plant is not None else campaign
    ctl = MPCController(camp, reference, **kwargs)
    return ctl, rehearse_controller("mpc", ctl, camp, reference, check, steps=steps)


def test_fast_path_equals_clarabel_and_clarabel_is_used_when_a_constraint_binds(campaign, reference, check) -> None:
    ctl = MPCController(campaign, reference)
    start = initial_positions(reference, check)
    ctl.reset(start)
    plant = Plant.for_campaign(dataclasses.replace(campaign, plant=PERFECT), start)
    clarabel = ParametricQP(ctl.H, ctl.A, solver="clarabel")
    meas = plant.measure()
    seen = set()
    for _ in range(1500):
        f = ctl.formulate(meas)
        out = ctl.step(meas)
        command, rec = out.positions_m, out.info
        ref = clarabel.solve(f.g, f.b)
        assert ref.found
        plan = ctl.plan_of(f, ref.x)
        np.testing.assert_allclose(command, plan[0], atol=SOLVER_TOL)  # the step took the QP's optimum
        if rec.path == "qp":
            assert np.any(ctl.A @ ref.x > f.b - 1e-6)  # some constraint binds: the fast path was not exact
        seen.add(rec.path)
        meas = plant.step(command)
    assert seen == {"fast", "qp"}


@pytest.mark.slow
def test_daqp_and_clarabel_agree_on_the_paper_preset(campaign, reference, check) -> None:
    camp = dataclasses.replace(campaign, plant=PERFECT)
    ctl = MPCController(camp, reference, preset="paper", solver="daqp")
    start = initial_positions(reference, check)
    ctl.reset(start)
    clarabel = ParametricQP(ctl.H, ctl.A, solver="clarabel")
    plant = Plant.for_campaign(camp, start)
    meas = plant.measure()
    paths = []
    for _ in range(1500):
        f = ctl.formulate(meas)
        daqp = ctl.qp.solve(f.g, f.b)
        ref = clarabel.solve(f.g, f.b)
        assert daqp.found and ref.found
        # the same optimum: equal cost, and for a strongly convex QP two feasible points with
        # costs within δ of the optimum lie within ½‖x − y‖²_H ≤ 2δ of each other
        cost = [0.5 * x @ ctl.H @ x + f.g @ x for x in (daqp.x, ref.x)]
        gap = CLARABEL_TOL * (1 + abs(cost[1]))   # Clarabel stops within this of the optimum
        assert abs(cost[0] - cost[1]) <= gap
        d = daqp.x - ref.x
        assert 0.5 * d @ ctl.H @ d <= 2 * gap
        out = ctl.step(meas)
        paths.append(out.info.path)
        meas = plant.step(out.positions_m)
    assert "qp" in paths


def test_eliminated_equals_full_qp_with_equalities(campaign, reference, check) -> None:
    # the full nine-input QP with the tracking equalities, posed on the same state at every step
    camp = dataclasses.replace(campaign, plant=PERFECT)
    elim = MPCController(camp, reference, solver="daqp")
    full = MPCController(camp, reference, solver="clarabel", eliminate=False)
    start = initial_positions(reference, check)
    elim.reset(start)
    plant = Plant.for_campaign(camp, start)
    meas = plant.measure()
    paths = {"elim": [], "full": []}
    for _ in range(600):
        full.u_prev, full.du_prev, full.fb = elim.u_prev.copy(), elim.du_prev.copy(), elim.fb.copy()
        full.fb_rate, full.sent_prev = elim.fb_rate.copy(), elim.sent_prev.copy()
        full.sent_dprev = elim.sent_dprev.copy()
        full.estimator, full.response = copy.deepcopy(elim.estimator), copy.deepcopy(elim.response)
        expected = full.step(meas)
        command = elim.step(meas)
        np.testing.assert_allclose(command.positions_m, expected.positions_m, atol=SOLVER_TOL)
        paths["elim"].append(command.info.path)
        paths["full"].append(expected.info.path)
        meas = plant.step(command.positions_m)
    assert "qp" in paths["elim"] and paths["full"] == ["qp"] * 600


def test_every_constraint_holds_at_every_step(campaign, reference, check) -> None:
    # the MPC as rehearse runs it, on the check's plan: no protective stop, every command within the limits
    _, res = loop(campaign, planned_reference(reference, check), check, steps=6000)
    assert res.metrics.protective_stop is None
    rig = campaign.rig
    T = rig.period_s
    cmd = res.log.command
    assert res.log.violation.max() <= ROW_TOL_M
    assert res.counts["qp"] > 100 and res.counts["fallback"] == 0
    for axes, lim in ((XA, rig.beam), (XB, rig.winch), (ZA, rig.slider)):
        c = cmd[:, list(axes)]
        assert np.all(c >= lim.travel_min_m - ROW_TOL_M) and np.all(c <= lim.travel_max_m + ROW_TOL_M)
        assert np.abs(np.diff(c, axis=0)).max() <= lim.speed_max_m_s * T + ROW_TOL_M
        assert np.abs(np.diff(c, 2, axis=0)).max() <= lim.accel_max_m_s2 * T * T + ROW_TOL_M
    assert res.log.margins.min() >= 0.0
    assert res.metrics.negative_margin_samples == 0


def test_perfect_plant_tracks_below_a_micrometre_with_weights_on_states_1_to_6(campaign, reference, check) -> None:
    # Table 3's weights on states 1–6, none on 7–11; pure delay, no noise: the tracking alone
    # (without the balance weights a 10-step horizon cannot open the margins in time, so the
    # margin rows and the safety layer are off here; the default weights keep them: next tests)
    q = np.array(campaign.controller.q_diag)
    q[6:] = 0.0
    _, res = loop(campaign, reference, check, plant=PERFECT, q_diag=q, hard_margins=False, safety_layer=False)
    worst = max(v.max for v in res.metrics.tracking_error_mm.values())
    assert worst < 1e-3  # mm
    assert res.counts["fallback"] == 0


@pytest.mark.slow
def test_paper_preset_tracks_within_the_feed_forward_error_on_a_perfect_plant(campaign, reference, check) -> None:
    # the paper's own tracking problem (its full QP, weights on states 1–6, no margin rows, no
    # safety layer): the error stays below that of the bare feed-forward u_P = xc + τ ẋc through
    # a pure delay, ½ τ² max|ẍc|
    q = np.array(campaign.controller.q_diag)
    q[6:] = 0.0
    _, res = loop(campaign, reference, check, plant=PERFECT, preset="paper", q_diag=q, hard_margins=False,
                  safety_layer=False)
    accel = np.abs(np.diff(reference.velocity[:, :, [0, 2]], axis=0) / reference.period_s).max()
    bound_mm = 0.5 * reference.delay_s**2 * accel * 1e3
    worst = max(v.max for v in res.metrics.tracking_error_mm.values())
    assert worst < bound_mm
    assert res.counts["fallback"] == 0


@pytest.mark.slow
def test_default_plant_meets_the_tracking_target(campaign, reference, check) -> None:
    _, res = loop(campaign, reference, check)
    m = res.metrics
    assert all(v.max <= 1.0 for v in m.tracking_error_mm.values())
    assert m.negative_margin_samples == 0 and m.solver.fallbacks == 0


def test_paper_preset_trades_tracking_and_says_so(campaign, reference, check) -> None:
    from gravcomp.mpc.outputs import report_markdown

    _, res = loop(campaign, reference, check, steps=12000, preset="paper")
    assert res.metrics.tracking_traded  # x errors of tens of mm where balance pulls
    assert "Tracking was traded" in report_markdown(res, "FEASIBLE")


def test_forced_solver_failure_falls_back_and_is_counted(campaign, reference, check) -> None:
    camp = dataclasses.replace(campaign, plant=PERFECT)
    ctl = MPCController(camp, reference)
    ctl.set_solver_fault(lambda t: 1.0 <= t < 1.5)
    res = rehearse_controller("mpc", ctl, camp, reference, check, steps=300)
    assert res.counts["failures"] == 50 and res.counts["fallback"] == 50
    assert list(res.log.path[100:150]) == ["fallback"] * 50 and res.log.status[120] == "InjectedFailure"
    assert np.all(np.isfinite(res.log.command))
    assert res.metrics.solver.fallbacks == 50
    assert np.abs(res.log.error_x[-50:]).max() < 1e-5  # back on track after the window


def test_avoidance_reference_is_held_safe(campaign) -> None:
    # unit 3 passes 0.6 m left of unit 1 (avoidable with 0.7 m travel; zero offsets would collide)
    t, pos, vel = synthetic(*_crossing(0.6))
    ref = Reference(t_s=t, q=np.zeros((len(t), 7)), base=np.zeros((len(t), 3)), position=pos, velocity=vel,
                    period_s=0.01, delay_s=0.01, mode="synthetic")
    chk = check_feasibility(t, pos, vel, campaign.rig)
    assert chk.feasible and chk.point.zero_offset_margins_m.min() < -0.5
    _, res = loop(campaign, ref, chk)
    assert res.metrics.negative_margin_samples == 0 and res.log.margins.min() > 0
    assert res.log.states[:, 0].max() > 0.5  # unit 1's winch moved out of the way


def test_infeasible_reference_is_reported_not_hidden(campaign) -> None:
    t, pos, vel = synthetic(*_crossing(0.9))
    ref = Reference(t_s=t, q=np.zeros((len(t), 7)), base=np.zeros((len(t), 3)), position=pos, velocity=vel,
                    period_s=0.01, delay_s=0.01, mode="synthetic")
    chk = check_feasibility(t, pos, vel, campaign.rig)
    _, res = loop(campaign, ref, chk)
    # the collision cannot be avoided while tracking: the supervisor stops the rig while the braking
    # still keeps every true margin ≥ its floor, before any controller runs out of safe commands
    stop = res.metrics.protective_stop
    assert stop is not None and "within the braking distance" in stop.reason and stop.margin in MARGINS
    floor_mm = 1e3 * campaign.supervisor.floor_m
    assert 1.0 < stop.t_s < 10.0 and stop.predicted_margin_mm < floor_mm
    k = res.log.controlled
    assert k == round(stop.t_s / campaign.rig.period_s) and res.metrics.braking_steps == len(res.log.t_s) - k > 0
    assert res.log.margins[k:].min() >= 0.0 and stop.min_margin_through_braking_mm >= 0.0
    assert set(stop.last_safe_state_m) == {f"{a}{u}" for u in (1, 3, 5) for a in ("xa", "xb", "za")}
    assert min(stop.last_safe_margins_mm.values()) >= floor_mm
    assert np.all(res.log.position[-1] == res.log.position[-2])   # at rest at the end of the log
    assert res.metrics.negative_margin_samples == 0
    rig = campaign.rig
    assert np.all(np.isfinite(res.log.command))
    xb = res.log.command[:, XB]
    assert np.all(np.abs(xb) <= rig.slider_travel_m + 1e-9)


def test_safety_layer_corrects_a_colliding_command(campaign, reference) -> None:
    ctl = MPCController(campaign, reference)
    k = 2000
    j = k + ctl.delay_steps
    ctl.f[j] = [1.0, 0.0]                # f31, f53: unit 3 level with unit 1 …
    X = np.array([0.0, 0.9995, 2.0])     # … and 0.5 mm short of G to its right
    command = np.zeros(9)
    command[XA], command[ZA] = X, [0.0, 0.0, 3.0]
    ctl.u_prev = command.copy()
    ctl.du_prev = np.zeros(9)
    ctl.du_prev[XB[0]] = 0.5e-3          # winch 1 already moving out at 0.05 m/s
    assert margins(X, np.zeros(3), 1.0, 0.0).min() < 0
    rec = StepInfo()
    out = ctl.safety.correct(command, k, ctl.u_prev, ctl.du_prev, rec)
    assert rec.corrected and not rec.unsafe
    np.testing.assert_allclose(out[XA] + out[XB], X, atol=1e-15)  # units stay on the reference
    assert margins(out[XA], out[XB], 1.0, 0.0).min() >= -1e-15
    # a correction beyond what the winch can reach in one period is applied as far as it can go, and flagged
    deep = command.copy()
    deep[XA[1]] = 0.9
    rec = StepInfo()
    out = ctl.safety.correct(deep, k, ctl.u_prev, ctl.du_prev, rec)
    assert rec.corrected and rec.unsafe
    assert out[XB[0]] - ctl.u_prev[XB[0]] <= ctl.du_prev[XB[0]] + ctl.drive_ddu_max[XB[0]] + 1e-15   # the drive's limit


def test_tracking_gain_stability_bound() -> None:
    assert tracking_gain_is_stable(0.5, 1) and tracking_gain_is_stable(0.99, 1)
    assert not tracking_gain_is_stable(1.0, 2)  # z³ − z² + 1 has a root outside the unit circle
    assert tracking_gain_is_stable(0.3, 3)


def test_measurement_state_uses_the_reference_f(campaign, reference) -> None:
    ctl = MPCController(campaign, reference)
    p = np.arange(9, dtype=float) / 10
    x = ctl.state(p, 10)
    xa = p[XA]
    b = boundaries(reference.position[:, :, 2], reference.velocity[:, :, 2], campaign.rig)
    assert x[9] == pytest.approx((2 * xa[1] - xa[0] - xa[2]) - (b.f31[10] - b.f53[10]))
    assert Measurement(10, 0.1, p).positions_m is p
