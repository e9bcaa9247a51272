"""The rehearsal for any number of units: the MPC, the baselines, the safety layer and the
supervisor built from the layout, closed-loop on the simulated rig, checked on the plant's true
positions, against the per-sample bound and against LPs written independently."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

import gravcomp
from gravcomp.cli import main
from gravcomp.mpc.controller import MPCController
from gravcomp.mpc.interface import StepInfo
from gravcomp.mpc.safety import SafetyLayer
from gravcomp.mpc.supervisor import Supervisor
from gravcomp.pipeline.axes import THREE_UNITS, UnitLayout
from gravcomp.pipeline.campaign import load_campaign
from gravcomp.pipeline.errors import InputError
from gravcomp.pipeline.feasibility import check_units
from gravcomp.pipeline.reference import Reference
from tests.conftest import REPO
from tests.test_units import _four_unit_pass

FOUR_POINT = REPO / "examples" / "four_point" / "campaign.toml"

PLAN_TOL_M = 1e-6
"""The MPC holds the plan's margins less ``plan_backoff_m`` within this [m] (the QP's tolerance)."""


@pytest.fixture(scope="module")
def four() -> gravcomp.Campaign:
    return load_campaign(FOUR_POINT)


@pytest.fixture(scope="module")
def passing(four) -> Reference:
    """Four units on level sliders; unit 2 drifts toward unit 1 and back (zero offsets collide)."""
    t, xc, zc = _four_unit_pass()
    pos = np.zeros((len(t), 4, 3))
    pos[:, :, 0], pos[:, :, 2] = xc, zc
    return Reference(t_s=t, q=np.zeros((len(t), 7)), base=np.zeros((len(t), 3)), position=pos,
                     velocity=np.gradient(pos, 0.01, axis=0), period_s=0.01, delay_s=0.01, mode="synthetic",
                     units=(1, 2, 3, 4))


@pytest.fixture(scope="module")
def check(four, passing):
    return check_units(passing, four.rig, four.plan, four.controller.clearance_m)


def test_the_plan_is_a_trajectory_of_the_four_unit_model(four, passing, check) -> None:
    """Model identity: along the plan's offsets and its own balance, ``E + F = 0``, so the MPC's
    reference disturbance vanishes (as for three units, model notes)."""
    ctl = MPCController(four, passing.with_offsets(check.plan.xb, check.plan.xb_rate))
    assert ctl.d.shape[1] == 16 and ctl.A.shape[1] == 4 * ctl.N       # 5n − 4 states; the offsets only
    assert np.abs(ctl.d).max() < 1e-9
    # the state from positions on the plan: its balance states are the plan's
    k = 600
    lay = passing.layout
    p = np.zeros(12)
    p[lay.xb] = check.plan.xb[k]
    p[lay.xa] = passing.position[k, :, 0] - check.plan.xb[k]
    np.testing.assert_allclose(ctl.state(p, k), ctl.x_P[k], atol=1e-12)


def test_the_mpc_rehearses_four_units_without_a_collision_near_the_bound(four, passing, check) -> None:
    result = gravcomp.rehearse(four, ["mpc"], reference=passing, feasibility=check)
    run = result.runs["mpc"]
    log = run.log
    assert run.metrics.protective_stop is None and log.controlled == len(passing.t_s)
    # the true positions' margins, from their definitions
    true = log.layout.margins(log.position[:, log.layout.xa], log.position[:, log.layout.xb], check.f_m)
    np.testing.assert_allclose(true, log.margins, atol=1e-12)
    assert true.min() > 0 and run.metrics.negative_margin_samples == 0
    # the plan's margins, less the back-off, are held; the per-sample bound is never beaten
    held = true.min(axis=1)
    assert held.min() >= check.plan.min_margin_m - four.controller.plan_backoff_m - PLAN_TOL_M
    assert np.all(held <= check.best_margin_m + 1e-9)
    assert max(v.max for v in run.metrics.tracking_error_mm.values()) < 0.1
    assert set(run.metrics.min_margin_mm) == {"a1", "a2", "a3", "b1", "b2", "b3", "b4"}
    assert set(run.metrics.states_mm) == {f"s{j}" for j in range(9, 17)}


def test_the_baselines_run_four_units_through_without_a_collision_or_a_stop(four, passing, check) -> None:
    result = gravcomp.rehearse(four, ["pid", "reactive", "spread"], reference=passing, feasibility=check)
    for name, run in result.runs.items():      # through the whole pass, on the true positions
        assert run.log.margins.min() >= 0.0 and run.metrics.negative_margin_samples == 0, name
        assert run.metrics.protective_stop is None and run.log.controlled == len(passing.t_s), name
        assert max(v.max for v in run.metrics.tracking_error_mm.values()) <= 0.01, name
        assert min(run.metrics.min_margin_mm.values()) <= 1e3 * check.best_margin_m.min() + 1e-6, name   # the bound


def _constant_layout_lp(lay: UnitLayout, xc: np.ndarray, f: np.ndarray, travel_m: float) -> float:
    """``max t`` over constant offsets with every margin ≥ t at every sample: an LP over [xb, t]
    with the margins written from their definitions (xa = xc − xb), every sample's rows stacked."""
    n = lay.n_units
    rows, rhs = [], []
    for k in range(len(xc)):
        d = np.diff(xc[k]) - f[k]
        for j in range(n - 1):                  # t ≤ d_j + xb_j − xb_{j+1}
            r = np.zeros(n + 1)
            r[j], r[j + 1], r[n] = -1.0, 1.0, 1.0
            rows.append(r)
            rhs.append(d[j])
        for i in range(1, n - 1):               # t ≤ d_{i−1} + xb_{i−1};  t ≤ d_i − xb_{i+1}
            r = np.zeros(n + 1)
            r[i - 1], r[n] = -1.0, 1.0
            rows.append(r)
            rhs.append(d[i - 1])
            r = np.zeros(n + 1)
            r[i + 1], r[n] = 1.0, 1.0
            rows.append(r)
            rhs.append(d[i])
    res = linprog(c=np.r_[np.zeros(n), -1.0], A_ub=np.array(rows), b_ub=np.array(rhs),
                  bounds=[(-travel_m, travel_m)] * n + [(None, None)], method="highs")
    assert res.status == 0
    return float(res.x[n])


