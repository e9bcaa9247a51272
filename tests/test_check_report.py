"""The check's report.md as a new user reads it: each window once, in one unit each, a peak beyond
its limit flagged, and what to try when the campaign is NOT FEASIBLE; and a reference shorter than
the constraint generation's window (it crashed the check)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gravcomp.cli import main
from gravcomp.pipeline.feasibility import Window
from gravcomp.pipeline.feasibility_report import _over, _window_rows, merged_windows
from gravcomp.pipeline.plan import within
from gravcomp.pipeline.reference import Reference, reference_meta, write_reference


def test_a_margin_window_inside_its_pairs_is_listed_once() -> None:
    """By hand: b2 over 15.86–16.34 s inside a2/b2 over 15.82–16.34 s is one event (the union, the
    larger shortfall); b1 elsewhere, and a speed window, stay; two a2/b2 windows the merge makes
    overlap are joined."""
    windows = [Window(15.82, 16.34, "a2/b2", 0.1321, 0.1321, "m"), Window(15.86, 16.40, "b2", 0.1121, 0.1121, "m"),
               Window(18.15, 18.81, "b1", 0.2, 0.2, "m"), Window(20.0, 21.0, "za3_speed", 0.003, 0.3, "m/s"),
               Window(30.0, 40.0, "a2/b2", 0.2, 0.2, "m"), Window(38.0, 45.0, "b2", 0.25, 0.25, "m"),
               Window(44.0, 50.0, "a2/b2", 0.1, 0.1, "m")]
    assert merged_windows(windows) == [
        Window(15.82, 16.40, "a2/b2", 0.1321, 0.1321, "m"), Window(18.15, 18.81, "b1", 0.2, 0.2, "m"),
        Window(20.0, 21.0, "za3_speed", 0.003, 0.3, "m/s"), Window(30.0, 50.0, "a2/b2", 0.25, 0.25, "m")]
    assert _window_rows(windows) == [
        "| from [s] | to [s] | constraint | by |", "|---|---|---|---|",
        "| 15.82 | 16.40 | a2/b2 | short by 132.1 mm |", "| 18.15 | 18.81 | b1 | short by 200.0 mm |",
        "| 20.00 | 21.00 | za3_speed | over by 300.0 mm/s |", "| 30.00 | 50.00 | a2/b2 | short by 250.0 mm |"]


def test_a_peak_beyond_its_limit_is_flagged_though_it_rounds_to_it() -> None:
    """1003 mm/s² against 1000 shows as 1003 and is flagged; a peak at the limit is not."""
    assert _over(1.003, 1.0, "mm/s²") == " **over by 3.0 mm/s²**"
    assert _over(1.0, 1.0, "mm/s²") == "" and _over(0.999, 1.0, "mm/s") == ""


def test_not_feasible_from_the_first_sample_says_what_to_try(tmp_path: Path, capsys, campaign) -> None:
    """Three units at one height, 0.1 m apart in x, standing still for 2 s: the beams need f = G =
    1 m between them and the winches' ±0.7 m cannot make it up, from t = 0. The report names the
    interfaces' spacing against f there, G and the travel, and points to `gravcomp place`."""
    n = 200
    t = np.arange(n) * campaign.rig.period_s
    position = np.zeros((n, 3, 3))
    position[:, :, 0] = [0.0, 0.1, 0.2]
    ref = Reference(t_s=t, q=np.zeros((n, 7)), base=np.zeros((n, 3)), position=position,
                    velocity=np.zeros_like(position), period_s=campaign.rig.period_s, delay_s=campaign.rig.delay_s,
                    mode="synthetic")
    path = tmp_path / "level.csv"
    write_reference(ref, path, reference_meta(ref, campaign))
    out = tmp_path / "check"
    assert main(["check", "--reference", str(path), "--campaign", str(campaign.path), "-o", str(out)]) == 1
    assert capsys.readouterr().out.startswith("NOT FEASIBLE: 2 window(s)")   # a1/b1 and a2/b2, each once
    lines = (out / "report.md").read_text().splitlines()
    assert lines[2:5] == ["What to try:", "", (
        "- Not feasible from the first sample: the interfaces start 31: 100 mm, 53: 100 mm apart in x where the "
        "beams need f31 1000 mm, f53 1000 mm (the rig's collision distance G = 1000 mm, less where the sliders' "
        "heights differ) with only ±700 mm of winch travel to make it up: check [rig] collision_distance_m "
        "against the arm's interface spacing, or move the mount (`gravcomp place`).")]


