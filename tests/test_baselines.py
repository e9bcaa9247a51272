"""The paper's baselines (PID, reactive avoidance) and the comparison outputs."""

from __future__ import annotations

import base64
import dataclasses
import json
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from gravcomp.mpc.comparison import FIGURES, animate, comparison_dict, write_comparison
from gravcomp.mpc.controller import MPCController
from gravcomp.mpc.metrics import Metrics
from gravcomp.mpc.outputs import completed_metrics, write_rehearsal
from gravcomp.mpc.pid import PIDController, PIDGains, tune
from gravcomp.mpc.reactive import ReactiveController
from gravcomp.mpc.rehearsal import rehearse_controller
from gravcomp.mpc.report import noise_floor_mm, rehearsal_report
from gravcomp.pipeline.axes import XB
from gravcomp.pipeline.campaign import PlantSettings
from gravcomp.pipeline.feasibility import check_feasibility
from gravcomp.pipeline.reference import Reference
from tests.test_feasibility import synthetic

PERFECT = PlantSettings(servo_lag_s=0.0, saturate=False, encoder_resolution_m=0.0, noise_std_m=0.0)
EXACT_M = 1e-9
"""A linear loop's steady state, simulated in floating point [m]."""


def reference_of(xc: np.ndarray, zc: np.ndarray) -> Reference:
    t, pos, vel = synthetic(xc, zc)
    return Reference(t_s=t, q=np.zeros((len(t), 7)), base=np.zeros((len(t), 3)), position=pos, velocity=vel,
                     period_s=0.01, delay_s=0.01, mode="synthetic")


def loop(campaign, ref, controller, steps=None):
    chk = check_feasibility(ref.t_s, ref.position, ref.velocity, campaign.rig)
    return rehearse_controller(controller.preset, controller, campaign, ref, chk, steps=steps), chk


def test_simc_tuning() -> None:
    assert tune(0.01, 0.0) == PIDGains(kp=0.0, ki=50.0)            # pure delay: Ki = 1 / (τc + θ)
    g = tune(0.01, 0.002)
    assert g.kp == pytest.approx(0.1) and g.ki == pytest.approx(0.1 / 0.002) and g.kd == 0.0


@pytest.mark.parametrize(("gains", "feed_forward"), [(PIDGains(kp=0.5, ki=0.0), False),
                                                     (PIDGains(kp=0.0, ki=50.0), False),
                                                     (PIDGains(kp=0.1, ki=50.0), True)])
def test_pid_tracks_a_ramp_through_a_pure_delay_with_the_predicted_error(campaign, gains, feed_forward) -> None:
    camp = dataclasses.replace(campaign, plant=PERFECT)
    n, v, T = 800, 0.1, campaign.rig.period_s
    t = np.arange(n) * T
    u = np.clip(t / 2.0, 0.0, 1.0)
    speed = v * u**3 * (10 - 15 * u + 6 * u**2)           # from rest to v within every limit, then a ramp
    ramp = np.concatenate([[0.0], np.cumsum((speed[1:] + speed[:-1]) / 2 * T)])
    xc = np.column_stack([-3.0 + ramp, ramp, 3.0 + ramp])  # every unit ramps at v, far apart
    zc = np.column_stack([np.zeros(n), np.full(n, 3.0), np.zeros(n)])
    ref = reference_of(xc, zc)
    pid = PIDController(camp, ref, gains=gains, feed_forward=feed_forward)
    res, _ = loop(camp, ref, pid)
    # one period of delay: e_k = r_k − u_{k−1}. With the position alone fed forward, P control
    # settles at e = vT / (1 + Kp) and the integral removes it; u_P = r + τ ṙ is exact for a ramp
    expected = v * T / (1 + gains.kp) if gains.ki == 0 else 0.0
    np.testing.assert_allclose(res.log.error_x[-100:], -expected, atol=EXACT_M)
    assert res.counts["safety_corrections"] == 0 and np.all(res.log.command[:, XB] == 0.0)


