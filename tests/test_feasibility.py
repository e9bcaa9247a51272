"""Feasibility: known answers on hand-built references, the closed form against an LP, the
offset schedule against every constraint, the default campaign, and ``gravcomp check``/``place``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gravcomp.cli import main
from gravcomp.pipeline.campaign import load_campaign
from gravcomp.pipeline.collision import boundary, closing_speed, k_factor
from gravcomp.pipeline.feasibility import SCHEDULE_CLEARANCE_M, best_margin_lp, check_feasibility, pointwise
from gravcomp.pipeline.placement import search_placement
from gravcomp.pipeline.reference import Reference, reference_meta, write_reference
from gravcomp.pipeline.timing import sample_times

EXACT_M = 1e-12
"""Closed-form identities hold to rounding [m]."""

LP_TOL_M = 1e-7
"""Clarabel's LP optimum against the closed form [m]."""

ROW_TOL = 1e-12
"""Allowance on a rate or travel row for rounding in re-computing it [m]."""


def synthetic(xc: np.ndarray, zc: np.ndarray, period: float = 0.01) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, position, velocity) of a hand-built reference; units' x (N, 3) and z (N, 3)."""
    n = len(xc)
    t = np.arange(n) * period
    pos = np.zeros((n, 3, 3))
    pos[:, :, 0], pos[:, :, 2] = xc, zc
    vel = np.gradient(pos, period, axis=0)
    return t, pos, vel


def test_static_sliders_level_and_g_apart_have_zero_margin(campaign) -> None:
    rig = campaign.rig
    g = rig.collision_distance_m
    n = 50
    xc = np.tile([0.0, g, 2 * g], (n, 1))
    zc = np.zeros((n, 3))
    result = check_feasibility(*synthetic(xc, zc), rig)
    assert np.all(np.abs(result.bounds.f31 - g) <= EXACT_M)  # level: f = G whatever k is
    np.testing.assert_allclose(result.point.zero_offset_margins_m, 0.0, atol=EXACT_M)
    np.testing.assert_allclose(result.point.best_margin_m, rig.slider_travel_m, atol=EXACT_M)
    assert result.feasible


def test_closing_at_the_avoidance_speed_gives_k_one(campaign) -> None:
    rig = campaign.rig
    v = rig.avoid_speed_max_m_s
    # z31 = +0.4 m shrinking at v, and −0.4 m growing toward zero at v: both approach
    assert closing_speed(np.array([0.4, -0.4]), np.array([-v, v])) == pytest.approx([v, v])
    assert k_factor(np.array([v]), rig)[0] == 1.0
    assert k_factor(np.array([2 * v]), rig)[0] == 1.0  # faster never widens f beyond k = 1
    assert k_factor(np.array([v / 2]), rig)[0] == pytest.approx(2.0)
    # still or separating: the clamp gives k = v_x,max / v_close,min
    assert k_factor(np.array([0.0, -v]), rig) == pytest.approx([v / rig.close_speed_min_m_s] * 2)
    g, beta = rig.collision_distance_m, rig.shape_factor
    assert boundary(np.array([0.3]), np.array([1.0]), rig)[0] == pytest.approx(g * math.exp(-beta * 0.09 / g**2))


RAMP_S = 8.0
"""Duration of each crossing move: slow enough for every axis limit of the default rig [s]."""


def _crossing(depth_m: float, n: int = 1900) -> tuple[np.ndarray, np.ndarray]:
    """From t = 1 s, unit 3 moves (quintic, RAMP_S) from 1 m right of unit 1 to `depth_m` left of it,
    holds 1 s and returns; the sliders stay 3 m apart in z (f ≈ 0)."""
    t = np.arange(n) * 0.01
    u = np.clip((t - 1.0) / RAMP_S, 0.0, 1.0)
    down = u**3 * (10 - 15 * u + 6 * u**2)
    w = np.clip((t - 2.0 - RAMP_S) / RAMP_S, 0.0, 1.0)
    up = w**3 * (10 - 15 * w + 6 * w**2)
    x3 = 1.0 - (1.0 + depth_m) * (down - up)
    xc = np.column_stack([np.zeros(n), x3, np.full(n, 5.0)])
    zc = np.column_stack([np.zeros(n), np.full(n, 3.0), np.zeros(n)])
    return xc, zc


