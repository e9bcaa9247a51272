"""The optimal-avoidance plan: known answers by hand, the spline, the bound, every limit at every
sample, and the MPC tracking it on hand-built references without a protective stop."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gravcomp.mpc.controller import MPCController
from gravcomp.mpc.rehearsal import rehearse_controller
from gravcomp.pipeline.campaign import PlanSettings
from gravcomp.pipeline.collision import boundaries
from gravcomp.pipeline.feasibility import check_feasibility
from gravcomp.pipeline.plan import (
    _Grid,
    _window,
    balance_bound,
    margin_efficiency,
    plan_offsets,
    reserved_rig,
    spline_basis,
)
from gravcomp.pipeline.reference import Reference
from tests.test_feasibility import _crossing, synthetic

HAND_TOL_M = 1e-5
"""A plan's QP solution agrees with a hand-derived optimum to this (Clarabel's tolerance) [m]."""

BOUND_TOL_M = 1e-6
"""The bound LP's solution is optimal to Clarabel's tolerance, about 1e-8 relative [m]."""

ROW_TOL = 1e-7
"""A limit may be exceeded by the solver's tolerance (m, m/s, m/s²) [-]."""


def _plan(campaign, xc, zc, **settings):
    t, _, vel = synthetic(xc, zc)
    b = boundaries(zc, vel[:, :, 2], campaign.rig)
    s = dataclasses.replace(campaign.plan, **settings)
    return plan_offsets(t, xc, np.column_stack([b.f31, b.f53]), campaign.rig, s, campaign.controller.clearance_m), b