def test_the_spread_layout_of_four_units_is_the_best_constant_one(four, passing) -> None:
    from gravcomp.mpc.spread import SpreadController

    ctl = SpreadController(four, passing)
    held = ctl.layout()
    lay = passing.layout
    xc = passing.position[:, :, 0]
    f = ctl.safety.f[: len(xc)]
    worst = lay.margins(xc - held, np.broadcast_to(held, xc.shape), f).min()
    every = slice(None, None, 20)
    assert worst == pytest.approx(_constant_layout_lp(lay, xc[every], f[every], four.rig.slider_travel_m), abs=1e-6)


def test_the_supervisor_matrix_is_the_margins_for_five_units(four) -> None:
    lay = UnitLayout((1, 2, 4, 6, 9))
    rng = np.random.default_rng(3)
    f = rng.uniform(0.2, 1.0, (4, 4))
    sup = Supervisor(four.rig, four.supervisor, f, np.zeros(15), layout=lay)
    for k in range(4):
        y = rng.normal(0.0, 2.0, 15)
        np.testing.assert_allclose(sup.M @ y - sup.f[k], lay.margins(y[lay.xa], y[lay.xb], f[k]), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(3, 6), seed=st.integers(0, 2**31))
def test_the_safety_layer_keeps_global_x_and_says_when_it_cannot(four, n: int, seed: int) -> None:
    lay = UnitLayout(tuple(range(1, n + 1)))
    rng = np.random.default_rng(seed)
    f = np.full((5, n - 1), four.rig.collision_distance_m)
    layer = SafetyLayer(four.rig, f, four.rig.delay_steps, layout=lay)
    X = np.cumsum(rng.uniform(0.3, 2.5, n))
    command = np.zeros(lay.n_axes)
    command[lay.xb] = rng.uniform(-1, 1, n) * four.rig.slider_travel_m
    command[lay.xa] = X - command[lay.xb]
    rec = StepInfo()
    out = layer.correct(command, 0, command.copy(), np.zeros(lay.n_axes), rec)
    np.testing.assert_allclose(out[lay.xa] + out[lay.xb], X, atol=1e-12)      # tracking untouched
    margins = lay.margins(out[lay.xa], out[lay.xb], f[0])
    assert rec.unsafe == bool(margins.min() < 0.0)
    if not rec.corrected:
        np.testing.assert_array_equal(out, command)
        assert margins.min() >= 0.0