@pytest.mark.parametrize("extra_mm", [-1.0, 1.0])
def test_crossing_with_large_z_separation_is_allowed_up_to_the_slider_travel(campaign, extra_mm: float) -> None:
    rig = campaign.rig
    depth = rig.slider_travel_m + extra_mm * 1e-3
    result = check_feasibility(*synthetic(*_crossing(depth)), rig)
    assert result.min_margin_m == pytest.approx(-extra_mm * 1e-3, abs=1e-6)
    assert result.feasible is (extra_mm < 0)
    if result.feasible:
        assert result.schedule.found and result.schedule_min_margin_m >= 0
        # the plan keeps unit 1's winch out of the way by at least the depth, within the travel
        assert depth - 1e-5 <= result.travel_used_m["xb1"] <= rig.slider_travel_m + 1e-9


def test_a_reference_that_must_fail_fails_in_the_right_window(campaign) -> None:
    rig = campaign.rig
    result = check_feasibility(*synthetic(*_crossing(0.9)), rig)
    assert not result.feasible
    closed = [w for w in result.windows if w.constraint == "a1/b1"]
    assert len(closed) == 1
    w = closed[0]
    # x3 < −0.7 m where the quintic is past s = 1.7/1.9, u ≈ 0.75: t ∈ [7.0, 13.0] s
    u = 0.7484  # root of 10u³ − 15u⁴ + 6u⁵ = 1.7/1.9
    assert w.start_s == pytest.approx(1.0 + u * RAMP_S, abs=0.05)
    assert w.end_s == pytest.approx(2.0 + (2 - u) * RAMP_S, abs=0.05)
    assert w.shortfall_m == pytest.approx(0.9 - rig.slider_travel_m, abs=1e-6)
    assert not [w for w in result.windows if w.constraint.startswith("a2")]
    # the elastic schedule needs slack on b1 (unit 3 against beam 1) in the same window
    slack = [s for s in result.schedule.windows if s.constraint in ("a1", "b1")]
    assert slack and all(w.start_s - 1.0 <= s.start_s and s.end_s <= w.end_s + 1.0 for s in slack)
    assert max(s.shortfall_m for s in slack) == pytest.approx(0.2, abs=1e-3)


def test_unbalanceable_window_is_reported(campaign) -> None:
    rig = campaign.rig
    n = 300
    # units 1 and 3 level and 1.2 m apart (d31 = 0.2), unit 5 far right (d53 = 2): deficit 0.4 m
    xc = np.tile([0.0, 1.2, 3.2], (n, 1))
    zc = np.tile([0.0, 0.0, 5.0], (n, 1))
    result = check_feasibility(*synthetic(xc, zc), rig)
    assert result.feasible
    assert result.point.balance_deficit_m.max() == pytest.approx(abs(2.0 - 0.2) - 2 * rig.slider_travel_m, abs=1e-6)
    assert len(result.balance_windows) == 1 and result.balance_windows[0].constraint == "balance"


@settings(max_examples=60, deadline=None)
@given(xc=st.lists(st.floats(-3, 3), min_size=3, max_size=3), f31=st.floats(0, 1), f53=st.floats(0, 1),
       travel=st.floats(0.05, 1.0))
def test_closed_form_equals_the_lp(campaign, xc: list[float], f31: float, f53: float, travel: float) -> None:
    from gravcomp.pipeline.collision import Boundaries

    x = np.array([xc])
    bounds = Boundaries(*(np.zeros(1),) * 6, f31=np.array([f31]), f53=np.array([f53]))
    closed = pointwise(x, bounds, travel).best_margin_m[0]
    lp, xb = best_margin_lp(x[0], f31, f53, travel)
    assert closed == pytest.approx(lp, abs=LP_TOL_M)
    assert np.all(np.abs(xb) <= travel + LP_TOL_M)