def test_spline_basis_is_a_partition_of_unity_with_exact_derivatives() -> None:
    J, Jd = spline_basis(101, 8)
    np.testing.assert_allclose(J.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(Jd.sum(axis=1), 0.0, atol=1e-12)
    # control points on a line reproduce the line (shifted by half a knot) and its slope
    grid = _Grid.of(101, 8, 0.01)
    c = 0.3 * np.arange(grid.nk)
    x = J @ c
    np.testing.assert_allclose(np.diff(x) / 0.01, 0.3 / 0.08, rtol=1e-9)
    np.testing.assert_allclose(grid.rate @ c, 0.3 / 0.08, rtol=1e-9)
    np.testing.assert_allclose(grid.accel @ c, 0.0, atol=1e-9)


def test_static_same_z_pair_has_the_hand_optimum(campaign) -> None:
    # units 1 and 3 level (f31 = G = 1 m), 1.2 m apart: d31 = 0.2; unit 5 far in z: d53 = 1.8.
    # margins ≥ min(m* − 10 mm, 0.5) = 0.5 need xb1 ≥ 0.3; s11 = −1.6 + xb1 + xb5 is best at
    # xb1 = xb5 = +B = 0.7 (−0.2), s10 = s11 − 2 xb3 at xb3 = −0.1 (0): the unique optimum, but for
    # the MPC's braking envelope, which holds the offsets up to δ = a h²/8 inside the travel
    n = 200
    xc = np.tile([0.0, 1.2, 3.0], (n, 1))
    zc = np.tile([0.0, 0.0, 5.0], (n, 1))
    p, _ = _plan(campaign, xc, zc)
    rig = reserved_rig(campaign.rig, campaign.plan)
    B, delta = rig.slider_travel_m, rig.winch.accel_max_m_s2 * campaign.plan.knot_step_s**2 / 8
    for i in (0, 2):
        assert np.all(p.xb[:, i] >= B - delta - HAND_TOL_M) and np.all(p.xb[:, i] <= B + HAND_TOL_M)
    assert p.min_margin_m >= 0.5 - HAND_TOL_M
    assert np.all(p.s11 >= -0.2 - 2 * delta - HAND_TOL_M) and np.all(p.s11 <= -0.2 + HAND_TOL_M)
    # the bound: |c + xb1 + xb5| ≥ 1.6 − 1.4 at every sample
    assert p.balance_bound_m == pytest.approx(0.2, abs=1e-6)


def test_static_pair_with_an_interior_optimum(campaign) -> None:
    # d31 = 0.2, d53 = 0.6 (unit 5 at x = 1.8, far in z): margins ≥ 0.5 need xb1 ≥ 0.3 + xb3⁺ and
    # xb5 ≤ 0.1 + xb3⁻; s11 = −0.4 + xb1 + xb5 = 0 and s10 = s11 − 2 xb3 = 0 are reachable together:
    # xb3 = 0, xb1 + xb5 = 0.4 with xb1 ∈ [0.3, 0.7] (b1 ≥ 0.5; the travel), balanced
    # exactly, inside the travel (the optimum is that segment: motion picks a constant point on it)
    n = 200
    xc = np.tile([0.0, 1.2, 1.8], (n, 1))
    zc = np.tile([0.0, 0.0, 5.0], (n, 1))
    p, _ = _plan(campaign, xc, zc)
    np.testing.assert_allclose(p.xb[:, 1], 0.0, atol=HAND_TOL_M)
    np.testing.assert_allclose(p.xb[:, 0] + p.xb[:, 2], 0.4, atol=HAND_TOL_M)
    assert np.all(p.xb[:, 0] >= 0.3 - HAND_TOL_M) and np.all(p.xb[:, 0] <= 0.7 + HAND_TOL_M)
    assert np.ptp(p.xb, axis=0).max() <= HAND_TOL_M          # held still
    assert np.abs(p.s10).max() <= HAND_TOL_M and np.abs(p.s11).max() <= HAND_TOL_M
    assert p.min_margin_m >= 0.5 - HAND_TOL_M
    assert p.balance_bound_m == pytest.approx(0.0, abs=1e-6)


def test_balance_bound_of_a_step_is_half_what_the_winches_cannot_follow(campaign) -> None:
    # c jumps by H between two samples; y = xb1 + xb5 moves at most 2 v T in that period, so
    # |c + y| ≤ t on both sides needs H − 2 v T ≤ 2 t; ramping up to 2 v before the jump (within
    # 2a, inside the tube) attains it
    n, H = 400, 0.9
    c = np.where(np.arange(n) < n // 2, 0.0, H)
    rig = reserved_rig(campaign.rig, PlanSettings())
    bound, _ = balance_bound(c, _Grid.of(n, 8, rig.period_s), rig)
    assert bound == pytest.approx((H - 2 * rig.winch.speed_max_m_s * rig.period_s) / 2, abs=1e-6)


@pytest.mark.parametrize("depth", [0.3, 0.6])
def test_plan_keeps_every_limit_at_every_sample_on_a_crossing(campaign, depth: float) -> None:
    xc, zc = _crossing(depth)
    p, b = _plan(campaign, xc, zc)
    rig = reserved_rig(campaign.rig, campaign.plan)
    T = rig.period_s
    for axis, lim in ((p.xb, rig.winch), (p.xa, rig.beam)):
        assert np.all(axis <= lim.travel_max_m + ROW_TOL) and np.all(axis >= lim.travel_min_m - ROW_TOL)
        assert np.abs(np.diff(axis, axis=0)).max() / T <= lim.speed_max_m_s * (1 + 1e-6) + ROW_TOL
        assert np.abs(np.diff(axis, 2, axis=0)).max() / T**2 <= lim.accel_max_m_s2 * (1 + 1e-6) + ROW_TOL
    # the margins recomputed from the beams and offsets, and the target held
    a1 = p.xa[:, 1] - p.xa[:, 0] - b.f31
    b2 = p.xa[:, 2] - p.xa[:, 1] - p.xb[:, 1] - b.f53
    np.testing.assert_allclose(p.margins[:, [0, 3]], np.column_stack([a1, b2]), atol=1e-12)
    assert np.all(p.margins.min(axis=1) >= p.target_m - 1e-6) and not p.shortfall_windows
    assert p.min_margin_m <= p.best_m.min() + 1e-9   # never better than the best achievable
    assert p.balance_max_m >= p.balance_bound_m - BOUND_TOL_M


def test_margin_efficiency_by_hand() -> None:
    eff = margin_efficiency(np.array([0.1, 0.45, 0.6, -0.2]), np.array([0.2, 0.9, 0.7, -0.1]), 0.5)
    # refs 0.2, 0.5, 0.5 (the fourth excluded): ratios 0.5, 0.9, 1.2
    assert eff.min == pytest.approx(0.5) and eff.median == pytest.approx(0.9)
    assert eff.share_95 == pytest.approx(1 / 3) and eff.excluded_samples == 1


def _fast_z_pass() -> tuple[np.ndarray, np.ndarray]:
    """Unit 3's slider passes unit 1's in z (4 m in 8 s) while they are 0.8 m apart in x."""
    n = 1001
    s = np.clip((np.arange(n) * 0.01 - 1.0) / 8.0, 0.0, 1.0)
    z3 = 2.0 - 4.0 * s**3 * (10 - 15 * s + 6 * s**2)
    xc = np.tile([0.0, 0.8, 4.0], (n, 1))
    zc = np.column_stack([np.zeros(n), z3, np.full(n, 5.0)])
    return xc, zc


@pytest.mark.parametrize("case", ["crossing", "same-z", "z-pass"])
def test_feasible_hand_built_references_rehearse_without_a_stop(campaign, case: str) -> None:
    if case == "crossing":
        xc, zc = _crossing(0.6)
    elif case == "same-z":
        xc, zc = np.tile([0.0, 1.2, 3.0], (400, 1)), np.tile([0.0, 0.0, 5.0], (400, 1))
    else:
        xc, zc = _fast_z_pass()
    t, pos, vel = synthetic(xc, zc)
    ref = Reference(t_s=t, q=np.zeros((len(t), 7)), base=np.zeros((len(t), 3)), position=pos, velocity=vel,
                    period_s=0.01, delay_s=0.01, mode="synthetic")
    chk = check_feasibility(t, pos, vel, campaign.rig, campaign.plan, campaign.controller.clearance_m)
    assert chk.feasible and chk.plan is not None
    planned = ref.with_offsets(chk.plan.xb, chk.plan.xb_rate)
    res = rehearse_controller("mpc", MPCController(campaign, planned), campaign, ref, chk)
    assert res.metrics.protective_stop is None and res.metrics.negative_margin_samples == 0
    # the MPC holds the plan's worst margin less its back-off (within the plant's noise, 1 mm)
    worst = float(res.log.margins.min())
    assert worst >= chk.plan.min_margin_m - campaign.controller.plan_backoff_m - 1e-3
    assert worst >= campaign.controller.clearance_m
    assert max(v.max for v in res.metrics.tracking_error_mm.values()) <= 0.05


def test_a_clearance_above_the_best_margin_is_not_feasible(campaign) -> None:
    # m* = 0.7 − 0.69 = 10 mm: avoidable, but below the 20 mm clearance
    t, pos, vel = synthetic(*_crossing(0.69))
    chk = check_feasibility(t, pos, vel, campaign.rig, campaign.plan, 0.02)
    assert not chk.feasible
    w = next(w for w in chk.windows if w.constraint == "a1/b1")
    assert w.shortfall_m == pytest.approx(0.01, abs=1e-5)
    assert check_feasibility(t, pos, vel, campaign.rig, campaign.plan, 0.005).feasible


PANDA_Y_UP_KEYFRAMES = """duration_s,j1_deg,j2_deg,j3_deg,j4_deg,j5_deg,j6_deg,j7_deg
0,0,40,0,-60,0,100,0
10,35,40,0,-60,0,100,0
10,35,70,30,-40,40,120,45
10,-35,70,30,-40,40,120,45
10,-35,20,-30,-90,-40,90,-45
10,30,20,-30,-90,-40,90,-45
10,30,60,40,-50,70,130,90
10,-30,60,40,-50,70,130,90
10,0,40,0,-60,0,100,0
"""


def panda_y_up_campaign(folder: Path) -> Path:
    """An 80 s campaign on example-robot-data's Panda, stood up in the rig's y-up frame by a
    wrapper URDF (a fixed root joint turning its z-up base −90° about x), interfaces on links 3, 5
    and 8, the rig of the reference tests (G = 0.3 m, travel ±0.3 m). Returns the campaign path."""
    from tests.conftest import panda_urdf
    from tests.test_cli_reference import PANDA_CAMPAIGN

    wrapper = ('<link name="rig_mount"/>\n  <joint name="rig_mount_joint" type="fixed">\n'
               '    <parent link="rig_mount"/>\n    <child link="panda_link0"/>\n'
               '    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>\n  </joint>\n  ')
    text = panda_urdf().read_text()
    if '<link name="panda_link0">' not in text:
        raise AssertionError("the Panda URDF has no panda_link0")
    (folder / "panda_y_up.urdf").write_text(text.replace('<link name="panda_link0">',
                                                         wrapper + '<link name="panda_link0">', 1))
    campaign = PANDA_CAMPAIGN.format(urdf="panda_y_up.urdf")
    for old, new in (('link = "panda_hand"', 'link = "panda_link8"'), ("y_m = 1.5", "y_m = 0.0"),
                     ("yaw_rad = 0.5", "yaw_rad = 0.0")):
        if old not in campaign:
            raise AssertionError(f"{old!r} not in the Panda campaign")
        campaign = campaign.replace(old, new)
    (folder / "keyframes.csv").write_text(PANDA_Y_UP_KEYFRAMES)
    path = folder / "panda.toml"
    path.write_text(campaign)
    return path


@pytest.mark.slow
def test_a_second_arm_that_checks_feasible_rehearses_without_a_stop(tmp_path) -> None:
    import json

    from gravcomp.cli import main

    camp = panda_y_up_campaign(tmp_path)
    out = tmp_path / "out"
    assert main(["rehearse", str(camp), "-o", str(out), "--controllers", "mpc,spread"]) == 0
    check = json.loads((out / "check" / "report.json").read_text())
    assert check["feasible"] and check["zero_offset_windows"]   # avoidance is needed
    assert check["crossings"]["53"]["count"] > 0                 # units 3 and 5 reorder in x
    for name in ("mpc", "spread"):
        m = json.loads((out / name / "metrics.json").read_text())
        assert m["protective_stop"] is None and m["negative_margin_samples"] == 0, name
        assert min(m["min_margin_mm"].values()) >= 1e3 * check["clearance_m"], name
    mpc = json.loads((out / "mpc" / "metrics.json").read_text())
    assert mpc["solver"]["margins_dropped_steps"] == 0
    # the MPC holds the plan's worst margin less its back-off
    assert min(mpc["min_margin_mm"].values()) >= 1e3 * (check["plan"]["min_margin_m"] - 0.005) - 1.0


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 300), half=st.integers(0, 40), m=st.integers(1, 50))
def test_the_sliding_extremes_are_scipy_ndimage_filters_at_the_centres(seed: int, n: int, half: int, m: int) -> None:
    """The limit rows' window min and max equal scipy.ndimage's nearest-mode filters, to the bit,
    for centres anywhere (also off the samples: clipped)."""
    from scipy.ndimage import maximum_filter1d, minimum_filter1d

    rng = np.random.default_rng(seed)
    values = rng.normal(size=n)
    centre = rng.integers(-half - 5, n + half + 5, m)
    lo, hi = _window(values, centre, half)
    c = np.clip(centre, 0, n - 1)
    np.testing.assert_array_equal(lo, minimum_filter1d(values, 2 * half + 1, mode="nearest")[c])
    np.testing.assert_array_equal(hi, maximum_filter1d(values, 2 * half + 1, mode="nearest")[c])


