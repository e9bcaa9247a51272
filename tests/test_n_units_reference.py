"""Any number of suspension units reaches the reference: FK of each interface against yourdfpy,
the CSV named by unit id and read back, and the stages written for three units refuse clearly."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from gravcomp.cli import main
from gravcomp.pipeline.campaign import Interface, load_campaign
from gravcomp.pipeline.errors import InputError
from gravcomp.pipeline.reference import build_reference, load_reference, reference_columns
from tests.test_kinematics import POSITION_TOL_M, yourdfpy_interfaces

FIVE = ((1, "link2"), (2, "link3"), (4, "link5"), (6, "link6"), (9, "flange"))
"""Five interfaces on the default arm, by unit id and link (ids need not be consecutive)."""


def five_unit_campaign(campaign_copy: Path) -> Path:
    text = campaign_copy.read_text()
    start = text.index("[[interfaces]]")
    end = text.index("# Arm base pose")
    tables = "".join(f'[[interfaces]]\nunit = {u}\nlink = "{link}"\noffset_m = [0.0, 0.0, 0.1]\n\n' for u, link in FIVE)
    rest = "".join(line + "\n" for line in text[end:].splitlines()
                   if not line.startswith(("q_diag", "r_diag")))   # Table 3's eleven and nine weights: three units'
    campaign_copy.write_text(text[:start] + tables + rest)
    return campaign_copy


def test_five_interfaces_follow_yourdfpy_and_the_csv_round_trips(campaign_copy: Path, tmp_path: Path) -> None:
    campaign = load_campaign(five_unit_campaign(campaign_copy))
    assert campaign.layout.units == (1, 2, 4, 6, 9) and campaign.layout.n_states == 21
    reference = build_reference(campaign).head(400)
    assert reference.position.shape == (400, 5, 3) and reference.u_P.shape == (400, 15)
    assert reference.x_P.shape == (400, 21)
    from gravcomp.pipeline.reference import campaign_model

    model = campaign_model(campaign)
    for k in (0, 150, 399):
        expected = yourdfpy_interfaces(campaign.urdf_path, model.column_names(), reference.q[k], reference.base[k],
                                       campaign.interfaces, mount_y=campaign.mount.y_m)
        np.testing.assert_allclose(reference.position[k], expected, atol=POSITION_TOL_M)
    # the feed-forward: each unit's beam + offset leads its interface by τ, its slider likewise
    lay = reference.layout
    ahead = reference.position + reference.delay_s * reference.velocity
    np.testing.assert_allclose(reference.u_P[:, lay.xa] + reference.u_P[:, lay.xb], ahead[:, :, 0], atol=1e-15)
    np.testing.assert_allclose(reference.u_P[:, lay.za], ahead[:, :, 2], atol=1e-15)


def test_the_command_writes_a_five_unit_reference_and_check_refuses(campaign_copy: Path, tmp_path: Path,
                                                                    capsys) -> None:
    camp = five_unit_campaign(campaign_copy)
    out = tmp_path / "ref.csv"
    assert main(["reference", str(camp), "-o", str(out)]) == 0
    header = out.read_text().splitlines()[0].split(",")
    assert header == reference_columns(7, (1, 2, 4, 6, 9), tensions=True)
    assert "sp9_vz_m_s" in header and "up_xb6_m" in header and "sp3_x_m" not in header
    back = load_reference(out, 0.01)
    assert back.units == (1, 2, 4, 6, 9) and back.position.shape[1:] == (5, 3)
    assert "sp1 x" in capsys.readouterr().out
    assert main(["model", str(camp)]) == 0     # the design review of five units: 5n − 4 states, rank 3n
    printed = capsys.readouterr().out
    assert "units 1, 2, 4, 6, 9: 21 states, 15 inputs" in printed
    assert "extended 15 of 21, original 10 of 10 (states 16-21, s16, s17, s18, s19, s20, s21, are outputs" in printed


def test_a_reference_of_other_units_is_refused_by_the_check(campaign, reference, campaign_copy: Path,
                                                           tmp_path: Path, capsys) -> None:
    camp = five_unit_campaign(campaign_copy)
    out = tmp_path / "ref5.csv"
    assert main(["reference", str(camp), "-o", str(out)]) == 0
    assert main(["check", "--reference", str(out), "--campaign", str(campaign.path), "-o", str(tmp_path / "c")]) == 2
    assert re.search(r"ref5\.csv: header: interfaces of the campaign's units 1, 3, 5, got 1, 2, 4, 6, 9",
                     capsys.readouterr().err)


@pytest.mark.parametrize(("units", "expected"), [((1,), "at least two"), ((1, 1), "distinct"),
                                                  ((0, 1), "positive integer")])
def test_interface_ids_are_checked(campaign_copy: Path, units: tuple[int, ...], expected: str) -> None:
    text = campaign_copy.read_text()
    start, end = text.index("[[interfaces]]"), text.index("# Arm base pose")
    links = ("sp1", "sp3", "sp5")
    tables = "".join(f'[[interfaces]]\nunit = {u}\nlink = "{links[i]}"\n\n' for i, u in enumerate(units))
    campaign_copy.write_text(text[:start] + tables + text[end:])
    with pytest.raises(InputError, match=expected):
        load_campaign(campaign_copy)
    assert Interface(7, "sp1").unit == 7
    with pytest.raises(InputError, match="unit: a positive integer id"):
        Interface(0, "sp1")


def test_the_unit_check_of_three_units_is_todays(campaign, reference) -> None:
    from gravcomp.pipeline.collision import boundaries
    from gravcomp.pipeline.feasibility import check_units, pointwise

    units = check_units(reference, campaign.rig, plan=False)
    b = boundaries(reference.position[:, :, 2], reference.velocity[:, :, 2], campaign.rig)
    np.testing.assert_allclose(units.f_m, np.column_stack([b.f31, b.f53]), rtol=0, atol=1e-15)
    today = pointwise(reference.position[:, :, 0], b, campaign.rig.slider_travel_m)
    np.testing.assert_allclose(units.best_margin_m, today.best_margin_m, rtol=0, atol=1e-12)
    np.testing.assert_allclose(units.zero_offset_margins_m, today.zero_offset_margins_m, rtol=0, atol=1e-12)
    assert units.needs_avoidance and units.min_margin_m == pytest.approx(0.3256, abs=1e-4)   # Table 2: 325.6 mm
    assert units.plan is None and not units.feasible   # no plan asked for: never FEASIBLE without one


def test_the_unit_check_of_five_units_reaches_the_lp(campaign_copy: Path) -> None:
    from gravcomp.pipeline.feasibility import check_units
    from tests.test_units import LP_TOL_M, brute_force_best

    campaign = load_campaign(five_unit_campaign(campaign_copy))
    reference = build_reference(campaign)
    result = check_units(reference, campaign.rig, clearance_m=0.02, plan=False)
    lay, B = campaign.layout, campaign.rig.slider_travel_m
    xc = reference.position[:, :, 0]
    samples = np.linspace(0, reference.samples - 1, 25).astype(int)
    for k in [*samples, int(np.argmin(result.best_margin_m))]:
        assert result.best_margin_m[k] == pytest.approx(brute_force_best(lay, xc[k], result.f_m[k], B), abs=LP_TOL_M)
    # the offsets returned reach that margin, within the travel
    x = result.best_offsets_m
    assert np.abs(x).max() <= B + 1e-12
    reached = lay.margins(xc - x, x, result.f_m).min(axis=1)
    np.testing.assert_allclose(reached, result.best_margin_m, atol=1e-9)
    assert result.min_margin_m == result.best_margin_m.min()


@pytest.mark.slow
def test_the_check_of_five_units_says_where_and_by_how_much(campaign_copy: Path, tmp_path: Path, capsys) -> None:
    import json

    from gravcomp.pipeline.collision import pair_boundaries
    from tests.test_units import LP_TOL_M, brute_force_best

    camp = five_unit_campaign(campaign_copy)
    out = tmp_path / "check"
    assert main(["check", str(camp), "-o", str(out)]) == 1          # five interfaces on this arm: too close
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("NOT FEASIBLE (5 units: 1, 2, 4, 6, 9): worst achievable margin")
    data = json.loads((out / "report.json").read_text())
    assert data["units"] == [1, 2, 4, 6, 9] and not data["feasible"] and data["windows"]
    assert data["margins"] == ["a1", "a2", "a3", "a4", "b1", "b2", "b3", "b4", "b5", "b6"]
    assert {p.name for p in out.iterdir()} == {"report.md", "report.json", "margins.png", "tensions.png",
                                               "joint_moments.png"}
    assert list(data["gravity"]["tension_N"]) == ["1", "2", "4", "6", "9"]   # five cables share the weight
    assert data["gravity"]["residual_share"] < 0.2       # 10.7 % measured: the cables take the most of the weight
    # the reported worst is the LP's at that sample
    campaign = load_campaign(camp)
    reference = build_reference(campaign)
    k = round(data["min_margin_t_s"] / campaign.rig.period_s)
    f = pair_boundaries(reference.position[:, :, 2], reference.velocity[:, :, 2], campaign.rig)
    lp = brute_force_best(campaign.layout, reference.position[k, :, 0], f[k], campaign.rig.slider_travel_m)
    assert data["min_margin_m"] == pytest.approx(lp, abs=LP_TOL_M)
    worst = max(w["shortfall_m"] for w in data["windows"])
    assert worst == pytest.approx(data["clearance_m"] - data["min_margin_m"], abs=1e-9)


def test_a_four_unit_reference_that_needs_avoidance_checks_feasible(campaign) -> None:
    from gravcomp.pipeline.feasibility import check_units
    from gravcomp.pipeline.reference import Reference
    from tests.test_units import _four_unit_pass

    t, xc, zc = _four_unit_pass()
    pos = np.zeros((len(t), 4, 3))
    pos[:, :, 0], pos[:, :, 2] = xc, zc
    vel = np.gradient(pos, 0.01, axis=0)
    ref = Reference(t_s=t, q=np.zeros((len(t), 7)), base=np.zeros((len(t), 3)), position=pos, velocity=vel,
                    period_s=0.01, delay_s=0.01, mode="synthetic", units=(1, 2, 3, 4))
    result = check_units(ref, campaign.rig, campaign.plan, campaign.controller.clearance_m)
    assert result.feasible and result.needs_avoidance and result.zero_offset_windows
    assert result.plan is not None and result.plan.min_margin_m >= campaign.controller.clearance_m
    assert result.min_margin_m - result.plan.min_margin_m <= campaign.plan.backoff_m + 1e-6   # near the bound