# --------------------------------------------------------------------------- the default campaign


@pytest.fixture(scope="module")
def default_check(reference, campaign):
    return check_feasibility(reference.t_s, reference.position, reference.velocity, campaign.rig)


def test_default_campaign_passes_with_margin_and_needs_avoidance(default_check) -> None:
    r = default_check
    assert r.feasible and r.schedule.found
    assert r.min_margin_m >= 0.15
    assert r.zero_offset_windows  # zero offsets would collide: avoidance is really needed
    assert np.any(r.xc[:, 0] > r.xc[:, 1]) and np.any(r.xc[:, 1] > r.xc[:, 2])  # units cross in x


def test_schedule_keeps_every_constraint_at_every_sample(default_check, campaign) -> None:
    rig = campaign.rig
    s = default_check.schedule
    T = rig.period_s
    assert s.margins.min() >= SCHEDULE_CLEARANCE_M * (1 - 1e-3)
    for name, axis, lim in (("xb", s.xb, rig.winch), ("xa", s.xa, rig.beam)):
        assert np.all(axis >= lim.travel_min_m - ROW_TOL) and np.all(axis <= lim.travel_max_m + ROW_TOL), name
        assert np.abs(np.diff(axis, axis=0)).max() <= lim.speed_max_m_s * T + ROW_TOL, name
        assert np.abs(np.diff(axis, 2, axis=0)).max() <= lim.accel_max_m_s2 * T * T + ROW_TOL, name
    # the margins of the schedule are the margins of its beams and offsets, recomputed here
    f31, f53 = default_check.bounds.f31, default_check.bounds.f53
    a1 = s.xa[:, 1] - s.xa[:, 0] - f31
    b2 = s.xa[:, 2] - s.xa[:, 1] - s.xb[:, 1] - f53
    np.testing.assert_allclose(s.margins[:, 0], a1, atol=EXACT_M)
    np.testing.assert_allclose(s.margins[:, 3], b2, atol=EXACT_M)
    np.testing.assert_allclose(s.xa + s.xb, default_check.xc, atol=EXACT_M)


def test_placement_agrees_with_the_full_kinematics(campaign, default_check) -> None:
    search = search_placement(campaign, yaw_steps=36, grid=1, span_m=0.0)
    at_mount = [c for c in search.candidates if abs(c.yaw_rad - campaign.mount.yaw_rad) < 1e-9]
    assert len(at_mount) == 1  # 20° is on the 10° grid
    assert at_mount[0].min_margin_m == pytest.approx(default_check.min_margin_m, abs=1e-9)
    assert search.best.min_margin_m >= at_mount[0].min_margin_m


# --------------------------------------------------------------------------- CLI