def test_weights_by_kind_and_one_by_one(four) -> None:
    three = gravcomp.load_campaign()
    q = three.controller.state_weights(THREE_UNITS)
    np.testing.assert_array_equal(q, (0.1,) * 6 + (0.01,) * 3 + (0.1,) * 2)
    np.testing.assert_array_equal(three.controller.input_weights(THREE_UNITS), (10.0, 1.0, 10.0) * 3)
    lay = four.layout
    assert four.controller.state_weights(lay).shape == (16,) and four.controller.input_weights(lay).shape == (12,)
    with pytest.raises(InputError, match=r"controller\.q_diag: 16 weights for units 1, 2, 3, 4"):
        dataclasses.replace(four, controller=dataclasses.replace(four.controller, q_diag=(0.1,) * 11))


def test_the_wrong_number_of_weights_in_a_file_names_the_key(tmp_path: Path, capsys) -> None:
    text = FOUR_POINT.read_text().replace("q_position = 0.1", "q_diag = [0.1, 0.1]")
    camp = tmp_path / "campaign.toml"
    camp.write_text(text.replace('"../../urdf/', f'"{REPO}/urdf/').replace('"../table2/', f'"{REPO}/examples/table2/'))
    assert main(["rehearse", str(camp), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "controller.q_diag" in err[0] and "16 finite numbers" in err[0]
    assert not (tmp_path / "out").exists()


def test_faults_on_four_units_by_axis_name_never_collide(four, passing, check) -> None:
    stuck = dataclasses.replace(gravcomp.parse_fault("stuck-axis@3:5"), axis="xb2")
    result = gravcomp.rehearse(four, ["mpc", "pid"], faults=[stuck, "dropout@6:6.2", "reference-jump@8:8.5"],
                               reference=passing, feasibility=check)
    for name, run in result.runs.items():
        assert run.log.margins.min() >= 0.0, name                 # ridden out or stopped in time
        figures = {f.name: f for f in run.metrics.faults}
        assert figures["stuck-axis"].axis == "xb2" and "xb2 stopped following" in figures["stuck-axis"].what_happened
        assert "unit 2's reference stepped" in figures["reference-jump"].what_happened


def test_a_fault_on_an_axis_the_units_lack_is_refused(four, passing, check) -> None:
    with pytest.raises(InputError, match=r"xb5"):
        gravcomp.rehearse(four, ["mpc"], faults=[dataclasses.replace(gravcomp.parse_fault("stuck-axis@1:2"),
                                                                     axis="xb5")], reference=passing, feasibility=check)


@pytest.mark.slow
def test_the_four_point_example_checks_and_rehearses_end_to_end(tmp_path: Path, capsys) -> None:
    """FEASIBLE with ≥ 100 mm while needing avoidance; the MPC through the whole campaign (the
    baselines' four-unit runs are the synthetic pass's, above, and five_point's)."""
    out = tmp_path / "out"
    code = main(["rehearse", str(FOUR_POINT), "-o", str(out), "--controllers", "mpc"])
    printed = capsys.readouterr().out
    assert code == 0, printed
    header = (out / "mpc" / "log.csv").read_text().splitlines()[0].split(",")
    assert "pos_xa4_m" in header and "b4_m" in header and "s16_m" in header and "s17_m" not in header
    import json

    metrics = json.loads((out / "mpc" / "metrics.json").read_text())
    check = json.loads((out / "check" / "report.json").read_text())
    assert check["feasible"] and check["needs_avoidance"] and check["units"] == [1, 2, 3, 4]
    assert check["min_margin_m"] >= 0.1 and check["plan"]["min_margin_m"] >= 0.1   # the 100 mm
    assert check["plan"]["min_margin_m"] <= check["min_margin_m"] + 1e-9           # never above the bound
    assert metrics["negative_margin_samples"] == 0 and metrics["protective_stop"] is None
    assert min(metrics["min_margin_mm"].values()) >= 1e3 * (check["plan"]["min_margin_m"] - 0.005) - 1e-3
    assert min(metrics["min_margin_mm"].values()) <= 1e3 * check["min_margin_m"] + 1e-6


FIVE_POINT = REPO / "examples" / "five_point" / "campaign.toml"


@pytest.mark.slow
def test_the_five_point_example_checks_and_rehearses_to_the_default_standard(tmp_path: Path, capsys) -> None:
    """FEASIBLE with ≥ 100 mm while needing avoidance; every controller through the whole campaign
    with no negative margin and no protective stop; the MPC within the plan's back-off of the
    per-sample bound and tracking ≤ 0.01 mm with the default plant."""
    import json

    out = tmp_path / "out"
    assert main(["rehearse", str(FIVE_POINT), "-o", str(out)]) == 0, capsys.readouterr().out
    check = json.loads((out / "check" / "report.json").read_text())
    assert check["collision_feasible"] and check["needs_avoidance"] and check["units"] == [1, 2, 3, 4, 5]
    # the moments do not fix five cables on this arm; the tie-broken plan keeps within its limits
    # (tests/test_tension.py::test_five_cables_whose_moments_do_not_fix_them_are_planned_smoothly)
    assert check["feasible"] and check["gravity"]["windows"] == []
    assert check["min_margin_m"] >= 0.1 and check["plan"]["min_margin_m"] >= 0.1
    campaign = load_campaign(FIVE_POINT)
    for name in ("mpc", "pid", "reactive", "spread"):
        metrics = json.loads((out / name / "metrics.json").read_text())
        assert metrics["negative_margin_samples"] == 0 and metrics["protective_stop"] is None, name
        assert min(metrics["min_margin_mm"].values()) <= 1e3 * check["min_margin_m"] + 1e-6, name   # the bound
    mpc = json.loads((out / "mpc" / "metrics.json").read_text())
    assert max(v["max"] for v in mpc["tracking_error_mm"].values()) <= 0.01
    held = min(mpc["min_margin_mm"].values())
    assert held >= 1e3 * (check["plan"]["min_margin_m"] - campaign.controller.plan_backoff_m) - 1e-3
    header = (out / "mpc" / "log.csv").read_text().splitlines()[0].split(",")
    assert header[-3:] == ["path", "status", "step_ms"] and "b6_m" in header and "s21_m" in header


def _margin_rows(n: int, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``margins = A xb + b`` with the units' global x fixed, from the definitions (gaps d)."""
    rows, const = [], []
    for j in range(n - 1):                       # a_j = d_j + x_j − x_{j+1}
        r = np.zeros(n)
        r[j], r[j + 1] = 1.0, -1.0
        rows.append(r)
        const.append(d[j])
    for i in range(1, n - 1):                    # left_i = d_{i−1} + x_{i−1};  right_i = d_i − x_{i+1}
        r = np.zeros(n)
        r[i - 1] = 1.0
        rows.append(r)
        const.append(d[i - 1])
        r = np.zeros(n)
        r[i + 1] = -1.0
        rows.append(r)
        const.append(d[i])
    return np.array(rows), np.array(const)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(4, 6), seed=st.integers(0, 2**31))
def test_the_envelope_is_the_least_and_largest_solution_an_lp_finds(n: int, seed: int) -> None:
    from gravcomp.mpc.safety import BEST_BACKOFF_M, OffsetEnvelope

    rng = np.random.default_rng(seed)
    lay = UnitLayout(tuple(range(1, n + 1)))
    B = float(rng.uniform(0.5, 1.5))
    d = rng.uniform(-0.5, 1.5, n - 1)
    xc = np.concatenate([[0.0], np.cumsum(d)])[None, :]
    f = np.zeros((1, n - 1))
    clearance = float(rng.uniform(0.0, 0.3))
    env = OffsetEnvelope(lay, xc, f, np.zeros((1, n - 1)), clearance, B, np.zeros(1))
    c = min(clearance, float(lay.best_margin(xc, f, B)[0]) - BEST_BACKOFF_M)
    A, b = _margin_rows(n, d)
    for k in range(n):                            # each offset's least and largest value, by LP
        for sign, got in ((1.0, env.least(0)), (-1.0, env.largest(0))):
            cost = np.zeros(n)
            cost[k] = sign
            res = linprog(cost, A_ub=-A, b_ub=b - c, bounds=[(-B, B)] * n, method="highs")
            assert res.status == 0
            assert got[k] == pytest.approx(res.x[k], abs=1e-7)
    for _ in range(5):                            # the target meets every constraint, whatever is wanted
        x = env.target(0, rng.uniform(-2 * B, 2 * B, n))
        assert np.all(A @ x + b >= c - 1e-9) and np.all(np.abs(x) <= B + 1e-12)


def test_the_placement_of_five_units_agrees_with_the_full_check(tmp_path: Path, capsys) -> None:
    """``place`` on five units: the candidate at the campaign's own mount has the worst achievable
    margin the check computes from the full kinematics; the placed campaign loads and checks."""
    from gravcomp.pipeline.placement import search_placement
    from gravcomp.pipeline.reference import build_reference

    campaign = load_campaign(FIVE_POINT)
    search = search_placement(campaign, yaw_steps=36, grid=1, span_m=0.0)
    at_mount = [c for c in search.candidates if abs(c.yaw_rad - campaign.mount.yaw_rad) < 1e-9]
    assert len(at_mount) == 1                           # 20° is on the 10° grid
    full = check_units(build_reference(campaign), campaign.rig, plan=False)
    assert at_mount[0].min_margin_m == pytest.approx(full.min_margin_m, abs=1e-9)
    assert search.best.min_margin_m >= at_mount[0].min_margin_m
    out = tmp_path / "placed.toml"
    assert main(["place", str(FIVE_POINT), "--yaw-steps", "12", "--grid", "1", "--write", str(out)]) == 0
    assert load_campaign(out).layout.units == (1, 2, 3, 4, 5)


def test_two_units_rehearse_and_write_every_output(four, tmp_path: Path) -> None:
    """Two units: no inner unit, no balance state; the run, its files and the comparison still come out."""
    two = dataclasses.replace(four, interfaces=(four.interfaces[0], dataclasses.replace(four.interfaces[3], unit=2)))
    t = np.arange(601) * 0.01
    pos = np.zeros((len(t), 2, 3))
    pos[:, 1, 0] = 1.2 - 0.5 * np.sin(np.pi * t / t[-1]) ** 2      # unit 2 closes on unit 1 and backs off
    ref = Reference(t_s=t, q=np.zeros((len(t), 7)), base=np.zeros((len(t), 3)), position=pos,
                    velocity=np.gradient(pos, 0.01, axis=0), period_s=0.01, delay_s=0.01, mode="synthetic",
                    units=(1, 2))
    result = gravcomp.rehearse(two, ["mpc", "pid"], reference=ref)
    for run in result.runs.values():
        assert run.log.margins.shape[1] == 1 and run.log.margins.min() >= 0.0 and not run.metrics.balance_mm
    result.write(tmp_path / "out")
    header = (tmp_path / "out" / "mpc" / "log.csv").read_text().splitlines()[0]
    assert header.endswith("s5_m,s6_m,a1_m,path,status,step_ms")


def test_a_command_the_safety_layer_passes_is_within_every_bound_and_safe_now(four, passing) -> None:
    from gravcomp.mpc.pid import PIDController

    layer = PIDController(four, passing).safety
    assert layer.envelope is not None
    rng = np.random.default_rng(5)
    lay = passing.layout
    for k in rng.integers(0, len(passing.t_s) - 1, 40):
        X = passing.position[k + layer.delay_steps, :, 0]
        command = np.zeros(lay.n_axes)
        command[lay.xb] = rng.uniform(-1, 1, 4) * four.rig.slider_travel_m
        command[lay.xa] = X - command[lay.xb]
        rec = StepInfo()
        out = layer.correct(command, int(k), command.copy(), np.zeros(lay.n_axes), rec)
        low, high = layer.bounds(int(k))
        if not rec.corrected:                        # passed as it was: within every unit's bounds, safe now
            assert np.all(out[lay.xb] >= low - 1e-12) and np.all(out[lay.xb] <= high + 1e-12)
            f = layer.f[layer.effective(int(k))]
            assert lay.margins(out[lay.xa], out[lay.xb], f).min() >= 0.0
        else:
            now = layer.f[layer.effective(int(k))]
            assert rec.unsafe == bool(lay.margins(out[lay.xa], out[lay.xb], now).min() < 0)