def test_the_bound_after_the_plan_is_the_bound_beside_it(campaign, monkeypatch: pytest.MonkeyPatch) -> None:
    """A long campaign solves the balance bound's LP after the plan's QP instead of beside it (the
    two solvers' memory): the same plan and the same bound, to the bit."""
    import gravcomp.pipeline.plan as plan

    xc, zc = _crossing(0.6)
    beside, _ = _plan(campaign, xc, zc)
    monkeypatch.setattr(plan, "BESIDE_MAX_SAMPLES", 0)
    after, _ = _plan(campaign, xc, zc)
    assert np.isfinite(beside.balance_bound_m) and after.balance_bound_m == beside.balance_bound_m
    np.testing.assert_array_equal(after.xb, beside.xb)


def test_on_solve_is_called_once_as_the_first_qp_is_solved(campaign) -> None:
    """``on_solve`` runs once, after the rows are assembled and before the plan is done (the soft
    retry does not call it again); work started there leaves the plan as it is, to the bit."""
    import threading

    xc, zc = _crossing(0.6)
    t, _, vel = synthetic(xc, zc)
    b = boundaries(zc, vel[:, :, 2], campaign.rig)
    f = np.column_stack([b.f31, b.f53])
    calls: list[int] = []
    spins: list[threading.Thread] = []

    def started() -> None:
        calls.append(threading.get_ident())
        spin = threading.Thread(target=lambda: sum(range(2_000_000)))   # GIL-bound work beside the solve
        spin.start()
        spins.append(spin)

    with_work = plan_offsets(t, xc, f, campaign.rig, campaign.plan, campaign.controller.clearance_m,
                             supervisor=campaign.supervisor, on_solve=started)
    for spin in spins:
        spin.join()
    alone = plan_offsets(t, xc, f, campaign.rig, campaign.plan, campaign.controller.clearance_m,
                         supervisor=campaign.supervisor)
    assert calls == [threading.get_ident()]
    np.testing.assert_array_equal(with_work.xb, alone.xb)
    assert with_work.balance_bound_m == alone.balance_bound_m
    # no back-off: the target is m*, which only the outward layout holds and the braking room
    # leaves out, so the hard QP is infeasible and the soft one is solved: still one call
    calls.clear()
    soft = plan_offsets(t, xc, f, campaign.rig, dataclasses.replace(campaign.plan, backoff_m=0.0),
                        campaign.controller.clearance_m, supervisor=campaign.supervisor,
                        on_solve=lambda: calls.append(threading.get_ident()))
    assert soft.shortfall_windows and calls == [threading.get_ident()]


def test_plan_problem_is_the_qp_the_plan_solves(campaign) -> None:
    """:func:`plan_problem` (what ``bench/plan_solver.py`` measures) solved by Clarabel gives the
    plan's offsets: its first ``3 nk`` variables are the control points the plan evaluates."""
    from gravcomp.pipeline.plan import _solve, plan_problem

    xc, zc = _crossing(0.3)
    t, _, vel = synthetic(xc, zc)
    b = boundaries(zc, vel[:, :, 2], campaign.rig)
    f = np.column_stack([b.f31, b.f53])
    p = plan_offsets(t, xc, f, campaign.rig, campaign.plan, campaign.controller.clearance_m)
    assert p.rounds == 1        # the first round's rows are the whole QP here
    qp = plan_problem(xc, f, campaign.rig, campaign.plan, campaign.controller.clearance_m)
    assert qp.G.shape[0] == p.rows and qp.n == p.variables
    nk = p.variables // 3
    J, _ = spline_basis(len(t), round(campaign.plan.knot_step_s / campaign.rig.period_s))
    xb = np.asarray(J @ _solve(qp.P, qp.q, qp.G, qp.h).x[:3 * nk].reshape(3, nk).T)
    np.testing.assert_array_equal(xb, p.xb)