def test_reactive_stays_at_zero_until_a_margin_falls_below_the_threshold(campaign) -> None:
    camp = dataclasses.replace(campaign, plant=PERFECT)
    n = 1500
    t = np.arange(n) * 0.01
    u = np.clip((t - 1.0) / 10.0, 0.0, 1.0)
    s = u**3 * (10 - 15 * u + 6 * u**2)
    # unit 3 level with unit 1 (f31 = G) closing from 1.5 m to 1.05 m: d31 = x3 − x1 − G from 0.5 to 0.05
    xc = np.column_stack([np.zeros(n), 1.5 - 0.45 * s, np.full(n, 6.0)])
    zc = np.column_stack([np.zeros(n), np.zeros(n), np.full(n, 3.0)])
    ref = reference_of(xc, zc)
    ctl = ReactiveController(camp, ref)
    res, chk = loop(camp, ref, ctl)
    d31 = chk.point.d31_m
    below = np.flatnonzero(d31 < ctl.threshold)[0]
    xb1 = res.log.command[:, XB[0]]
    assert np.all(xb1[: below - ctl.delay_steps] == 0.0)      # nothing before the threshold is crossed
    assert xb1[below + 5] > 0.0 and xb1.max() > 0.0
    assert res.log.margins[-100:, [0, 2]].min() >= ctl.threshold - 1e-3   # restored to the threshold
    assert np.all(res.log.command[:, XB[1]] == 0.0)


@pytest.fixture(scope="module")
def three(campaign, reference, tmp_path_factory):
    """A short rehearsal (the first 20 s) of all three controllers, with their outputs."""
    out = tmp_path_factory.mktemp("compare")
    chk = check_feasibility(reference.t_s, reference.position, reference.velocity, campaign.rig)
    results, metrics = {}, {}
    for name, ctl in (("mpc", MPCController(campaign, reference)), ("pid", PIDController(campaign, reference)),
                      ("reactive", ReactiveController(campaign, reference))):
        run = rehearse_controller(name, ctl, campaign, reference, chk, steps=2000)
        results[name] = dataclasses.replace(run, metrics=completed_metrics(run.metrics, chk))
        metrics[name] = results[name].metrics
        (out / name).mkdir()
        write_rehearsal(results[name], out / name, "FEASIBLE")
    write_comparison(results, metrics, out, "FEASIBLE", noise_floor_mm(campaign))
    (out / "report.html").write_text(rehearsal_report(campaign, chk, "FEASIBLE", results, metrics, out, (), "test"))
    return out, results, chk


@pytest.mark.slow
def test_comparison_values_equal_those_recomputed_from_the_logs(three) -> None:
    out, results, _ = three
    table = json.loads((out / "comparison.json").read_text())
    assert set(table) == {"mpc", "pid", "reactive"}
    for name, res in results.items():
        log = res.log
        for i, u in enumerate((1, 3, 5)):
            ex, ez = log.error_x[:, i], log.error_z[:, i]
            assert table[name]["tracking_error_mm"][f"xc{u}"]["max"] == pytest.approx(1e3 * np.abs(ex).max())
            assert table[name]["tracking_error_mm"][f"zc{u}"]["std"] == pytest.approx(1e3 * ez.std())
        s10 = log.margins[:, 0] - log.margins[:, 1]
        assert table[name]["states_mm"]["s10"]["max"] == pytest.approx(1e3 * np.abs(s10).max())
        assert table[name]["min_margin_mm"]["b2"] == pytest.approx(1e3 * log.margins[:, 3].min())
        assert table[name] == json.loads((out / name / "metrics.json").read_text())
        assert Metrics.from_dict(table[name]) == res.metrics   # the JSON reads back to the same figures
    assert comparison_dict({n: r.metrics for n, r in results.items()}) == table
    md = (out / "comparison.md").read_text()
    assert "| xc1 |" in md and "mpc max" in md and "## Verdict" in md


class _Images(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.images: dict[str, bytes] = {}
        self.links: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.links += [v for k, v in a.items() if k in ("src", "href") and v and not v.startswith(("data:", "#"))]
        if tag == "img" and a.get("src", "").startswith("data:image/png;base64,"):
            self.images[a["alt"]] = base64.b64decode(a["src"].split(",", 1)[1])


@pytest.mark.slow
def test_html_report_is_self_contained_with_every_figure(three) -> None:
    out, results, _ = three
    parser = _Images()
    text = (out / "report.html").read_text()
    parser.feed(text)
    expected = set(FIGURES) | {f"{n}/{p.name}" for n in results for p in (out / n).glob("*.png")}
    assert set(parser.images) == expected and len(expected) >= len(FIGURES) + 3 * 10
    assert all(data[:8] == b"\x89PNG\r\n\x1a\n" for data in parser.images.values())
    assert parser.links == []   # nothing to fetch: readable offline
    assert "Check: " in text and "<table>" in text


@pytest.mark.slow
def test_gif_has_the_expected_frame_count(three, tmp_path: Path) -> None:
    _, results, chk = three
    gif = tmp_path / "top.gif"
    assert animate(results["mpc"], chk.f_m, gif, frames=12) == 12
    with Image.open(gif) as im:
        assert im.n_frames == 12