def test_check_cli_on_the_default_campaign(tmp_path: Path, capsys) -> None:
    out = tmp_path / "check"
    assert main(["check", "-o", str(out)]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("FEASIBLE")
    data = json.loads((out / "report.json").read_text())
    assert data["feasible"] is True and data["windows"] == []
    assert data["min_margin_m"] >= 0.15 and data["min_margin_constraint"] in ("a1/b1", "a2/b2")
    assert set(data["peak_speed_m_s"]) == {f"{a}{u}" for a in ("xa", "za", "xb") for u in (1, 3, 5)}
    assert (out / "report.md").read_text().splitlines()[0] == first
    for png in ("margins.png", "topview.png", "boundaries.png", "schedule.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_check_cli_on_a_failing_reference_file(tmp_path: Path, capsys, campaign) -> None:
    t, pos, vel = synthetic(*_crossing(0.9))
    ref = Reference(t_s=t, q=np.zeros((len(t), 7)), base=np.zeros((len(t), 3)), position=pos, velocity=vel,
                    period_s=0.01, delay_s=0.01, mode="synthetic")
    path = tmp_path / "crossing.csv"
    write_reference(ref, path, reference_meta(ref, campaign))
    out = tmp_path / "check"
    code = main(["check", "--reference", str(path), "--campaign", str(campaign.path), "-o", str(out)])
    assert code == 1
    assert capsys.readouterr().out.startswith("NOT FEASIBLE")
    data = json.loads((out / "report.json").read_text())
    assert data["feasible"] is False and data["reference_sha256"]
    w = next(w for w in data["windows"] if w["constraint"] == "a1/b1")
    # the shortfall is measured against the controller's clearance, which FEASIBLE asks for
    assert w["shortfall_m"] == pytest.approx(0.2 + campaign.controller.clearance_m, abs=1e-6)
    assert w["start_s"] <= 9.0 <= 10.0 <= w["end_s"] and data["clearance_m"] == campaign.controller.clearance_m


def test_check_cli_reference_needs_its_campaign(tmp_path: Path, capsys) -> None:
    assert main(["check", "--reference", str(tmp_path / "r.csv"), "-o", str(tmp_path / "o")]) == 2
    assert "--campaign" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_place_cli_writes_a_campaign_that_checks(tmp_path: Path, capsys) -> None:
    out = tmp_path / "placed" / "campaign.toml"
    assert main(["place", "--yaw-steps", "36", "--grid", "3", "--write", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "324 mount poses" in printed and "current mount" in printed
    placed = load_campaign(out)
    assert placed.urdf_path.is_file() and placed.keyframes_path.is_file()
    assert main(["check", str(out), "-o", str(tmp_path / "check")]) == 0


def test_place_says_when_no_mount_searched_is_feasible(tmp_path: Path, capsys) -> None:
    """Two yaws (0° and 180°) at the campaign's x and z: the best worst margin is −12.2 mm, so
    ``place`` says NOT FEASIBLE, exits 1 and writes nothing."""
    out = tmp_path / "placed.toml"
    assert main(["place", "--yaw-steps", "2", "--grid", "1", "--write", str(out)]) == 1
    printed = capsys.readouterr().out.strip().splitlines()
    assert printed[-1] == ("NOT FEASIBLE at every mount searched: the best worst margin is -12.2 mm (yaw 0.0 deg); "
                           "search more yaws (--yaw-steps), a wider span (--span-m), or other interfaces; nothing "
                           "written")
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_sample_times_cover_the_duration() -> None:
    assert sample_times(1.0, 0.01).size == 101
    assert sample_times(1.005, 0.01)[-1] == pytest.approx(1.01)


def test_work_beside_the_check_runs_once_and_changes_nothing(campaign, reference,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """``check_campaign(..., beside=...)`` (``gravcomp check`` draws figures there) runs each
    item once, with the tension plan, in another thread, while the plan's QP solves (after it on a campaign longer than
    BESIDE_MAX_SAMPLES); the check is the one without it, to the bit, tension plan included; an
    item that raises is raised by the check."""
    import threading

    import gravcomp.pipeline.plan as plan
    from gravcomp.pipeline.feasibility import check_campaign

    alone = check_campaign(campaign, reference)
    for most in (plan.BESIDE_MAX_SAMPLES, 0):
        monkeypatch.setattr(plan, "BESIDE_MAX_SAMPLES", most)
        ran: list[int] = []
        given: list[object] = []

        def work(gravity: object, ran: list[int] = ran, given: list[object] = given) -> None:
            ran.append(threading.get_ident())
            given.append(gravity)

        with_work = check_campaign(campaign, reference, beside=(work,))
        assert len(ran) == 1 and ran[0] != threading.get_ident()
        assert given == [with_work.gravity]          # called with the check's own tension plan
        np.testing.assert_array_equal(with_work.plan.xb, alone.plan.xb)
        np.testing.assert_array_equal(with_work.gravity.tension_N, alone.gravity.tension_N)
        assert with_work.plan.balance_bound_m == alone.plan.balance_bound_m

    def fails(gravity: object) -> None:
        raise RuntimeError("beside")

    with pytest.raises(RuntimeError, match="beside"):
        check_campaign(campaign, reference, beside=(fails,))