@settings(max_examples=200, deadline=None)
@given(marked=st.lists(st.booleans(), min_size=1, max_size=60), reach=st.integers(0, 40))
def test_the_neighbourhood_of_marked_samples_is_the_brute_force_one(marked: list[bool], reach: int) -> None:
    """``within`` against a loop over every sample, and against the convolution it replaced where
    that one was right (a reference at least as long as its kernel)."""
    m = np.array(marked)
    brute = np.array([m[max(i - reach, 0):i + reach + 1].any() for i in range(len(m))])
    np.testing.assert_array_equal(within(m, reach), brute)
    if len(m) >= 2 * reach + 1:
        np.testing.assert_array_equal(within(m, reach), np.convolve(m, np.ones(2 * reach + 1), mode="same") > 0)


def test_margins_png_draws_equal_margins_once_and_the_travel_lines_are_named(campaign, reference) -> None:
    """A plan whose middle offset stays at zero has a1 = b1 and a2 = b2 along it: two curves, each
    named for both (the default plan moves it, up to 137 mm, and draws four); the zero line is
    black, not a margin's colour; schedule.png names its ±travel lines."""
    import matplotlib.pyplot as plt

    from gravcomp.pipeline.feasibility import check_campaign
    from gravcomp.pipeline.feasibility_report import _plan_figures

    result = check_campaign(campaign, reference.head(2000))
    m = result.schedule.margins.copy()
    m[:, 2], m[:, 3] = m[:, 0], m[:, 1]                 # [a1, a2, b1, b2] with xb3 = 0
    figs = _plan_figures(dataclasses.replace(result, schedule=dataclasses.replace(result.schedule, margins=m)))
    try:
        labels = [line.get_label() for line in figs["margins.png"].axes[0].get_lines()]
        assert "a1 = b1 (plan)" in labels and "a2 = b2 (plan)" in labels
        assert not any(label in ("a1 (plan)", "b1 (plan)") for label in labels)
        zero = next(line for line in figs["margins.png"].axes[0].get_lines() if line.get_label() == "zero (contact)")
        assert zero.get_color() == "k"
        travel = [line.get_label() for line in figs["schedule.png"].axes[0].get_lines()]
        assert "+travel" in travel and "−travel" in travel
    finally:
        for fig in figs.values():
            plt.close(fig)


def test_the_figures_drawn_beside_the_plan_are_the_ones_the_report_draws(campaign, reference, tmp_path: Path) -> None:
    """``gravcomp check`` builds its reference without the tension plan and draws the figures that
    do not depend on the plan (the paths, the boundaries, the gravity section's) from the reference
    beside the plan's QP (``early_pngs``): the tension plan is the reference's own, and every file
    of the report is the same bytes as when ``write_report`` draws everything from the check."""
    from gravcomp.pipeline.feasibility import check_campaign
    from gravcomp.pipeline.feasibility_report import FIGURES, GRAVITY_FIGURES, early_pngs, write_report
    from gravcomp.pipeline.reference import build_reference

    bare = build_reference(campaign, tensions=False)
    assert bare.tension_N is None
    np.testing.assert_array_equal(bare.position, reference.position)
    short = bare.head(3000)
    drawn: dict[str, bytes] = {}
    result = check_campaign(campaign, short,
                            beside=(lambda gravity: drawn.update(early_pngs(short, campaign, gravity)),))
    assert set(drawn) == {"topview.png", "boundaries.png", *GRAVITY_FIGURES}
    np.testing.assert_array_equal(result.gravity.tension_N, reference.tension_N[:3000])
    (tmp_path / "beside").mkdir()
    (tmp_path / "after").mkdir()
    write_report(result, campaign, tmp_path / "beside", images=drawn)
    write_report(result, campaign, tmp_path / "after")
    names = sorted(p.name for p in (tmp_path / "after").iterdir())
    assert names == sorted(["report.md", "report.json", *FIGURES, *GRAVITY_FIGURES])
    for name in names:
        assert (tmp_path / "beside" / name).read_bytes() == (tmp_path / "after" / name).read_bytes(), name
    # figures drawn ahead are whole groups of the ones that do not depend on the plan, nothing else
    (tmp_path / "wrong").mkdir()
    for images in ({"topview.png": drawn["topview.png"]}, {**drawn, "margins.png": b""}, {"other.png": b""}):
        with pytest.raises(ValueError, match="whole groups"):
            write_report(result, campaign, tmp_path / "wrong", images=images)
    assert not list((tmp_path / "wrong").iterdir())
